"""The NMPC and traffic: tracks from observed poses, the moving-obstacle rows against shapely,
and closed loop (without the rows the vessel is run down; with them it docks clear)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.hull import hull_polygon
from asv.sim import PlantConfig, run_episode
from asv.traffic import TrafficState, TrafficVessel
from asv.traffic_tracker import TrafficTracker
from benchmarks.traffic_encounters import rows_off
from mpc.config import ConstraintConfig, MpcConfig, SolverConfig
from mpc.constraints import disc_centres_numpy, hull_discs
from mpc.controller import make_controller
from mpc.problem import BuildContext, StepInputs
from mpc.traffic import TrafficAvoidance


def _observe(tracker, state, steps, dt=0.1):
    for _ in range(steps):
        state.step(dt)
        tracker.update(state.observe())


def test_the_tracker_estimates_a_constant_velocity_from_positions_alone():
    v = TrafficVessel("transit", ((0.0, 0.0), (30.0, 12.0)), 0.35)
    state, tracker = TrafficState((v,)), TrafficTracker()
    tracker.update(state.observe())
    assert tracker.speeds() == {0: 0.0}  # seen once: no velocity yet
    _observe(tracker, state, 30)
    assert tracker.speeds()[0] == pytest.approx(0.35, rel=0.01)
    # Its constant-velocity prediction 4 s ahead is where the vessel will be.
    box = tracker.predict([state.t + 4.0])[0, 0]
    expected = v.pose_at_time(state.t + 4.0)
    assert box[:2] == pytest.approx(expected[:2], abs=0.01)
    assert box[2:4] == pytest.approx([1.0, 0.4])
    assert box[4] == pytest.approx(math.atan2(12.0, 30.0))


def test_the_tracker_sees_a_stop_and_drops_a_vessel_that_left():
    v = TrafficVessel("transit", ((0.0, 0.0), (3.0, 0.0)), 0.3, pause_at_m=1.5, pause_s=10.0)
    state, tracker = TrafficState((v,)), TrafficTracker()
    tracker.update(state.observe())
    _observe(tracker, state, 50)  # 5 s: stopped at 1.5 m since 0 s + 5 s
    _observe(tracker, state, 20)  # 2 s into the stop
    assert tracker.speeds()[0] < 0.02
    _observe(tracker, state, 200)  # on to the end, where it vanishes
    assert tracker.tracks == {}


def _context(horizon=5, dt=0.2):
    offsets, radius = hull_discs(1.255, 0.29, 3)
    return BuildContext(horizon, dt, (2.0, 1.5, 1.5), offsets, radius, n_boxes=1, margin=0.05)


def test_every_state_the_rows_allow_keeps_the_hull_clear_of_the_predicted_vessel():
    """Against shapely: sample poses near the traffic at each stage; every pose that satisfies
    the stage's rows has its footprint >= margin from the predicted traffic hull."""
    ctx = _context()
    v = TrafficVessel("transit", ((-3.0, 0.4), (5.0, 0.4)), 0.3, length=2.0, beam=0.8)
    state, tracker = TrafficState((v,)), TrafficTracker()
    tracker.update(state.observe())
    _observe(tracker, state, 30)
    term = TrafficAvoidance("soft", slots=2, margin=0.3, growth=0.05)
    reference = np.zeros((ctx.horizon + 1, 6))
    reference[:, 0] = np.linspace(0.0, 0.5, ctx.horizon + 1)  # the plan goes east at y = 0
    inputs = StepInputs(
        t=state.t, state=reference[0], scenario=None, reference=reference, context=ctx,
        traffic=tracker,
    )  # fmt: skip
    planes = term.planes(inputs)  # (N, discs, slots, 3)
    assert planes.shape == (ctx.horizon, 3, 2, 3)
    rng = np.random.default_rng(0)
    allowed = 0
    for k in range(ctx.horizon):
        t_k = state.t + ctx.dt * (k + 1)
        hull = hull_polygon(v.length, v.beam, v.pose_at_time(t_k))
        margin = term.margin + term.growth * ctx.dt * (k + 1)
        poses = np.column_stack(
            [rng.uniform(-2, 4, 400), rng.uniform(-2.5, 3.0, 400), rng.uniform(-3, 3, 400)]
        )
        centres = disc_centres_numpy(poses, ctx.disc_offsets)  # (P, discs, 2)
        p = planes[k]  # (discs, slots, 3)
        g = np.einsum("pdc,dsc->pds", centres, p[..., :2]) - p[..., 2]
        ok = np.all(g >= 0, axis=(1, 2))
        allowed += ok.sum()
        for pose in poses[ok]:
            foot = hull_polygon(1.255, 0.29, tuple(pose))
            assert foot.distance(hull) >= margin - 0.03  # 0.03: tracker error after 3 s
    assert allowed > 500  # the test looked at many allowed poses, not a few


def test_empty_slots_and_no_traffic_give_inactive_rows():
    ctx = _context()
    term = TrafficAvoidance("hard", slots=3)
    reference = np.zeros((ctx.horizon + 1, 6))
    inputs = StepInputs(t=0.0, state=reference[0], scenario=None, reference=reference, context=ctx)
    planes = term.planes(inputs)
    centres = disc_centres_numpy(reference[1:], ctx.disc_offsets)
    g = np.einsum("kdc,kdsc->kds", centres, planes[..., :2]) - planes[..., 2]
    assert np.all(g > 1e3)  # far away: rows that never bind


def test_traffic_options_are_checked():
    for bad in ({"traffic": "maybe"}, {"traffic_slots": 0}, {"traffic_margin": -1.0}):
        with pytest.raises(ConfigurationError, match="traffic"):
            ConstraintConfig(**bad)
    assert ConstraintConfig(collision="hard").traffic_mode == "hard"
    assert ConstraintConfig(traffic="off").traffic_mode == "off"
    with pytest.raises(ConfigurationError, match="traffic"):
        MpcConfig(
            solver=SolverConfig(name="fatrop"),
            constraints=ConstraintConfig(collision="hard", traffic="soft"),
        )
    with pytest.raises(ConfigurationError, match="slots"):
        TrafficAvoidance(slots=99)


def _crossing_scenario(seed: int = 3):
    """A vessel that does not give way, timed to cross the docking vessel's way: it passes
    the point where the traffic-free episode of ``mpc-handcrafted`` is at 35 % of its time."""
    scenario = make_scenario(seed)
    # Recorded from that episode (seed 3): at t = 7.5 s the vessel is at (3.51, -1.44).
    t_star, (px, py), speed = 7.5, (3.51, -1.44), 0.3
    x0 = max(px - speed * t_star, scenario.config.bounds[0] + 1.5)
    vessel = TrafficVessel(
        "transit", ((x0, py), (px + 6.0, py)), speed, length=1.8, beam=0.7, yields=False,
        start_s=max(0.0, t_star - (px - x0) / speed),
    )  # fmt: skip
    return dataclasses.replace(scenario, traffic=(vessel,))


def _least_distance(scenario, episode) -> float:
    vessel = scenario.traffic[0]
    return min(
        scenario.footprint(episode.eta[k]).distance(vessel.hull(tuple(episode.traffic[k, 0])))
        for k in range(len(episode.t))
        if np.all(np.isfinite(episode.traffic[k, 0]))
    )


def test_without_the_traffic_rows_the_vessel_is_run_down_and_with_them_it_docks_clear():
    scenario = _crossing_scenario()
    with_rows = make_controller("mpc-handcrafted")
    without = rows_off(with_rows)
    plant = PlantConfig(max_time=60.0)
    blind = run_episode(scenario, without, plant)
    assert blind.outcome == "traffic_collision"
    seeing = run_episode(scenario, with_rows, plant)
    assert seeing.outcome == "docked"
    assert _least_distance(scenario, seeing) >= 0.25
    # The problem with traffic rows was built for this scenario only: without traffic the
    # controller solves the problem without them.
    assert any(c.name == "traffic" for c in with_rows.constraints)
    with_rows.reset(make_scenario(3))
    assert not any(c.name == "traffic" for c in with_rows.constraints)


def test_a_warm_start_meets_each_traffic_row_with_the_least_slack_and_leaves_others_alone():
    # A vessel's keep-out water can jump between steps (its kind latches); the shifted plan's
    # slacks then leave the new rows violated, and IPOPT from that start can fail many steps
    # in a row (docs/traffic.md). FilledSlacks fills them as the NLP would.
    import casadi as ca

    from mpc.problem import FilledSlacks, slack_groups

    controller = make_controller("mpc-handcrafted")
    assert not isinstance(controller.solver, FilledSlacks)  # no traffic: solved as before
    controller.reset(_crossing_scenario())
    solver, nlp = controller.solver, controller.nlp
    assert isinstance(solver, FilledSlacks)
    rng = np.random.default_rng(0)
    w0, p = rng.normal(size=nlp.layout.size), rng.normal(size=nlp.p.shape[0])
    w = solver.fill(w0, p)
    g = np.asarray(ca.Function("g", [nlp.w, nlp.p], [nlp.g])(w, p)).reshape(-1)
    slacks = tuple((c.name, c.n_slack(controller.context)) for c in controller.constraints)
    traffic = slack_groups(nlp, slacks, kinds=("traffic",))
    assert len(traffic) == controller.config.horizon
    filled = [s for _, s in traffic]
    for rows, s in traffic:
        margin = g[rows] - nlp.lbg[rows]
        assert margin.min() == pytest.approx(0.0, abs=1e-9) if w[s] > 0 else margin.min() >= 0
    assert np.count_nonzero(w[filled]) > 0  # random planes: some stages were violated
    others = np.setdiff1d(np.arange(len(w0)), filled)
    np.testing.assert_array_equal(w[others], w0[others])  # the static rows' slacks too


@pytest.mark.slow
def test_with_its_traffic_slacks_filled_ipopt_docks_past_a_vessel_already_across_its_way():
    # Paper test scenario 3 of benchmarks.traffic_encounters: the crossing vessel's 1.8 m hull
    # is across the way from the start. From the shifted plan's slacks IPOPT failed step
    # after step and the vessel was run down at 3.5 s; with them filled it docks clear.
    from asv.dataset import scenario_seed
    from asv.metrics import min_traffic_distance
    from benchmarks.traffic_encounters import crossing

    scenario = make_scenario(scenario_seed(0, "test", 3))
    on = make_controller("mpc-handcrafted")
    off = rows_off(on)
    plant = PlantConfig(max_time=60.0)
    busy = dataclasses.replace(
        scenario, traffic=(crossing(scenario, run_episode(scenario, off, plant)),)
    )
    filled = run_episode(busy, on, plant)
    assert filled.outcome == "docked"
    assert min_traffic_distance(busy, filled) >= 0.3
    on.strategy.solver = on.solver.solver  # the same IPOPT, its warm start's slacks as shifted
    plain = run_episode(busy, on, plant)
    assert plain.outcome == "traffic_collision"
