"""The offset-free NMPC: the observer's estimate in the prediction model, its [observer] config,
and what it changes in closed loop (station keeping in a current)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.sim import Disturbance, Plant, PlantConfig
from asv.vessel import CYBERSHIP_II, VesselModel
from mpc.config import ObserverConfig, SolverConfig, load_spec, spec_to_toml
from mpc.controller import VARIANTS, make_controller
from mpc.costs import Effort, GoalPose
from mpc.observer import DisturbanceObserver
from mpc.prediction import NDIST, PredictionModel
from mpc.problem import BuildContext, build_nlp
from mpc.solver import NlpSolver

CURRENT = np.array([0.08, -0.06])  # m/s, world frame
BIAS = np.array([0.25, -0.15, 0.03])  # N, N, N m, body frame


def _plan_under(disturbance: np.ndarray, x0: np.ndarray, target: np.ndarray):
    """Solve a small NLP (goal pose + effort, no constraints) that predicts with
    ``disturbance``; returns the model, the planned states (N+1, 6) and forces (N, 3)."""
    model = PredictionModel(CYBERSHIP_II, dt=0.2)
    ctx = BuildContext(
        horizon=20,
        dt=0.2,
        tau_max=tuple(CYBERSHIP_II.tau_max),
        disc_offsets=(0.0,),
        disc_radius=0.2,
        n_boxes=1,
    )
    nlp = build_nlp(model, ctx, {"goal_pose": GoalPose(), "effort": Effort()}, [])
    solver = NlpSolver(nlp, SolverConfig(tol=1e-10, max_iter=200, accept_max_iter=False))
    p = nlp.params.pack(
        {
            "weights": [1.0, 0.05],
            "target": target,
            "tau_prev": np.zeros(3),
            "disturbance": disturbance,
        }
    )
    lay = nlp.layout
    lbx, ubx = np.full(lay.size, -np.inf), np.full(lay.size, np.inf)
    for k in range(ctx.horizon):
        lbx[lay.u_index(k)], ubx[lay.u_index(k)] = -model.tau_max, model.tau_max
    lbx[lay.x_index(0)] = ubx[lay.x_index(0)] = x0
    w0 = lay.pack(np.tile(x0, (ctx.horizon + 1, 1)), np.zeros((ctx.horizon, 3)))
    result = solver.solve(w0, p, lbx, ubx, np.zeros(lay.size), np.zeros(len(nlp.lbg)), warm=False)
    assert not result.failed, result.message
    xs, us, _ = lay.unpack(result.w)
    return model, xs, us


def test_the_nlp_predicts_the_plants_drift_in_a_known_current():
    """The plan made with the current as its parameter is what asv.sim's plant does under
    that current with the planned forces (held 0.2 s each, two plant periods), to the
    integration and solver tolerance; predicting calm water misses by the drift."""
    x0 = np.array([2.0, 1.0, 0.3, 0.05, 0.0, 0.0])
    target = np.array([3.0, 1.5, 0.8])
    d = np.concatenate([CURRENT, np.zeros(3)])
    model, xs, us = _plan_under(d, x0, target)
    plant = Plant(PlantConfig(disturbance=Disturbance(current=tuple(CURRENT))))
    plant.reset(make_scenario(0), x0)
    sim = [plant.state.copy()]
    for u in us:
        plant.step(u)
        plant.step(u)
        sim.append(plant.state.copy())
    sim = np.array(sim)
    sim[:, 2] = np.unwrap(sim[:, 2])
    assert np.abs(sim - xs).max() < 1e-5
    calm = model.rollout(x0, us)
    drift = np.linalg.norm(calm[-1, :2] - sim[-1, :2])
    # 4 s in 0.1 m/s: the calm-water prediction of the same forces misses by about 0.18 m
    # (less than 0.4 m: a vessel under way through the water is carried less than one at rest).
    assert drift > 0.1


def test_the_nlp_predicts_a_force_bias_as_the_models_external_force():
    """With a body-frame bias as the parameter the plan follows the vessel model stepped with
    that bias as its external force (what a plant with a steady push does)."""
    x0 = np.array([0.0, 0.0, -0.4, 0.0, 0.1, 0.0])
    d = np.concatenate([np.zeros(2), BIAS])
    _, xs, us = _plan_under(d, x0, np.array([0.8, -0.5, 0.0]))
    vessel = VesselModel()
    x = x0.copy()
    for k, u in enumerate(us):
        x = vessel.step(x, u, 0.2, tau_ext=BIAS, substeps=4)
        x[2] = xs[k + 1, 2] + math.remainder(x[2] - xs[k + 1, 2], 2 * math.pi)
        assert np.abs(x - xs[k + 1]).max() < 1e-5, k


def test_prediction_model_rollout_takes_the_disturbance():
    model = PredictionModel(CYBERSHIP_II)
    x0 = np.zeros(6)
    drift = model.rollout(x0, np.zeros((10, 3)), np.concatenate([CURRENT, np.zeros(3)]))
    vessel, x = VesselModel(), x0
    for k in range(10):
        x = vessel.step(x, np.zeros(3), 0.2, current=CURRENT, substeps=1)
        assert np.allclose(drift[k + 1], x, atol=1e-12)
    assert np.linalg.norm(drift[-1, :2]) > 0.01
    assert np.array_equal(model.rollout(x0, np.zeros((3, 3))), np.zeros((4, 6)))
    with pytest.raises(RuntimeError):
        model.step(x0, np.zeros(3), np.zeros(NDIST - 1))


# ------------------------------------------------------------------------------ config


def test_the_observer_is_on_where_the_issue_asks_and_off_in_the_before_variants():
    for name in ("mpc-learned", "mpc-handcrafted", "mpc-learned-ipopt", "mpc-handcrafted-ipopt"):
        assert VARIANTS[name].mpc.observer.enabled, name
    for name in ("mpc-learned-no-observer", "mpc-handcrafted-no-observer"):
        assert not VARIANTS[name].mpc.observer.enabled, name
        twin = VARIANTS[name.removesuffix("-no-observer") + "-ipopt"]
        # The before variants differ in the observer and nothing else.
        assert VARIANTS[name].terms == twin.terms
        assert replace(VARIANTS[name].mpc, observer=twin.mpc.observer) == twin.mpc


def test_the_local_only_variant_is_mpc_learned_without_the_route():
    local, full = VARIANTS["mpc-learned-local"], VARIANTS["mpc-learned-ipopt"]
    assert "cost_to_go" in [t.name for t in full.terms]
    assert local.terms == tuple(t for t in full.terms if t.name != "cost_to_go")
    assert local.mpc == full.mpc and local.reward_model == full.reward_model


def test_the_local_hand_crafted_variant_is_mpc_handcrafted_without_the_route():
    # Its partner for "which cost finds the way" (docs/benchmark.md): no route, and the goal
    # pull that the route had confined to the last 1.5 m acts everywhere again.
    local, full = VARIANTS["mpc-handcrafted-local"], VARIANTS["mpc-handcrafted-ipopt"]
    assert local.mpc == full.mpc and local.reward_model == full.reward_model == "handcrafted"
    rest = [t for t in full.terms if t.name not in ("cost_to_go", "goal_pose")]
    assert [t for t in local.terms if t.name != "goal_pose"] == rest
    (goal,) = [t for t in local.terms if t.name == "goal_pose"]
    (full_goal,) = [t for t in full.terms if t.name == "goal_pose"]
    assert dict(goal.options) == {"heading_weight": 0.5}
    assert goal.weight == full_goal.weight
    assert dict(full_goal.options)["active_within"] == 1.5


def test_the_observer_section_round_trips_through_toml(tmp_path):
    base = VARIANTS["mpc-handcrafted"]
    custom = ObserverConfig(bias_time_constant=7.5, initial_bias_std=(2.0, 1.5, 0.25))
    spec = replace(base, mpc=replace(base.mpc, observer=custom))
    path = tmp_path / "v.toml"
    path.write_text(spec_to_toml(spec))
    assert "[observer]" in path.read_text()
    assert load_spec(path) == spec
    # A file without the section gets the defaults (observer on).
    text = spec_to_toml(base)
    start = text.index("[observer]")
    path.write_text(text[:start] + text[text.index("[[terms]]", start) :])
    assert load_spec(path).mpc.observer == ObserverConfig()


@pytest.mark.parametrize(
    ("line", "text"),
    [
        ("gain = 1.0", "unknown key"),
        ("bias_time_constant = -5.0", "observer.bias_time_constant"),
        ("current_time_constant = 0", "observer.current_time_constant"),
        ("enabled = 'yes'", "observer.enabled"),
        ("initial_bias_std = [1.0, 1.0]", "observer.initial_bias_std"),
        ("max_current = nan", "observer.max_current"),
        ("substeps = 1.5", "observer.substeps"),
        ("velocity_std = 'small'", "observer.velocity_std"),
    ],
)
def test_a_bad_observer_section_is_a_clear_error(tmp_path, line, text):
    body = spec_to_toml(VARIANTS["mpc-handcrafted"]).replace(
        "[observer]\n", f"[observer]\n{line}\n"
    )
    # A key given twice is a TOML error; drop the default line of the key under test.
    key = line.split(" = ")[0]
    lines = body.splitlines()
    first = lines.index(line)
    lines = [ln for i, ln in enumerate(lines) if i == first or not ln.startswith(f"{key} = ")]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigurationError, match=text) as info:
        load_spec(path)
    assert str(path) in str(info.value)


# ----------------------------------------------------------------------- the controller


def _station_keeping(name: str, current, seconds: float, noise=False):
    """Hold the docking pose of scenario 0 in a current; returns positions (K, 2) and the
    controller."""
    scenario = make_scenario(0)
    plant = Plant(PlantConfig(disturbance=Disturbance(current=tuple(current))))
    plant.reset(scenario, np.array([*scenario.target, 0.0, 0.0, 0.0]))
    controller = make_controller(name)
    controller.reset(scenario)
    positions = []
    for k in range(int(round(seconds / 0.1))):
        plant.step(controller.act(k * 0.1, plant.measure()))
        positions.append(plant.state[:2].copy())
    return np.array(positions), controller


@pytest.mark.slow
def test_station_keeping_in_a_current_has_no_offset_with_the_observer():
    """At the target in a steady 0.12 m/s current (unknown to the controller): without the
    observer the NMPC settles where its calm-water plan's pull balances the current, a
    steady offset (measured 0.0585 m over the last 10 s); with it the estimate explains the
    push and what is left (measured 0.0034 m) is the cost's own trade of effort against
    position error. X = 0.01 m: a twentieth of the docking tolerance (0.2 m), three times
    the measured value, and the offset without the observer must be three times X."""
    current = 0.12 * np.array([math.cos(0.7), math.sin(0.7)])
    target = np.asarray(make_scenario(0).target[:2])
    pos_on, ctrl = _station_keeping("mpc-handcrafted", current, 40.0)
    pos_off, _ = _station_keeping("mpc-handcrafted-no-observer", current, 40.0)
    last = slice(-100, None)  # the last 10 s
    offset_on = np.linalg.norm(pos_on[last] - target, axis=1).mean()
    offset_off = np.linalg.norm(pos_off[last] - target, axis=1).mean()
    assert offset_on < 0.01, offset_on
    assert offset_off > 3 * 0.01, offset_off
    # The estimate explains the push (current and bias are only observable as their sum at
    # rest: compare the force they add with the current's force on the vessel at rest).
    observer = ctrl.observer
    vessel = VesselModel()
    x_rest = np.array([*observer.state[:3], 0.0, 0.0, 0.0])
    xdot = vessel.continuous_function()(x_rest, np.zeros(3), current, np.zeros(3))
    want = vessel.mass_matrix() @ np.asarray(xdot).reshape(6)[3:]
    assert np.allclose(observer.disturbance_force(), want, atol=0.03)


def test_the_estimate_is_reset_and_a_nan_measurement_does_not_poison_it():
    scenario = make_scenario(0)
    plant = Plant(PlantConfig(disturbance=Disturbance(current=(0.1, 0.0))))
    plant.reset(scenario, np.array([*scenario.target, 0.0, 0.0, 0.0]))
    ctrl = make_controller("mpc-handcrafted")
    ctrl.reset(scenario)
    for k in range(30):
        plant.step(ctrl.act(0.1 * k, plant.measure()))
    before = ctrl.disturbance
    assert np.abs(before).max() > 0.01  # it has learned something about the current
    bad = plant.measure()
    bad[3] = math.nan
    tau = ctrl.act(3.0, bad)
    assert np.all(np.isfinite(tau))
    after = ctrl.disturbance
    # A random walk's prediction keeps the disturbance: the NaN step changed nothing.
    assert np.array_equal(after, before)
    assert ctrl.observer.skipped == 1
    ctrl.act(3.1, np.full(6, math.inf))
    assert np.all(np.isfinite(ctrl.disturbance)) and np.all(np.isfinite(ctrl.observer.P))
    tau = ctrl.act(3.2, plant.measure())
    assert np.all(np.isfinite(ctrl.disturbance)) and np.all(np.isfinite(tau))
    ctrl.reset(scenario)
    assert np.array_equal(ctrl.disturbance, np.zeros(NDIST))
    assert ctrl.step_diagnostics() == {}


def test_an_outlier_measurement_gives_a_bounded_disturbance():
    """A state 14 km away or at 1e6 m/s gives an estimate the NLP can still use: current at
    most max_current, bias within the thrust limits, all finite."""
    observer = DisturbanceObserver()
    observer.reset(np.zeros(6))
    for y in (np.array([14e3, -3e3, 1e6, 0, 0, 0]), np.array([0, 0, 0, 1e6, -1e6, 1e3])):
        observer.update(np.zeros(3), y)
        d = observer.prediction_disturbance()
        assert np.all(np.isfinite(d))
        assert np.hypot(*d[:2]) <= ObserverConfig().max_current + 1e-12
        assert np.all(np.abs(d[2:]) <= CYBERSHIP_II.tau_max)


def test_a_non_finite_measurement_is_a_prediction_only():
    observer = DisturbanceObserver()
    observer.reset(np.array([1.0, 2.0, 0.3, 0.1, 0.0, 0.0]))
    twin = DisturbanceObserver()
    twin.reset(np.array([1.0, 2.0, 0.3, 0.1, 0.0, 0.0]))
    tau = np.array([0.5, 0.1, 0.0])
    z = observer.update(tau, np.array([np.nan, 2.0, 0.3, 0.1, 0.0, 0.0]))
    z_pred, A = twin._predict(twin.z, tau)  # noqa: SLF001 - the filter's own prediction
    A = np.asarray(A)
    assert np.allclose(z, np.asarray(z_pred).reshape(-1))
    assert np.allclose(observer.P, A @ twin.P @ A.T + twin.Q)
    assert observer.skipped == 1
