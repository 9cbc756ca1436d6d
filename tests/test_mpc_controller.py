"""Tests of the NMPC controller: the plan against the thrust limits and the obstacles (shapely),
the fallback on forced solver failures and its limit, errors that must surface (a bug, Ctrl-C),
odd states, weights as parameters, the registry, and closed-loop episodes."""

from __future__ import annotations

import dataclasses
import math
import signal
import threading
import time

import numpy as np
import pytest
import shapely

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError, SolverFailure
from asv.features import GridSpec
from asv.harbour import make_scenario
from asv.sim import PlantConfig, run_episode
from asv.vessel import CYBERSHIP_II
from irl import mdp
from irl.model import HandcraftedRewardModel
from mpc import controller as controller_module
from mpc.config import (
    ConstraintConfig,
    ControllerSpec,
    MpcConfig,
    ObserverConfig,
    SolverConfig,
    TermSpec,
)
from mpc.constraints import ConstraintTerm, hull_discs
from mpc.controller import (
    FALLBACK_BRAKE,
    FALLBACK_NONE,
    FALLBACK_PLAN,
    STATUS_FAILED,
    STATUS_OK,
    VARIANTS,
    NmpcController,
    make_controller,
)
from mpc.costs import TERMS, Effort

TAU_MAX = np.array(CYBERSHIP_II.tau_max)
DISC_OFFSETS, DISC_RADIUS = hull_discs(CYBERSHIP_II.length, CYBERSHIP_II.beam, 3)
#: What the collision rows keep between a hull disc and an obstacle (default margin 0.05 m).
CLEARANCE = DISC_RADIUS + ConstraintConfig().margin


@pytest.fixture(scope="module")
def scenario():
    return make_scenario(scenario_seed(0, "test", 3))


def plan_clearance(scenario, xs: np.ndarray) -> float:
    """Least shapely distance (m) from the hull discs' centres of the predicted states
    x_1..x_N (x_0 is measured, not planned) to the obstacles."""
    xs = np.asarray(xs)[1:]
    pts = [(x[0] + a * math.cos(x[2]), x[1] + a * math.sin(x[2])) for x in xs for a in DISC_OFFSETS]
    return float(np.min(shapely.distance(shapely.points(pts), scenario.obstacle_union)))


class PlanRecorder:
    """Wraps a controller and keeps, every step, its plan and force before any saturation."""

    def __init__(self, inner: NmpcController) -> None:
        self.inner = inner
        self.plans, self.controls, self.forces = [], [], []

    def reset(self, scenario) -> None:
        self.inner.reset(scenario)

    def act(self, t, state):
        tau = self.inner.act(t, state)
        fresh = self.inner.step_diagnostics()["fallback"] == FALLBACK_NONE
        self.plans.append(self.inner.last_plan if fresh else None)
        self.controls.append(self.inner.last_controls if fresh else None)
        self.forces.append(np.array(tau))
        return tau

    def step_diagnostics(self):
        return self.inner.step_diagnostics()


#: The target in scenario 3 is at (8.7, -5.5), in the bay between the piers at x = 6.8-7.2 and
#: x = 10.2-10.6 (their tips at y = -4). From here the straight line to it crosses the western
#: pier's tip, and the target is 3 m away: the plan asks for full surge.
CORNER = (5.8, -3.4)


def corner_state(scenario) -> np.ndarray:
    x, y = CORNER
    psi = math.atan2(scenario.target[1] - y, scenario.target[0] - x)
    return np.array([x, y, psi, 0.0, 0.0, 0.0])


def goal_only_spec(collision: str = "soft") -> ControllerSpec:
    """Pull to the target and nothing else (no clearance term): only the collision rows keep
    the plan off the pier. No observer: these tests hand the controller one state again and
    again, which a filter would explain as a force holding the vessel there."""
    terms = (TermSpec("goal_pose", 10.0, (("heading_weight", 0.0),)), TermSpec("effort", 0.05))
    mpc = MpcConfig(
        constraints=ConstraintConfig(collision=collision),
        observer=ObserverConfig(enabled=False),
    )
    return ControllerSpec("goal-only", terms, mpc=mpc)


# --------------------------------------------------------------------- the plan, not the clip


def test_plan_respects_thrust_limits_when_it_saturates(scenario):
    ctl = NmpcController(goal_only_spec())
    ctl.reset(scenario)
    tau = ctl.act(0.0, corner_state(scenario))
    us = ctl.last_controls
    assert ctl.step_diagnostics()["status"] == STATUS_OK and us.shape == (20, 3)
    ratio = np.abs(us) / TAU_MAX
    assert ratio.max() > 0.999  # it saturates: the bound is what limits the plan
    assert ratio.max() <= 1 + 1e-6  # ... and it is the vessel's bound, not a wider one
    assert ctl.step_diagnostics()["plan_tau_ratio"] == pytest.approx(ratio.max(), abs=0)
    # The force is the plan's first control: the clip in act removes round-off only.
    np.testing.assert_allclose(tau, us[0], rtol=0, atol=1e-6 * TAU_MAX.max())


def test_rti_plan_respects_thrust_limits_when_it_saturates(scenario):
    """The same for the real-time variant's plan: its first step is an IPOPT solve, the later
    ones one QP each on the same bounds, so the check is on steps whose plan is an RTI step."""
    spec = goal_only_spec("hard")
    spec = dataclasses.replace(
        spec,
        mpc=dataclasses.replace(spec.mpc, solver=SolverConfig(name="rti", qp_solver="hpipm")),
    )
    ctl = make_controller(spec)
    ctl.reset(scenario)
    state = corner_state(scenario)
    rti_steps = 0
    for k in range(3):
        tau = ctl.act(0.1 * k, state)
        us = ctl.last_controls
        ratio = np.abs(us) / TAU_MAX
        assert ratio.max() > 0.999 and ratio.max() <= 1 + 1e-6
        np.testing.assert_allclose(tau, us[0], rtol=0, atol=1e-6 * TAU_MAX.max())
        rti_steps += int(ctl.step_diagnostics()["rti"])
    assert rti_steps >= 1  # at least one checked plan came from an RTI step (QP), not IPOPT


def test_collision_rows_keep_the_plan_off_a_pier_corner(scenario):
    start = corner_state(scenario)
    ctl = NmpcController(goal_only_spec("soft"))
    # The NLP has one row per predicted state x_1..x_N, hull disc and obstacle box.
    rows = dict(ctl.nlp.g_blocks)["collision"]
    assert [k for k, _, _ in rows] == list(range(1, 21))
    assert all(stop - start == 3 * 6 for _, start, stop in rows)
    free = NmpcController(goal_only_spec("off"))
    assert "collision" not in dict(free.nlp.g_blocks)

    # Without the rows the plan cuts the corner (the test's scenario is meaningful) ...
    free.reset(scenario)
    free.act(0.0, start)
    assert plan_clearance(scenario, free.last_plan) < CLEARANCE - 0.05
    # ... with them, every plan of 3 s of closed loop keeps the discs clear, up to the soft
    # constraint's slack (1e4 per m^2: millimetres at most).
    recorder = PlanRecorder(ctl)
    episode = run_episode(
        dataclasses.replace(scenario, spawn=tuple(start[:3])), recorder, PlantConfig(max_time=3.0)
    )
    assert episode.outcome == "timeout" and ctl.failures == 0
    for plan in recorder.plans:
        assert plan_clearance(scenario, plan) >= CLEARANCE - 5e-3
    assert np.all(episode.diagnostics["plan_tau_ratio"] <= 1 + 1e-6)


# ------------------------------------------------------------------------------- fallback


class Switchable(ConstraintTerm):
    """Test hook: makes the NLP infeasible (surge 5 m/s at x_1) on demand."""

    name = "switchable"

    def __init__(self) -> None:
        self.mode = "off"

    def variable_bounds(self, inputs, lbx, ubx):
        if self.mode == "infeasible":
            lbx[1, 3] = ubx[1, 3] = 5.0


def small_spec(name="mpc-handcrafted-ipopt", horizon=4, **mpc_changes):
    spec = VARIANTS[name]
    solver = dataclasses.replace(spec.mpc.solver, max_iter=15)
    return dataclasses.replace(
        spec, mpc=dataclasses.replace(spec.mpc, horizon=horizon, solver=solver, **mpc_changes)
    )


def test_forced_failures_fall_back_to_plan_then_brake(scenario):
    hook = Switchable()
    ctl = NmpcController(small_spec(horizon=4), extra_constraints=(hook,))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.1, -0.05, 0.02])

    hook.mode = "infeasible"  # no plan yet: brake against the velocity, saturated
    tau = ctl.act(0.0, state)
    diag = ctl.step_diagnostics()
    np.testing.assert_allclose(tau, np.clip([-2.0, 1.5, -0.2], -TAU_MAX, TAU_MAX))
    assert diag["status"] == STATUS_FAILED and diag["fallback"] == FALLBACK_BRAKE
    assert ctl.failures == 1 and diag["solver_failures"] == 1
    assert math.isnan(diag["plan_tau_ratio"])

    hook.mode = "off"
    ctl.act(0.1, state)
    assert ctl.step_diagnostics()["status"] == STATUS_OK
    assert ctl.step_diagnostics()["fallback"] == FALLBACK_NONE
    plan_us = ctl.last_controls

    # The plan has 4 steps of 0.2 s = 8 control periods of 0.1 s; each failure replays the
    # control of the plan for that instant, then the controller brakes.
    hook.mode = "infeasible"
    replayed = []
    for age in range(1, 9):
        tau = ctl.act(0.1 + 0.1 * age, state)
        diag = ctl.step_diagnostics()
        assert diag["status"] == STATUS_FAILED
        if age < 8:
            assert diag["fallback"] == FALLBACK_PLAN
            replayed.append(tau)
        else:
            assert diag["fallback"] == FALLBACK_BRAKE
    np.testing.assert_allclose(replayed, plan_us[[0, 1, 1, 2, 2, 3, 3]], atol=0)
    assert ctl.failures == 9 and ctl.consecutive_failures == 8


def test_max_iter_zero_is_a_counted_failure(scenario):
    spec = small_spec()
    solver = dataclasses.replace(spec.mpc.solver, max_iter=0, accept_max_iter=False)
    ctl = make_controller(spec, mpc=dataclasses.replace(spec.mpc, solver=solver))
    episode = run_episode(scenario, ctl, PlantConfig(max_time=0.5))
    assert episode.outcome == "timeout"
    np.testing.assert_array_equal(episode.diagnostics["fallback"], FALLBACK_BRAKE)
    assert ctl.failures == len(episode.tau) == 5


def test_too_many_failures_in_a_row_raise_solver_failure(scenario):
    assert MpcConfig().max_consecutive_failures == 50  # the documented default
    hook = Switchable()
    ctl = NmpcController(small_spec(max_consecutive_failures=3), extra_constraints=(hook,))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    hook.mode = "infeasible"
    for k in range(3):  # bridged by the fallback
        assert np.all(np.isfinite(ctl.act(0.1 * k, state)))
    hook.mode = "off"  # a solved step starts the count again
    ctl.act(0.3, state)
    assert ctl.consecutive_failures == 0
    hook.mode = "infeasible"
    for k in range(3):
        ctl.act(0.4 + 0.1 * k, state)
    with pytest.raises(SolverFailure, match=r"4 steps in a row .*max_consecutive_failures is 3"):
        ctl.act(0.7, state)

    # The simulator records it as an outcome of its own.
    ctl = NmpcController(small_spec(max_consecutive_failures=2), extra_constraints=(hook,))
    episode = run_episode(scenario, ctl, PlantConfig(max_time=5.0))
    assert episode.outcome == "solver_failure" and len(episode.tau) == 2
    assert "t=0.20" in episode.message and "3 steps in a row" in episode.message
    # 0: no fallback at all.
    ctl = NmpcController(small_spec(max_consecutive_failures=0), extra_constraints=(hook,))
    assert run_episode(scenario, ctl, PlantConfig(max_time=5.0)).outcome == "solver_failure"


# ---------------------------------------------------------------------- errors that surface


@dataclasses.dataclass(frozen=True)
class BrokenEffort(Effort):
    """The effort term with a bug in its parameter values."""

    name = "broken_effort"

    def values(self, inputs):
        return {"nothing": 1.0 / 0.0}


def test_a_bug_in_a_cost_term_propagates(scenario, monkeypatch):
    monkeypatch.setitem(TERMS, "broken_effort", BrokenEffort)
    spec = dataclasses.replace(
        small_spec(), terms=(*small_spec().terms, TermSpec("broken_effort", 1.0))
    )
    ctl = NmpcController(spec)
    ctl.reset(scenario)
    with pytest.raises(ZeroDivisionError):
        ctl.act(0.0, np.array([*scenario.spawn, 0.0, 0.0, 0.0]))
    episode = run_episode(scenario, ctl, PlantConfig(max_time=1.0))
    assert episode.outcome == "controller_error" and "ZeroDivisionError" in episode.message
    assert ctl.failures == 0  # a bug is not a solver failure


class Stop(Exception):
    """What a user's own SIGINT handler raises."""


def raise_stop(signum, frame):
    raise Stop("stopped by the user's handler")


@pytest.mark.parametrize(
    ("handler", "expected", "match"),
    [(None, KeyboardInterrupt, "NMPC solve"), (raise_stop, Stop, "user's handler")],
)
def test_ctrl_c_during_a_solve_raises_keyboard_interrupt(scenario, handler, expected, match):
    """A real SIGINT during a real IPOPT solve. The solve is made to last: a barrier parameter
    that shrinks by a factor 0.99999 per barrier problem and an unreachable tolerance keep
    IPOPT iterating whatever the problem (1-4 ms per iteration here, 10^6 allowed). A SIGINT
    handler of the caller's own is honoured: what it raises comes out of act."""
    spec = small_spec(horizon=20)
    solver = SolverConfig(
        max_iter=10**6,
        tol=1e-30,
        warm_start=False,
        accept_max_iter=False,
        options=(
            ("ipopt.mu_strategy", "monotone"),
            ("ipopt.mu_init", 0.1),
            ("ipopt.mu_linear_decrease_factor", 0.99999),
            ("ipopt.mu_superlinear_decrease_power", 1.00001),
            ("ipopt.barrier_tol_factor", 1e-12),
        ),
    )
    ctl = NmpcController(
        dataclasses.replace(spec, mpc=dataclasses.replace(spec.mpc, solver=solver))
    )
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    before = signal.getsignal(signal.SIGINT)
    timer = threading.Timer(0.5, signal.pthread_kill, (threading.get_ident(), signal.SIGINT))
    start = time.perf_counter()
    # Python's own handler when the test brings none, also where the run was started with
    # SIGINT ignored (a background job): there the solve would otherwise run on for 10^6
    # iterations.
    installed = handler or signal.default_int_handler
    try:
        signal.signal(signal.SIGINT, installed)
        with pytest.raises(expected, match=match):
            timer.start()
            ctl.act(0.0, state)
        assert signal.getsignal(signal.SIGINT) is installed  # restored after the solve
    finally:
        timer.cancel()
        timer.join()
        signal.signal(signal.SIGINT, before)
    assert time.perf_counter() - start < 60.0  # stopped by the signal, not by max_iter


# ------------------------------------------------------------------------------ odd states


def test_odd_states_give_a_finite_bounded_force(scenario):
    ctl = NmpcController(small_spec())
    spawn = np.array([*scenario.spawn, 0.0, 0.0, 0.0])

    def odd(**changes):
        state = spawn.copy()
        for i, v in changes.items():
            state[int(i[1:])] = v
        return state

    cases = {
        "NaN velocity, no plan": (False, odd(s3=np.nan, s4=0.1)),
        "inf velocity, no plan": (False, odd(s3=np.inf, s5=-np.inf)),
        "NaN heading after a solve": (True, odd(s2=np.nan)),
        "inf heading after a solve": (True, odd(s2=np.inf)),
        "NaN position after a solve": (True, odd(s0=np.nan)),
    }
    for label, (solve_first, state) in cases.items():
        ctl.reset(scenario)
        if solve_first:
            ctl.act(0.0, spawn)
        tau = ctl.act(0.1, state)
        diag = ctl.step_diagnostics()
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= TAU_MAX), label
        assert diag["status"] == STATUS_FAILED, label
        assert diag["fallback"] == (FALLBACK_PLAN if solve_first else FALLBACK_BRAKE), label
        # and the next sound state is solved again
        ctl.act(0.2, spawn)
        assert ctl.step_diagnostics()["status"] == STATUS_OK, label
    ctl.reset(scenario)
    np.testing.assert_array_equal(ctl.act(0.0, odd(s3=np.inf, s5=-np.inf)), [-2.0, 0.0, 1.5])


def test_a_far_outlier_in_the_history_costs_no_more_than_a_near_one(scenario, monkeypatch):
    """One pose 10 km away in the 5 s history: the past-trajectory map draws only what lies
    on the grid (before: 0.02 m steps all the way there and back, 1e6 points; at 1000 km,
    36 s and 12 GB)."""
    drawn = []
    world_to_cell = GridSpec.world_to_cell

    def counting(self, points, centre):
        cells = world_to_cell(self, points, centre)
        drawn.append(len(cells))
        return cells

    model = HandcraftedRewardModel(GridSpec(), horizon=20)
    ctl = make_controller(small_spec("mpc-learned-ipopt", horizon=6), model=model)
    ctl.reset(scenario)
    spawn = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    ctl.act(0.0, spawn)
    ctl.act(0.1, spawn + [1e4, 0, 0, 0, 0, 0])
    monkeypatch.setattr(GridSpec, "world_to_cell", counting)
    start = time.perf_counter()
    tau = ctl.act(0.2, spawn)
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= TAU_MAX)
    assert sum(drawn) < 5_000, drawn
    assert time.perf_counter() - start < 5.0


# ------------------------------------------------------------------- weights and registry


def test_weights_are_parameters(scenario):
    ctl = make_controller(small_spec())
    solver = ctl.solver
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    tau_a = ctl.act(0.0, state)
    ctl.set_weight("effort", 50.0)
    ctl.reset(scenario)
    tau_b = ctl.act(0.0, state)
    assert ctl.solver is solver  # no rebuild
    assert np.linalg.norm(tau_b) < np.linalg.norm(tau_a)
    with pytest.raises(ConfigurationError, match="no cost term"):
        ctl.set_weight("learned_reward", 1.0)
    with pytest.raises(ConfigurationError):
        ctl.set_weight("effort", -1.0)


def test_registry_builds_every_variant_with_model_option():
    names = controllers.names()
    assert {"mpc-learned", "mpc-handcrafted"} <= set(names)
    # mpc-handcrafted needs no reward model: a model path is accepted and ignored.
    ctl = controllers.build("mpc-handcrafted", model="/nonexistent/model.pt")
    assert ctl.reward_model is None
    # Its NLP has the collision rows: one per predicted state, hull disc and obstacle box.
    cfg = VARIANTS["mpc-handcrafted"].mpc
    rows = dict(ctl.nlp.g_blocks)["collision"]
    n = cfg.constraints.n_discs * cfg.constraints.n_boxes
    assert len(rows) == cfg.horizon and all(stop - start == n for _, start, stop in rows)
    with pytest.raises(ConfigurationError, match="no such model checkpoint"):
        controllers.build("mpc-learned", model="/nonexistent/model.pt")
    with pytest.raises(ConfigurationError, match="unknown controller option"):
        controllers.build("mpc-handcrafted", horizon=10)
    with pytest.raises(ConfigurationError, match="no cost term"):
        make_controller("mpc-handcrafted", weights={"learned_reward": 1.0})


def test_learned_variant_runs_the_map_pipeline(scenario):
    model = HandcraftedRewardModel(GridSpec(), horizon=20)
    ctl = make_controller(
        small_spec("mpc-learned-ipopt", horizon=6), model=model, record_maps_every=0.2
    )
    episode = run_episode(scenario, ctl, PlantConfig(max_time=0.6))
    diag = episode.diagnostics
    assert episode.outcome == "timeout" and ctl.failures == 0
    assert np.all(diag["network_ms"] > 0) and np.all(diag["value_ms"] > 0)
    assert np.all(np.abs(episode.tau_cmd) <= TAU_MAX)
    assert len(ctl.map_snapshots) == 3
    t0, maps = ctl.map_snapshots[0]
    assert t0 == 0.0 and maps.reward.shape == (40, 40) and maps.value.shape == (40, 40)
    np.testing.assert_allclose(maps.centre, scenario.spawn[:2], atol=1e-9)


# -------------------------------------------------------------------------- closed loop


def assert_sound_closed_loop(ctl: NmpcController, recorder: PlanRecorder, episode) -> None:
    """Docked, no solver failure, and every step's plan (not only the force it sent) inside
    the thrust limits and clear of the obstacles; the sent force is the plan's first control."""
    assert episode.outcome == "docked", episode.message
    assert ctl.failures == 0 and len(recorder.plans) == len(episode.tau_cmd)
    for plan, us, force in zip(recorder.plans, recorder.controls, episode.tau_cmd, strict=True):
        assert np.all(np.abs(us) <= TAU_MAX * (1 + 1e-6))
        np.testing.assert_allclose(force, us[0], rtol=0, atol=1e-6 * TAU_MAX.max())
        assert plan_clearance(ctl._scenario, plan) >= CLEARANCE - 5e-3  # noqa: SLF001
    assert np.all(episode.diagnostics["plan_tau_ratio"] <= 1 + 1e-6)
    assert max(episode.diagnostics["slack_max_m"]) < 1e-3


@pytest.mark.slow
def test_handcrafted_docks_without_collision(scenario):
    ctl = controllers.build("mpc-handcrafted")
    recorder = PlanRecorder(ctl)
    episode = run_episode(scenario, recorder, PlantConfig(max_time=40.0))
    assert_sound_closed_loop(ctl, recorder, episode)
    assert np.all(np.abs(episode.tau) <= TAU_MAX + 1e-12)


# ------------------------------------------------------- the headline path: the shipped model


@pytest.fixture(scope="module")
def shipped_model():
    """irl/models/default.pt, with torch on one thread (as the benchmark runs it: several
    threads on a shared CPU make the network 100 times slower)."""
    import torch

    from irl.model import load_model

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield load_model(None)
    torch.set_num_threads(threads)


@pytest.mark.parametrize("index", [3, 0])
def test_shipped_value_field_climbs_towards_the_free_bay(shipped_model, index):
    """In front of the goal bay, moving in, the normalised soft value field that the NMPC's
    terminal cost maximises rises towards the target (measured: 12-21 deg off; a sign error in
    the normalisation makes it about 165 deg)."""
    from mpc.field import field_gradient_numpy
    from mpc.reward_field import RewardFieldSource

    scenario = make_scenario(scenario_seed(0, "test", index))
    source = RewardFieldSource(shipped_model, VARIANTS["mpc-learned"].mpc)
    tx, ty, tpsi = scenario.target
    out = np.array([-math.cos(tpsi), -math.sin(tpsi)])  # out of the bay along its axis
    for distance in (1.5, 2.5):
        pos = np.array([tx, ty]) + distance * out
        history = pos + np.linspace(1.0, 0.0, 51)[:, None] * out  # 5 s at 0.2 m/s
        maps = source.compute(scenario, np.array([*pos, tpsi, 0.2, 0.0, 0.0]), history, True)
        grid = source.value_grid
        coeffs = maps.value_coeffs.reshape(grid.n_y, grid.n_x, order="F")
        ascent = field_gradient_numpy(*(pos - maps.centre), coeffs, grid)
        to_target = np.array([tx, ty]) - pos
        cos = ascent @ to_target / (np.linalg.norm(ascent) * np.linalg.norm(to_target))
        assert cos > math.cos(math.radians(45)), (distance, math.degrees(math.acos(cos)))


@pytest.mark.slow
def test_shipped_learned_controller_docks(shipped_model, scenario):
    """mpc-learned with the shipped model on test scenario 3 (docks in 18 s; a sign error in
    the map normalisation sends it away from the bay)."""
    ctl = make_controller("mpc-learned", model=shipped_model)
    recorder = PlanRecorder(ctl)
    episode = run_episode(scenario, recorder, PlantConfig(max_time=30.0))
    assert_sound_closed_loop(ctl, recorder, episode)
    assert episode.duration < 25.0


def test_learned_horizon_stays_inside_the_map_window():
    """At the speed limit, the 4 s horizon's reach is inside the spline window of the maps."""
    for name in ("mpc-learned", "mpc-learned-map-only", "mpc-learned-no-value"):
        cfg = VARIANTS[name].mpc
        reach = cfg.horizon * cfg.dt * max(cfg.constraints.speed_limits[:3])
        half_window = 0.5 * (GridSpec().extent - GridSpec().resolution)  # outer cell centres
        assert reach < half_window, name


def test_jit_without_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-here")
    spec = small_spec()
    solver = dataclasses.replace(spec.mpc.solver, jit=True)
    with pytest.raises(ConfigurationError, match="C compiler"):
        make_controller(spec, mpc=dataclasses.replace(spec.mpc, solver=solver))


def test_public_names_still_importable_from_the_controller():
    """Names that moved in the split stay importable from mpc.controller."""
    from mpc import registry, reward_field, solver

    assert controller_module.soft_value_last is mdp.soft_value_last
    assert controller_module.VARIANTS is registry.VARIANTS
    assert controller_module.RewardFieldSource is reward_field.RewardFieldSource
    assert controller_module.STATUS_FAILED == solver.STATUS_FAILED
    with pytest.raises(AttributeError):
        controller_module.no_such_name  # noqa: B018
