"""Tests of asv.sim: the controller protocol's edge cases with small hand-written controllers,
and the plant's saturation, thruster lag and disturbances against analytic expectations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from asv.errors import ConfigurationError, PlanningFailure, SolverFailure
from asv.harbour import Scenario, make_scenario
from asv.sim import (
    OUTCOMES,
    Controller,
    Disturbance,
    Episode,
    ForceNoise,
    PlantConfig,
    force_noise_schedule,
    run_episode,
)
from asv.vessel import CYBERSHIP_II, VesselParams

L, B = CYBERSHIP_II.length, CYBERSHIP_II.beam
TAU_MAX = np.array(CYBERSHIP_II.tau_max)


def ref_hull(pose) -> Polygon:
    x, y, psi = (float(v) for v in pose[:3])
    body = [(-L / 2, -B / 2), (L / 4, -B / 2), (L / 2, 0.0), (L / 4, B / 2), (-L / 2, B / 2)]
    c, s = math.cos(psi), math.sin(psi)
    return Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])


class Constant:
    """Commands the same force at every step."""

    def __init__(self, tau=(0.0, 0.0, 0.0)) -> None:
        self.tau = np.asarray(tau, dtype=float)
        self.calls: list[float] = []

    def reset(self, scenario: Scenario) -> None:
        self.calls = []

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        self.calls.append(t)
        return self.tau.copy()


class RaisesInAct(Constant):
    def __init__(self, exc: BaseException | None = None) -> None:
        super().__init__()
        self.exc = exc or ValueError("boom from act")

    def act(self, t, state):
        if t >= 0.45:
            raise self.exc
        return super().act(t, state)


class RaisesInReset(Constant):
    def __init__(self, exc: Exception) -> None:
        super().__init__()
        self.exc = exc

    def reset(self, scenario):
        raise self.exc


class NanAfter(Constant):
    def act(self, t, state):
        return np.array([np.nan, 0.0, 0.0]) if t >= 0.25 else np.zeros(3)


class WithDiagnostics(Constant):
    def __init__(self) -> None:
        super().__init__()
        self.k = 0
        self.planned_path = np.array([[0.0, 0.0], [1.0, 1.0]])

    def act(self, t, state):
        self.k += 1
        return np.zeros(3)

    def step_diagnostics(self):
        return {"solve_time": 0.001 * self.k, "status": 0}


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return make_scenario(0)


@pytest.fixture(scope="module")
def mid(scenario) -> Scenario:
    """Scenario 0 with the spawn moved to the middle of the waterway, heading east."""
    return dataclasses.replace(scenario, spawn=(7.0, 0.0, 0.0))


def assert_consistent(ep: Episode, dt: float = 0.1) -> None:
    n = len(ep.t)
    assert ep.eta.shape == (n, 3) and ep.nu.shape == (n, 3)
    assert ep.tau.shape == (n - 1, 3) and ep.tau_cmd.shape == (n - 1, 3)
    np.testing.assert_allclose(ep.t, np.arange(n) * dt)
    for values in ep.diagnostics.values():
        assert values.shape == (n - 1,)
    assert np.all((ep.eta[:, 2] > -math.pi) & (ep.eta[:, 2] <= math.pi))


# ---------------------------------------------------------------------- protocol edge cases
def test_hand_written_controllers_satisfy_the_protocol():
    assert isinstance(Constant(), Controller)
    assert set(OUTCOMES) == {
        "docked",
        "collision",
        "traffic_collision",
        "timeout",
        "planner_failure",
        "solver_failure",
        "controller_error",
        "invalid_state",
    }


def test_solver_failure_is_an_outcome_of_its_own(mid):
    ep = run_episode(mid, RaisesInAct(SolverFailure("no plan left")), PlantConfig(max_time=5.0))
    assert ep.outcome == "solver_failure"
    assert "no plan left" in ep.message and "t=0.50" in ep.message
    assert_consistent(ep)


def test_keyboard_interrupt_in_act_propagates(mid):
    with pytest.raises(KeyboardInterrupt):
        run_episode(mid, RaisesInAct(KeyboardInterrupt()), PlantConfig(max_time=5.0))


def test_act_raising_is_a_controller_error(mid):
    ep = run_episode(mid, RaisesInAct(), PlantConfig(max_time=5.0))
    assert ep.outcome == "controller_error"
    assert "boom from act" in ep.message and "ValueError" in ep.message
    assert "t=0.50" in ep.message
    assert_consistent(ep)
    assert len(ep.t) == 6  # steps at t = 0.0 .. 0.4 ran; the one at t = 0.5 raised
    assert len(ep.step_seconds) == len(ep.tau)


def test_reset_raising_planning_failure(mid):
    ep = run_episode(mid, RaisesInReset(PlanningFailure("no path, sorry")), PlantConfig())
    assert ep.outcome == "planner_failure"
    assert ep.message == "no path, sorry"
    assert_consistent(ep)
    assert ep.t.tolist() == [0.0]
    np.testing.assert_array_equal(ep.eta[0], mid.spawn)
    assert ep.path is None


def test_reset_raising_other_error(mid):
    ep = run_episode(mid, RaisesInReset(KeyError("solver")), PlantConfig())
    assert ep.outcome == "controller_error"
    assert ep.message.startswith("reset:") and "KeyError" in ep.message
    assert_consistent(ep)


def test_wrong_force_shape_is_a_controller_error(mid):
    ep = run_episode(mid, Constant((1.0, 0.0)), PlantConfig(max_time=1.0))
    assert ep.outcome == "controller_error"
    assert_consistent(ep)
    assert len(ep.t) == 1


def test_nan_force_is_invalid_state(mid):
    ep = run_episode(mid, NanAfter(), PlantConfig(max_time=5.0))
    assert ep.outcome == "invalid_state"
    assert "non-finite" in ep.message and "t=0.30" in ep.message
    assert_consistent(ep)
    assert len(ep.t) == 4  # t = 0.0, 0.1, 0.2, 0.3: the NaN at t = 0.3 is never applied
    assert np.all(np.isfinite(ep.tau)) and np.all(np.isfinite(ep.eta))


def test_nan_force_step_seconds_match_steps(mid):
    ep = run_episode(mid, NanAfter(), PlantConfig(max_time=5.0))
    assert ep.step_seconds.shape == (len(ep.tau),)


def test_infinite_force_is_invalid_state(mid):
    ep = run_episode(mid, Constant((np.inf, 0.0, 0.0)), PlantConfig(max_time=1.0))
    assert ep.outcome == "invalid_state"
    assert len(ep.t) == 1


def test_step_diagnostics_raising_is_a_controller_error(mid):
    class BadDiagnostics(Constant):
        def step_diagnostics(self):
            raise RuntimeError("diagnostics broke")

    ep = run_episode(mid, BadDiagnostics(), PlantConfig(max_time=1.0))
    assert ep.outcome == "controller_error"


def test_diagnostics_and_path_are_recorded(mid):
    ctrl = WithDiagnostics()
    ep = run_episode(mid, ctrl, PlantConfig(max_time=1.0))
    assert ep.outcome == "timeout"
    assert_consistent(ep)
    assert sorted(ep.diagnostics) == ["solve_time", "status"]
    np.testing.assert_allclose(ep.diagnostics["solve_time"], 0.001 * np.arange(1, 11))
    np.testing.assert_array_equal(ep.diagnostics["status"], 0.0)
    np.testing.assert_array_equal(ep.path, ctrl.planned_path)
    assert ep.step_seconds.shape == (10,) and np.all(ep.step_seconds >= 0)


def test_controller_sees_a_copy_of_the_state(mid):
    class Vandal(Constant):
        def act(self, t, state):
            state[:] = 99.0
            return np.zeros(3)

    ep = run_episode(mid, Vandal(), PlantConfig(max_time=0.5))
    assert ep.outcome == "timeout"
    assert np.all(np.abs(ep.eta[:, :2] - mid.spawn[:2]) < 1e-9)


# -------------------------------------------------------------------------------- outcomes
def test_driving_into_a_pier_is_a_collision(scenario):
    # Heading north from mid waterway at x = 7.0, the centre of the pier between bays 1 and 2.
    sc = dataclasses.replace(scenario, spawn=(7.0, 0.0, math.pi / 2))
    ep = run_episode(sc, Constant((2.0, 0.0, 0.0)), PlantConfig(max_time=30.0))
    assert ep.outcome == "collision"
    assert_consistent(ep)
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    assert ref_hull(ep.eta[-1]).intersects(union)  # the colliding pose is the last one recorded
    assert not any(ref_hull(p).intersects(union) for p in ep.eta[:-1])
    # It hit the pier face at y = 4: the bow is at most one step's travel (0.1 s at < 0.6 m/s)
    # past it, and the hull is still heading north.
    bow_y = ep.eta[-1, 1] + L / 2 * math.sin(ep.eta[-1, 2])
    assert 4.0 <= bow_y <= 4.0 + 0.06 + 1e-9
    assert abs(ep.eta[-1, 0] - 7.0) < 0.05
    assert ep.duration < 15.0


def test_spawn_in_collision_ends_at_once(scenario):
    sc = dataclasses.replace(scenario, spawn=(3.6, 5.5, math.pi / 2))  # inside a pier
    ep = run_episode(sc, Constant(), PlantConfig(max_time=5.0))
    assert ep.outcome == "collision"
    assert ep.t.tolist() == [0.0] and ep.tau.shape == (0, 3)


def test_zero_force_times_out_at_max_time(mid):
    ctrl = Constant()
    ep = run_episode(mid, ctrl, PlantConfig(max_time=2.0))
    assert ep.outcome == "timeout"
    assert_consistent(ep)
    assert len(ep.t) == 21 and ep.duration == pytest.approx(2.0)
    np.testing.assert_allclose(ctrl.calls, np.arange(20) * 0.1)
    np.testing.assert_allclose(ep.eta, np.tile(mid.spawn, (21, 1)), atol=1e-12)  # calm: at rest
    assert ep.message == ""


def test_max_time_not_a_multiple_of_dt(mid):
    ep = run_episode(mid, Constant(), PlantConfig(max_time=0.25))
    assert ep.outcome == "timeout"
    assert len(ep.t) == 4  # ceil(0.25 / 0.1) = 3 steps


def test_starting_docked_is_docked_without_a_step(scenario):
    sc = dataclasses.replace(scenario, spawn=scenario.target)
    ctrl = Constant()
    ep = run_episode(sc, ctrl, PlantConfig(max_time=5.0))
    assert ep.outcome == "docked" and ep.docked
    assert ep.t.tolist() == [0.0] and ctrl.calls == []


def test_gentle_approach_is_docked(scenario):
    # Start 0.3 m short of the target on the bay axis; a hand-written surge PD brings it in.
    x, y, psi = scenario.target
    inward = math.sin(psi)
    sc = dataclasses.replace(scenario, spawn=(x, y - 0.3 * inward, psi))

    class SurgePD(Constant):
        def act(self, t, s):
            along = math.cos(s[2]) * (x - s[0]) + math.sin(s[2]) * (y - s[1])
            return np.array([1.0 * along - 8.0 * s[3], 0.0, 0.0])

    ep = run_episode(sc, SurgePD(), PlantConfig(max_time=30.0))
    assert ep.outcome == "docked"
    assert_consistent(ep)
    assert sc.is_docked(ep.eta[-1], ep.nu[-1])
    assert not any(sc.is_docked(e, n) for e, n in zip(ep.eta[:-1], ep.nu[:-1], strict=True))


# ---------------------------------------------------------------------------- saturation
def test_saturation_limits_the_applied_force(mid):
    ep = run_episode(mid, Constant((10.0, -10.0, 10.0)), PlantConfig(max_time=1.0))
    np.testing.assert_array_equal(ep.tau_cmd, np.tile([10.0, -10.0, 10.0], (10, 1)))
    np.testing.assert_array_equal(ep.tau, np.tile([2.0, -1.5, 1.5], (10, 1)))
    # Only the applied force moves the vessel: same motion as commanding the limits exactly.
    ep_lim = run_episode(mid, Constant(TAU_MAX * [1, -1, 1]), PlantConfig(max_time=1.0))
    np.testing.assert_allclose(ep.eta, ep_lim.eta, atol=1e-12)


def test_saturation_with_another_vessel(mid):
    vessel = VesselParams(tau_max=(0.5, 0.4, 0.3))
    ep = run_episode(mid, Constant((-10.0, 10.0, -10.0)), PlantConfig(max_time=0.5), vessel)
    np.testing.assert_array_equal(ep.tau, np.tile([-0.5, 0.4, -0.3], (5, 1)))


def test_surge_from_rest_matches_newton(mid):
    # Over the first step, u grows by X / M11 * dt to first order (damping ~ 0 at rest).
    ep = run_episode(mid, Constant((1.0, 0.0, 0.0)), PlantConfig(max_time=0.1))
    m11 = CYBERSHIP_II.m - CYBERSHIP_II.X_udot
    assert ep.nu[1, 0] == pytest.approx(0.1 / m11, rel=0.01)
    assert ep.nu[1, 1] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------- thruster lag
def test_thruster_lag_first_order_rise(mid):
    T, dt, F = 1.0, 0.1, 1.0
    plant = PlantConfig(max_time=5.0, thrust_time_constant=T)
    ep = run_episode(mid, Constant((F, 0.0, 0.0)), plant)
    assert ep.outcome == "timeout"
    applied = ep.tau[:, 0]
    t_start, t_end = ep.t[:-1], ep.t[1:]
    rise = lambda t: F * (1.0 - np.exp(-t / T))  # noqa: E731
    # The force held over [t_k, t_k+1] lies within the analytic rise over that interval.
    assert np.all(applied >= rise(t_start) - 1e-12)
    assert np.all(applied <= rise(t_end) + 1e-12)
    assert np.all(np.diff(applied) > 0)
    # 63.2 % after one time constant, 99.3 % after five.
    k1 = int(round(T / dt))
    assert rise(t_start[k1]) - 1e-12 <= applied[k1] <= rise(t_end[k1]) + 1e-12
    assert applied[-1] == pytest.approx(F * (1 - math.exp(-5.0)), abs=0.01)
    np.testing.assert_array_equal(ep.tau_cmd[:, 0], F)
    np.testing.assert_array_equal(ep.tau[:, 1:], 0.0)


def test_thruster_lag_from_the_vessel(mid):
    vessel = VesselParams(thrust_time_constant=0.5)
    ep = run_episode(mid, Constant((1.0, 0.0, 0.0)), PlantConfig(max_time=1.0), vessel)
    assert np.all(ep.tau[:, 0] < 1.0)
    assert ep.tau[-1, 0] == pytest.approx(1.0 - math.exp(-1.0 / 0.5), abs=0.05)
    # The plant's value overrides the vessel's: 0 means no lag.
    ep0 = run_episode(
        mid, Constant((1.0, 0.0, 0.0)), PlantConfig(max_time=1.0, thrust_time_constant=0.0), vessel
    )
    np.testing.assert_array_equal(ep0.tau[:, 0], 1.0)


def test_thruster_lag_acts_after_saturation(mid):
    plant = PlantConfig(max_time=3.0, thrust_time_constant=1.0)
    ep = run_episode(mid, Constant((10.0, 0.0, 0.0)), plant)
    assert np.all(ep.tau[:, 0] <= 2.0 * (1 - np.exp(-ep.t[1:] / 1.0)) + 1e-12)


# --------------------------------------------------------------------------- disturbances
def test_gusts_reproduce_with_the_same_seed(mid):
    def run(seed):
        plant = PlantConfig(max_time=6.0, disturbance=Disturbance.named("gusts", seed=seed))
        return run_episode(mid, Constant(), plant)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.eta, b.eta)
    np.testing.assert_array_equal(a.nu, b.nu)
    assert not np.allclose(a.eta, c.eta)
    assert np.abs(a.eta[-1, :2] - mid.spawn[:2]).max() > 1e-3  # the gusts do push it


def test_calm_preset_is_calm(mid):
    plant = PlantConfig(max_time=3.0, disturbance=Disturbance.named("calm", seed=9))
    ep = run_episode(mid, Constant(), plant)
    np.testing.assert_allclose(ep.eta, np.tile(mid.spawn, (len(ep.t), 1)), atol=1e-12)


def test_constant_current_makes_the_vessel_drift_with_it(mid):
    # Surge and sway respond with different time constants (~36 s and ~38 s at low speed) and
    # damping, so the direction bends early on; after 120 s the hull moves with the water.
    for current in [(0.02, -0.02), (0.0, 0.02), (-0.03, 0.0)]:
        plant = PlantConfig(max_time=120.0, disturbance=Disturbance(current=current))
        ep = run_episode(mid, Constant(), plant)
        assert ep.outcome == "timeout", ep.outcome
        moved = ep.eta[-1, :2] - ep.eta[0, :2]
        cur = np.asarray(current)
        cos_angle = moved @ cur / (np.linalg.norm(moved) * np.linalg.norm(cur))
        assert cos_angle > math.cos(math.radians(10)), (current, moved)
        assert np.linalg.norm(moved) < np.linalg.norm(cur) * 120.0  # never faster than the water
        # World-frame velocity at the end: the current's, within 5 %.
        _, _, psi = ep.eta[-1]
        c, s = math.cos(psi), math.sin(psi)
        u, v = ep.nu[-1, :2]
        world = np.array([c * u - s * v, s * u + c * v])
        assert np.linalg.norm(world - cur) < 0.05 * np.linalg.norm(cur)


def test_current_preset_values():
    d = Disturbance.named("current")
    assert d.current == (0.05, -0.05)
    assert Disturbance.named("gusts", seed=5).seed == 5
    assert Disturbance() == Disturbance.named("calm")


def test_unknown_disturbance_name_raises():
    with pytest.raises(ConfigurationError, match="storm"):
        Disturbance.named("storm")


# --------------------------------------------------------------------------- plant config
@pytest.mark.parametrize(
    "kwargs",
    [
        {"dt": 0.0},
        {"dt": -0.1},
        {"substeps": 0},
        {"max_time": 0.0},
        {"max_time": -5.0},
    ],
)
def test_invalid_plant_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        PlantConfig(**kwargs)


def test_negative_thrust_time_constant_raises():
    with pytest.raises(ConfigurationError):
        PlantConfig(thrust_time_constant=-1.0)


@pytest.mark.parametrize("kwargs", [{"dt": float("nan")}, {"max_time": float("inf")}])
def test_non_finite_plant_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        PlantConfig(**kwargs)


def test_fractional_substeps_raises():
    with pytest.raises(ConfigurationError):
        PlantConfig(substeps=1.5)


def test_negative_gust_std_raises():
    with pytest.raises(ConfigurationError):
        Disturbance(gust_std=(-0.1, 0.0, 0.0))


def test_episode_rejects_inconsistent_arrays():
    good = dict(
        t=np.zeros(2),
        eta=np.zeros((2, 3)),
        nu=np.zeros((2, 3)),
        tau=np.zeros((1, 3)),
        tau_cmd=np.zeros((1, 3)),
        outcome="timeout",
        path=None,
        diagnostics={},
    )
    Episode(**good)
    with pytest.raises(ConfigurationError, match="outcome"):
        Episode(**dict(good, outcome="sunk"))
    with pytest.raises(ConfigurationError):
        Episode(**dict(good, eta=np.zeros((3, 3))))
    with pytest.raises(ConfigurationError):
        Episode(**dict(good, tau=np.zeros((2, 3))))
    with pytest.raises(ConfigurationError, match="tau_injected"):
        Episode(**dict(good, tau_injected=np.zeros((2, 3))))
    with pytest.raises(ConfigurationError, match="noise_windows"):
        Episode(**dict(good, noise_windows=np.zeros(2)))


# ------------------------------------------------------------------ injected force noise
NOISE = ForceNoise(fraction=0.5, hold_s=2.0, window_s=10.0, on_fraction=0.5)


def test_force_noise_schedule_is_held_windowed_and_bounded():
    """Piecewise constant over 2 s holds, zero outside the recorded windows, non-zero inside,
    within fraction * tau_max and reaching near it; windows are whole multiples of 10 s."""
    n = 1500
    forces, windows = force_noise_schedule(NOISE, 123, 0.1, n, TAU_MAX)
    assert forces.shape == (n, 3)
    t = np.arange(n) * 0.1
    inside = np.zeros(n, dtype=bool)
    for start, end in windows:
        assert end > start and math.isclose(start / 10.0, round(start / 10.0), abs_tol=1e-9)
        inside |= (t >= start - 1e-9) & (t < end - 1e-9)
    assert np.all(forces[~inside] == 0.0)
    assert np.all(np.abs(forces[inside]) > 0.0)
    assert 0 < inside.sum() < n  # noisy and clean stretches
    blocks = forces.reshape(-1, 20, 3)  # 2 s holds of 20 steps
    assert np.all(blocks == blocks[:, :1])
    bound = 0.5 * TAU_MAX
    assert np.all(np.abs(forces) <= bound + 1e-12)
    assert np.all(np.abs(forces).max(axis=0) > 0.9 * bound)
    # Neighbouring windows are joined: stretches never touch.
    assert np.all(windows[1:, 0] > windows[:-1, 1])


def test_force_noise_share_of_noisy_windows_matches_on_fraction():
    on = []
    for seed in range(200):
        _, windows = force_noise_schedule(NOISE, seed, 0.1, 1500, TAU_MAX)
        on.append(np.sum(windows[:, 1] - windows[:, 0]) / 150.0)
    # 15 windows per run, 200 runs: the mean of 3000 Bernoulli(0.5) is 0.5 +- 0.009 (1 sigma).
    assert abs(np.mean(on) - 0.5) < 0.04


def test_force_noise_is_seeded_by_the_scenario():
    a, wa = force_noise_schedule(NOISE, 7, 0.1, 600, TAU_MAX)
    b, wb = force_noise_schedule(NOISE, 7, 0.1, 600, TAU_MAX)
    c, _ = force_noise_schedule(NOISE, 8, 0.1, 600, TAU_MAX)
    assert np.array_equal(a, b) and np.array_equal(wa, wb)
    assert not np.array_equal(a, c)
    off, w_off = force_noise_schedule(ForceNoise(), 7, 0.1, 600, TAU_MAX)
    assert not off.any() and w_off.shape == (0, 2)


def test_every_window_starts_its_own_holds():
    """A 3.3 s window is not a whole number of 0.7 s holds: the holds restart at each window
    (33 steps), so the force is constant over [33 w + 7 j, 33 w + 7 j + 7) within window w."""
    noise = ForceNoise(fraction=0.5, hold_s=0.7, window_s=3.3, on_fraction=1.0)
    forces, windows = force_noise_schedule(noise, 9, 0.1, 330, TAU_MAX)
    np.testing.assert_allclose(windows, [[0.0, 33.0]], atol=1e-9)
    for w in range(10):
        starts = [33 * w + 7 * j for j in range(5)]
        for j, a in enumerate(starts):
            b = min(a + 7, 33 * (w + 1))
            assert np.all(forces[a:b] == forces[a]), (w, j)
            if j:
                assert np.all(forces[a] != forces[a - 1]), (w, j)


def test_a_shorter_schedule_is_the_start_of_a_longer_one():
    """An episode that ends early (docked) recorded exactly the start of the full schedule;
    windows that run past its end are cut there. Odd hold and window lengths included."""
    for noise in (NOISE, ForceNoise(fraction=0.3, hold_s=0.7, window_s=3.3, on_fraction=0.6)):
        full, full_w = force_noise_schedule(noise, 5, 0.1, 1500, TAU_MAX)
        for n in (1, 37, 100, 451):
            part, part_w = force_noise_schedule(noise, 5, 0.1, n, TAU_MAX)
            np.testing.assert_array_equal(part, full[:n])
            cut = np.minimum(full_w[full_w[:, 0] < n * 0.1 - 1e-9], n * 0.1)
            np.testing.assert_allclose(part_w, cut, atol=1e-9)


def test_injected_force_is_added_to_the_command_and_saturated_by_the_plant(mid):
    """The controller's command is recorded as it was given; the plant applies
    clip(command + noise), and the motion is that of commanding the sum directly."""
    cmd = np.array([1.8, -0.2, 0.0])
    plant = PlantConfig(max_time=30.0, force_noise=ForceNoise(fraction=1.0, on_fraction=1.0))
    ep = run_episode(mid, Constant(cmd), plant)
    assert_consistent(ep)
    np.testing.assert_array_equal(ep.tau_cmd, np.tile(cmd, (len(ep.tau), 1)))
    expected, _ = force_noise_schedule(plant.force_noise, mid.seed, 0.1, len(ep.tau), TAU_MAX)
    np.testing.assert_array_equal(ep.tau_injected, expected)
    np.testing.assert_allclose(ep.tau, np.clip(cmd + expected, -TAU_MAX, TAU_MAX), atol=1e-12)
    assert np.any(np.abs(ep.tau[:, 0]) == TAU_MAX[0])  # the sum did saturate
    np.testing.assert_allclose(ep.noise_windows, [[0.0, ep.duration]])

    class Replay(Constant):
        def act(self, t, state):
            return ep.tau[int(round(t / 0.1))]

    again = run_episode(mid, Replay(), PlantConfig(max_time=ep.duration))
    np.testing.assert_allclose(again.eta, ep.eta, atol=1e-12)


def test_injected_force_off_by_default(mid):
    ep = run_episode(mid, Constant((0.5, 0.0, 0.0)), PlantConfig(max_time=2.0))
    assert ep.tau_injected.shape == ep.tau.shape and not ep.tau_injected.any()
    assert ep.noise_windows.shape == (0, 2)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"fraction": -0.1},
        {"fraction": 1.5},
        {"fraction": math.nan},
        {"on_fraction": 2.0},
        {"hold_s": 0.0},
        {"hold_s": 5.0, "window_s": 2.0},
        {"seed": -1},
    ],
)
def test_invalid_force_noise_raises(kwargs):
    with pytest.raises(ConfigurationError, match="ForceNoise"):
        ForceNoise(**kwargs)
