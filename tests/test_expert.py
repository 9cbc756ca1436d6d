"""Tests of the expert (asv.expert, asv.reference): gains against the analytic pole-placement
formulas, the reference against its limits, and full episodes checked step by step with
shapely."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

import asv.expert
from asv.errors import ConfigurationError, PlanningFailure
from asv.expert import (
    PDDesign,
    PDGains,
    PDTracker,
    ReplanPolicy,
    RrtStarPdExpert,
    design_pd_gains,
    replan_seed,
)
from asv.harbour import DockingTolerance, make_scenario
from asv.planner import PlannerConfig, make_edge_checker, plan_path
from asv.reference import ReferenceConfig, build_reference
from asv.sim import Disturbance, ForceNoise, PlantConfig, run_episode
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams

SEEDS = (0, 1, 2)
MODEL = VesselModel()
TAU_MAX = np.array(CYBERSHIP_II.tau_max)
L, B = CYBERSHIP_II.length, CYBERSHIP_II.beam


def ref_hull(pose) -> Polygon:
    x, y, psi = (float(v) for v in pose[:3])
    body = [(-L / 2, -B / 2), (L / 4, -B / 2), (L / 2, 0.0), (L / 4, B / 2), (-L / 2, B / 2)]
    c, s = math.cos(psi), math.sin(psi)
    return Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def episodes():
    """One full expert episode per seed, with the expert's plan and reference."""
    out = {}
    for seed in SEEDS:
        sc = make_scenario(seed)
        expert = RrtStarPdExpert()
        ep = run_episode(sc, expert)
        out[seed] = (sc, ep, expert.diagnostics)
    return out


@pytest.fixture(scope="module")
def reference_case():
    """A reference built directly, without the simulator."""
    sc = make_scenario(4)
    cfg = PlannerConfig(iterations=3000)
    checker = make_edge_checker(sc, cfg)
    plan = plan_path(sc, cfg, checker)
    return sc, plan, checker, build_reference(plan.points, sc.spawn[2], MODEL, checker)


# ----------------------------------------------------------------------------------- gains
@pytest.mark.parametrize(
    "design",
    [PDDesign(), PDDesign(wn=(0.5, 0.7, 1.3), zeta=(0.6, 0.8, 0.95))],
)
def test_pd_gains_match_analytic_formulas(design):
    gains = design_pd_gains(MODEL, design)
    m = np.diag(MODEL.mass_matrix())  # M11, M22, M33
    p = CYBERSHIP_II
    d = np.array([-p.X_u, -p.Y_v, -p.N_r])
    np.testing.assert_allclose(m, MODEL.mass_diagonal())
    np.testing.assert_allclose(d, MODEL.linear_damping_diagonal())
    wn, zeta = np.array(design.wn), np.array(design.zeta)
    np.testing.assert_allclose(gains.kp, wn**2 * m, rtol=1e-8)
    np.testing.assert_allclose(gains.kd, 2 * zeta * wn * m - d, rtol=1e-8)


def test_pd_gains_default_values_by_hand():
    gains = design_pd_gains(MODEL)
    # M11 = 23.8 + 2 = 25.8, M22 = 23.8 + 10 = 33.8, M33 = 1.76 + 1 = 2.76.
    assert gains.kp == pytest.approx((0.64 * 25.8, 0.64 * 33.8, 1.0 * 2.76))
    assert gains.kd == pytest.approx(
        (2 * 0.9 * 0.8 * 25.8 - 0.72253, 2 * 0.9 * 0.8 * 33.8 - 0.88965, 2 * 0.9 * 2.76 - 1.9)
    )


@pytest.mark.parametrize(
    "design",
    [
        PDDesign(),
        PDDesign(wn=(0.5, 0.7, 1.3), zeta=(0.6, 0.8, 0.95)),
        PDDesign(wn=(0.4, 0.6, 0.9), zeta=(1.3, 1.5, 2.0)),  # overdamped: two real poles
    ],
)
def test_closed_loop_poles_per_dof(design):
    gains = design_pd_gains(MODEL, design)
    m, d = MODEL.mass_diagonal(), MODEL.linear_damping_diagonal()
    for i in range(3):
        # m e'' + d e' = -Kp e - Kd e'
        a_cl = np.array([[0.0, 1.0], [-gains.kp[i] / m[i], -(d[i] + gains.kd[i]) / m[i]]])
        poles = np.linalg.eigvals(a_cl)
        wn, zeta = design.wn[i], design.zeta[i]
        # Product and sum of the poles: wn^2 and -2 zeta wn, for any zeta.
        assert np.prod(poles).real == pytest.approx(wn**2, rel=1e-8)
        assert np.sum(poles).real == pytest.approx(-2 * zeta * wn, rel=1e-8)
        if zeta < 1:
            assert np.abs(poles) == pytest.approx([wn, wn], rel=1e-8)
            assert -poles.real / np.abs(poles) == pytest.approx([zeta, zeta], rel=1e-8)
        else:
            assert np.all(np.abs(poles.imag) < 1e-9) and np.all(poles.real < 0)


def test_critically_damped_design():
    design = PDDesign(wn=(0.8, 0.8, 1.0), zeta=(1.0, 1.0, 1.0))
    gains = design_pd_gains(MODEL, design)
    m, d = MODEL.mass_diagonal(), MODEL.linear_damping_diagonal()
    np.testing.assert_allclose(gains.kp, np.array(design.wn) ** 2 * m, rtol=1e-8)
    np.testing.assert_allclose(gains.kd, 2 * np.array(design.wn) * m - d, rtol=1e-8)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"wn": (0.8, 0.8)},
        {"zeta": (0.9, 0.9, 0.9, 0.9)},
        {"wn": (0.0, 0.8, 1.0)},
        {"zeta": (0.9, -0.1, 0.9)},
    ],
)
def test_invalid_pd_design_raises(kwargs):
    with pytest.raises(ConfigurationError):
        PDDesign(**kwargs)


def test_tracker_force_by_hand():
    """At a pose off the reference, the PD law in the body frame, computed by hand."""
    plan = np.array([[1.0, 0.0], [5.0, 0.0]])
    ref = build_reference(plan, 0.0, MODEL)
    gains = PDGains(kp=(1.0, 2.0, 3.0), kd=(0.5, 0.5, 0.5))
    tracker = PDTracker(MODEL, gains, feedforward=False)
    t = ref.duration + 1.0  # after the end: reference holds (5, 0, 0) at rest
    psi = 0.3
    state = np.array([4.9, 0.05, psi, 0.01, 0.0, 0.02])
    dx, dy = 5.0 - 4.9, 0.0 - 0.05
    e = np.array(
        [math.cos(psi) * dx + math.sin(psi) * dy, -math.sin(psi) * dx + math.cos(psi) * dy, -psi]
    )
    expected = np.array(gains.kp) * e + np.array(gains.kd) * (0.0 - state[3:])
    np.testing.assert_allclose(tracker.force(ref, t, state), np.clip(expected, -TAU_MAX, TAU_MAX))
    # A large error saturates every component.
    far = np.array([-10.0, 10.0, psi + 2.0, 0.0, 0.0, 0.0])
    out = tracker.force(ref, t, far)
    assert np.all(np.abs(out) <= TAU_MAX + 1e-15)
    assert np.count_nonzero(np.isclose(np.abs(out), TAU_MAX)) >= 2


@pytest.mark.parametrize(
    "state",
    [
        [4.9, 0.05, 0.3, np.nan, np.nan, np.nan],  # NaN velocity
        [4.9, 0.05, np.nan, 0.1, 0.0, 0.0],  # NaN heading
        [4.9, 0.05, np.inf, 0.1, 0.0, 0.0],
        [np.nan, 0.05, 0.3, 0.1, 0.0, 0.0],
        [4.9, 0.05, 1e6, 0.0, 0.0, 0.0],
        [1e4, -1e4, 0.3, 1e3, -1e3, 1e2],  # far away and fast
    ],
)
def test_tracker_force_finite_and_bounded_on_odd_states(state):
    plan = np.array([[1.0, 0.0], [5.0, 0.0]])
    ref = build_reference(plan, 0.0, MODEL)
    tracker = PDTracker(MODEL, design_pd_gains(MODEL))
    state = np.array(state)
    out = tracker.force(ref, 1.0, state)
    assert out.shape == (3,) and np.all(np.isfinite(out))
    assert np.all(np.abs(out) <= TAU_MAX)
    if not np.all(np.isfinite(state[:3])):
        # No pose to track: it damps the known motion only (a brake, against the velocity).
        nu = np.nan_to_num(state[3:], nan=0.0)
        np.testing.assert_allclose(out, MODEL.saturate(-np.array(tracker.kd) * nu))
    elif not np.all(np.isfinite(state[3:])):
        # A velocity it cannot see counts as zero: the force is the one at rest.
        at_rest = tracker.force(ref, 1.0, np.array([*state[:3], 0.0, 0.0, 0.0]))
        np.testing.assert_allclose(out, at_rest)


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        RrtStarPdExpert().act(0.0, np.zeros(6))
    assert RrtStarPdExpert().planned_path is None


# ------------------------------------------------------------------------------- reference
def test_reference_starts_at_spawn_and_ends_at_target_at_rest(reference_case):
    sc, _, _, ref = reference_case
    assert ref.t[0] == 0.0
    np.testing.assert_allclose(ref.eta[0, :2], sc.spawn[:2], atol=1e-9)
    assert wrap(ref.eta[0, 2] - sc.spawn[2]) == pytest.approx(0.0, abs=1e-3)
    np.testing.assert_allclose(ref.eta[-1, :2], sc.target[:2], atol=1e-9)
    assert wrap(ref.eta[-1, 2] - sc.target[2]) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(ref.eta_dot[[0, -1]], 0.0, atol=1e-3)
    np.testing.assert_allclose(ref.nu[[0, -1]], 0.0, atol=1e-3)
    # After the end the reference holds the final pose at rest.
    eta, eta_dot, tau = ref.sample(ref.duration + 10.0)
    np.testing.assert_allclose(eta, ref.eta[-1])
    assert not eta_dot.any() and not tau.any()


def test_reference_is_consistent_and_uniformly_sampled(reference_case):
    _, _, _, ref = reference_case
    dt = ReferenceConfig().dt
    np.testing.assert_allclose(np.diff(ref.t), dt, atol=1e-9)
    n = len(ref.t)
    for arr in (ref.eta, ref.eta_dot, ref.nu, ref.nu_dot, ref.tau_ff):
        assert arr.shape == (n, 3)
        assert np.all(np.isfinite(arr))
    # Integrating the velocity (trapezoid rule) gives back the pose.
    integrated = ref.eta[0] + np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (ref.eta_dot[1:] + ref.eta_dot[:-1]) * dt, axis=0)]
    )
    np.testing.assert_allclose(integrated, ref.eta, atol=0.02)
    # Body velocity is the world velocity rotated by -psi.
    c, s = np.cos(ref.eta[:, 2]), np.sin(ref.eta[:, 2])
    np.testing.assert_allclose(ref.nu[:, 0], c * ref.eta_dot[:, 0] + s * ref.eta_dot[:, 1])
    np.testing.assert_allclose(ref.nu[:, 1], -s * ref.eta_dot[:, 0] + c * ref.eta_dot[:, 1])
    np.testing.assert_allclose(ref.nu[:, 2], ref.eta_dot[:, 2])


def test_reference_feedforward_within_budget(reference_case):
    _, _, _, ref = reference_case
    budget = ReferenceConfig().thrust_budget
    assert np.all(np.abs(ref.tau_ff) <= budget * TAU_MAX + 1e-9)
    M = MODEL.mass_matrix()
    rng = np.random.default_rng(0)
    for k in rng.choice(len(ref.t), 60, replace=False):
        nu, nu_dot = ref.nu[k], ref.nu_dot[k]
        tau = M @ nu_dot + MODEL.coriolis(nu) @ nu + MODEL.damping(nu) @ nu
        np.testing.assert_allclose(ref.tau_ff[k], tau, atol=1e-9)
    # The feedforward is used, not idle: the surge force reaches a sizeable share of its limit.
    assert np.max(np.abs(ref.tau_ff[:, 0])) > 0.05 * TAU_MAX[0]


def test_reference_speed_limits(reference_case):
    _, _, _, ref = reference_case
    cfg = ReferenceConfig()
    speed = np.hypot(ref.eta_dot[:, 0], ref.eta_dot[:, 1])
    assert speed.max() <= cfg.max_speed + 1e-9
    assert speed.max() > 0.3 * cfg.max_speed  # it does move
    assert ref.config.max_speed <= cfg.max_speed


def test_reference_footprint_keeps_the_safety_margin(reference_case):
    sc, _, _, ref = reference_case
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    margin = PlannerConfig().safety_margin
    for k in range(0, len(ref.t), 5):
        assert ref_hull(ref.eta[k]).distance(union) >= margin - 1e-9, k


def test_reference_straight_line_by_hand():
    """Rest to rest along x, starting aligned: a trapezoidal speed profile, computed by hand."""
    base = ReferenceConfig()
    ref = build_reference(np.array([[0.0, 0.0], [6.0, 0.0]]), 0.0, MODEL)
    cfg = ref.config  # time-scaled when 0.3 m/s and 0.03 m/s^2 would need > 60 % of 2 N
    assert cfg.max_speed <= base.max_speed
    scale = cfg.max_speed / base.max_speed
    assert cfg.max_accel == pytest.approx(base.max_accel * scale**2)
    np.testing.assert_allclose(ref.eta[:, 1:], 0.0, atol=1e-12)
    speed = ref.eta_dot[:, 0]
    assert speed.max() == pytest.approx(cfg.max_speed, rel=1e-6)
    assert np.all(speed >= -1e-12)
    # 6 m at v plus the two ramps (v / a each, losing v^2 / a metres), plus 1 s rest each end.
    v, a = cfg.max_speed, cfg.max_accel
    assert ref.duration == pytest.approx(6.0 / v + v / a + 2.0, abs=2 * cfg.dt)
    assert np.max(np.abs(np.gradient(speed, cfg.dt))) <= a * 1.1
    assert np.max(np.abs(ref.tau_ff) / TAU_MAX) <= base.thrust_budget + 1e-9


def test_reference_turn_on_the_spot_at_the_start():
    ref = build_reference(np.array([[0.0, 0.0], [3.0, 0.0]]), math.pi / 2, MODEL)
    assert wrap(ref.eta[0, 2] - math.pi / 2) == pytest.approx(0.0, abs=1e-3)
    assert wrap(ref.eta[-1, 2]) == pytest.approx(0.0, abs=1e-6)
    turning = np.abs(ref.eta_dot[:, 2]) > 1e-3
    first_move = np.argmax(np.hypot(ref.eta_dot[:, 0], ref.eta_dot[:, 1]) > 1e-3)
    assert turning[:first_move].any()  # turns before it moves
    assert np.max(np.abs(ref.eta_dot[:, 2])) <= ReferenceConfig().max_yaw_rate + 1e-6


def test_reference_rejects_degenerate_path():
    with pytest.raises(ConfigurationError):
        build_reference(np.array([[1.0, 1.0], [1.0, 1.0]]), 0.0, MODEL)


@pytest.mark.parametrize("kwargs", [{"max_speed": 0.0}, {"thrust_budget": 1.5}, {"dt": -0.1}])
def test_invalid_reference_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        ReferenceConfig(**kwargs)


# ------------------------------------------------------------------------ full episodes
@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_expert_docks(episodes, seed):
    sc, ep, diag = episodes[seed]
    assert ep.outcome == "docked", ep.message
    tol = DockingTolerance()
    eta, nu = ep.eta[-1], ep.nu[-1]
    assert math.dist(eta[:2], sc.target[:2]) <= tol.position_m
    assert abs(wrap(eta[2] - sc.target[2])) <= tol.heading_rad
    assert math.hypot(nu[0], nu[1]) <= tol.speed_mps
    assert abs(nu[2]) <= tol.yaw_rate_radps
    assert sc.goal_polygon.contains(ref_hull(eta))
    assert ep.duration < PlantConfig().max_time
    np.testing.assert_array_equal(ep.path, diag.plan.points)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_expert_footprint_collision_free_at_every_step(episodes, seed):
    sc, ep, _ = episodes[seed]
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    basin = box(*sc.config.bounds)
    hulls = [ref_hull(pose) for pose in ep.eta]
    hits = shapely.intersects(np.array(hulls, dtype=object), union)
    assert not hits.any(), np.flatnonzero(hits)[:5]
    assert all(basin.contains(h) for h in hulls)
    # The spawn is the first recorded pose, at rest.
    np.testing.assert_allclose(ep.eta[0], sc.spawn)
    np.testing.assert_array_equal(ep.nu[0], 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_expert_commanded_force_within_limits(episodes, seed):
    """What the expert commanded (before the plant saturates it) respects the limits, and its
    unsaturated PD + feedforward demand stays inside them on almost every step of a nominal
    episode (the reference is time-scaled to need at most 60 % of each limit)."""
    sc, ep, diag = episodes[seed]
    assert ep.tau_cmd.shape == ep.tau.shape == (len(ep.t) - 1, 3)
    assert np.all(np.abs(ep.tau_cmd) <= TAU_MAX + 1e-12)
    # The demand, recomputed from the recorded states with a tracker of the expert's gains.
    tracker = PDTracker(MODEL, design_pd_gains(MODEL))
    states = np.hstack([ep.eta, ep.nu])[:-1]
    ref = diag.reference
    demand = np.array([tracker.demand(ref, t, x) for t, x in zip(ep.t[:-1], states, strict=True)])
    np.testing.assert_allclose(ep.tau_cmd, np.clip(demand, -TAU_MAX, TAU_MAX), atol=1e-12)
    inside = np.all(np.abs(demand) <= TAU_MAX, axis=1)
    assert inside.all(), f"{(~inside).sum()} of {len(inside)} steps would saturate"
    # Feedforward within its 60 % budget, and the PD correction on top of it small: the peak
    # demand stays under budget + 10 % of each limit (without the reference's time scaling
    # it reaches 86 % of the sway limit on seeds 1 and 2).
    peak = np.max(np.abs(demand) / TAU_MAX)
    assert peak <= ReferenceConfig().thrust_budget + 0.1, peak
    # No lag by default: the applied force is the saturated command.
    np.testing.assert_allclose(ep.tau, np.clip(ep.tau_cmd, -TAU_MAX, TAU_MAX))


def test_expert_commanded_force_saturated_when_pushed_off_its_reference():
    """Gusts stronger than the thrusters push the vessel off its reference: the demand then
    exceeds the limits and the expert itself (not only the plant) clips what it commands.
    Replanning is off: the demand is recomputed against the one reference of ``reset``."""
    sc = make_scenario(1)
    expert = RrtStarPdExpert(replan=ReplanPolicy(enabled=False))
    storm = Disturbance(gust_std=(4.0, 4.0, 1.0), gust_period=1.0, seed=3)
    ep = run_episode(sc, expert, PlantConfig(max_time=15.0, disturbance=storm))
    assert len(ep.tau_cmd) > 20, ep.outcome
    tracker = PDTracker(MODEL, design_pd_gains(MODEL))
    states = np.hstack([ep.eta, ep.nu])[:-1]
    ref = expert.diagnostics.reference
    demand = np.array([tracker.demand(ref, t, x) for t, x in zip(ep.t[:-1], states, strict=True)])
    assert np.any(np.abs(demand) > TAU_MAX), "the gusts should push the demand past the limits"
    assert np.all(np.abs(ep.tau_cmd) <= TAU_MAX + 1e-12)
    np.testing.assert_allclose(ep.tau_cmd, np.clip(demand, -TAU_MAX, TAU_MAX), atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_expert_tracks_its_reference_within_the_safety_margin(episodes, seed):
    _, ep, diag = episodes[seed]
    ref = diag.reference
    ref_pos = np.array([ref.sample(t)[0][:2] for t in ep.t])
    err = np.hypot(*(ep.eta[:, :2] - ref_pos).T)
    assert err.max() < PlannerConfig().safety_margin


def test_expert_reports_planner_failure():
    sc = make_scenario(0)
    expert = RrtStarPdExpert(planner=PlannerConfig(safety_margin=1.6, iterations=50))
    ep = run_episode(sc, expert, PlantConfig(max_time=1.0))
    assert ep.outcome == "planner_failure"
    assert "too close" in ep.message or "blocked" in ep.message
    assert ep.t.shape == (1,) and ep.tau.shape == (0, 3)


def test_expert_with_another_vessel():
    """A different VesselParams reaches the gains and the limits."""
    vessel = VesselParams(m=30.0, tau_max=(1.0, 1.0, 1.0))
    expert = RrtStarPdExpert(vessel=vessel)
    m = 30.0 + 2.0
    assert expert.gains.kp[0] == pytest.approx(0.64 * m)
    assert np.all(expert.model.tau_max == 1.0)


# ------------------------------------------------------ off-nominal starts and replanning
def fly(sc, nu0, expert, plant=None):
    """Run ``expert`` from the spawn moving at body velocity ``nu0`` (the scenario's
    ``spawn_velocity``); returns the outcome and the states (N+1, 6)."""
    moving = dataclasses.replace(sc, spawn_velocity=tuple(float(v) for v in nu0))
    episode = run_episode(moving, expert, plant or PlantConfig())
    return episode.outcome, np.hstack([episode.eta, episode.nu])


@pytest.mark.slow
def test_expert_converges_from_a_moving_start_without_replanning():
    """0.1 m/s of sway and 0.05 rad/s of yaw at t = 0, against a reference that starts at
    rest: the PD brakes within the replan distance (its error peaks at v / wn-ish, about
    0.1 m), converges and docks, and never replans."""
    sc = make_scenario(1)
    expert = RrtStarPdExpert()
    outcome, states = fly(sc, (0.0, 0.1, 0.05), expert)
    assert outcome == "docked"
    assert expert.diagnostics.replan_times == [] == expert.diagnostics.failed_replan_times
    ref = expert.diagnostics.reference
    err = np.hypot(*(states[:, :2] - [ref.sample(k * 0.1)[0][:2] for k in range(len(states))]).T)
    assert 0.02 < err.max() < ReplanPolicy().distance
    assert sc.is_docked(states[-1, :3], states[-1, 3:])


@pytest.mark.slow
@pytest.mark.parametrize("seed", (2, 5))
def test_expert_replans_when_a_fast_start_carries_it_off_its_reference(seed):
    """0.35 m/s of surge at t = 0: braking at the 2 N limit takes about 0.8 m, so the vessel
    passes the 0.5 m replan distance; the expert replans once from where it is (the new
    reference starts at that pose, at rest) and docks without touching anything."""
    sc = make_scenario(seed)
    expert = RrtStarPdExpert()
    outcome, states = fly(sc, (0.35, 0.0, 0.0), expert)
    diag = expert.diagnostics
    assert outcome == "docked"
    assert len(diag.replan_times) == 1 and diag.failed_replan_times == []
    t_replan = diag.replan_times[0]
    k = round(t_replan / 0.1)
    np.testing.assert_allclose(diag.reference.eta[0, :2], states[k, :2], atol=1e-9)
    # The heading is low-pass filtered in time: the turn 1 s later leaks in a little.
    assert abs(wrap(diag.reference.eta[0, 2] - states[k, 2])) < 1e-3
    assert diag.reference_start == t_replan
    np.testing.assert_allclose(diag.plan.points[0], states[k, :2])
    np.testing.assert_allclose(diag.plan.points[-1], sc.target[:2])
    # The original plan stays the episode's planned path.
    assert not np.allclose(expert.planned_path[0], diag.plan.points[0])
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    hits = shapely.intersects(np.array([ref_hull(p) for p in states], dtype=object), union)
    assert not hits.any()
    # Same start, same replan, same trajectory.
    again = RrtStarPdExpert()
    _, states2 = fly(sc, (0.35, 0.0, 0.0), again)
    assert again.diagnostics.replan_times == diag.replan_times
    np.testing.assert_array_equal(states2, states)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_nominal_expert_never_replans(episodes, seed):
    _, ep, diag = episodes[seed]
    assert diag.replan_times == [] and diag.failed_replan_times == []
    assert diag.reference_start == 0.0


def test_a_failed_replan_keeps_the_reference_and_waits_for_the_cooldown(monkeypatch):
    """RRT* fails on every replan: the expert keeps tracking its first reference and tries
    again only every ``cooldown`` seconds."""
    sc = make_scenario(2)
    expert = RrtStarPdExpert(planner=PlannerConfig(iterations=500))
    expert.reset(sc)
    first = expert.diagnostics.reference
    monkeypatch.setattr(
        asv.expert, "plan_path", lambda *a, **k: (_ for _ in ()).throw(PlanningFailure("no"))
    )
    far = np.array([sc.spawn[0] + 1.0, sc.spawn[1], sc.spawn[2], 0.0, 0.0, 0.0])
    for k in range(120):
        tau = expert.act(k * 0.1, far)
        expected = expert.tracker.force(first, k * 0.1, far)
        np.testing.assert_array_equal(tau, expected)
    diag = expert.diagnostics
    assert diag.reference is first and diag.replan_times == []
    np.testing.assert_allclose(diag.failed_replan_times, [0.0, 5.0, 10.0])


def test_replanning_can_be_switched_off():
    sc = make_scenario(2)
    expert = RrtStarPdExpert(
        planner=PlannerConfig(iterations=500), replan=ReplanPolicy(enabled=False)
    )
    expert.reset(sc)
    far = np.array([sc.spawn[0] + 1.0, sc.spawn[1], sc.spawn[2], 0.0, 0.0, 0.0])
    expert.act(0.0, far)
    assert expert.diagnostics.failed_replan_times == [] == expert.diagnostics.replan_times


def test_replan_seeds_differ_per_replan_and_scenario():
    seeds = {replan_seed(s, n) for s in range(20) for n in range(1, 6)}
    assert len(seeds) == 100
    assert replan_seed(3, 1) == replan_seed(3, 1)


@pytest.mark.parametrize("kwargs", [{"distance": 0.0}, {"distance": math.inf}, {"cooldown": -1.0}])
def test_invalid_replan_policy_raises(kwargs):
    with pytest.raises(ConfigurationError, match="ReplanPolicy"):
        ReplanPolicy(**kwargs)


@pytest.mark.slow
def test_expert_docks_under_force_noise_at_the_full_thrust_limit():
    """DART-style noise of up to each full force limit on the executed force, in the
    noisy windows: the expert corrects and docks, collision-free."""
    sc = make_scenario(4)
    noise = ForceNoise(fraction=1.0)
    ep = run_episode(sc, RrtStarPdExpert(), PlantConfig(force_noise=noise))
    assert ep.outcome == "docked", ep.message
    assert np.abs(ep.tau_injected).max() > 0.5 and len(ep.noise_windows) > 0
    np.testing.assert_allclose(ep.tau, np.clip(ep.tau_cmd + ep.tau_injected, -TAU_MAX, TAU_MAX))
