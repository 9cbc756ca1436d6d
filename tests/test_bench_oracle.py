"""The oracle OCP: its corridor against shapely geometry, its solution against the plant's own
numeric model and the harbour's collision test, and its tracked run in the simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import OracleFailure
from asv.families import family_scenario
from asv.harbour import Obstacle, make_scenario
from asv.planner import PlannerConfig, footprint_radius, make_edge_checker, pre_docking_point
from asv.reference import build_reference
from asv.sim import run_episode
from asv.vessel import CYBERSHIP_II, VesselModel
from benchmarks.oracle import (
    OracleConfig,
    OracleController,
    corridor,
    harbour_boxes,
    separating_half_plane,
    solve_min_time,
)

# Test scenario 3 of seed 0: a short docking (the expert needs about 35 s).
SCENARIO = make_scenario(scenario_seed(0, "test", 3))
# Its OCP duration (s) before the corridor followed the shortest path (two boxes, RRT* warm
# start): a straight corridor must keep it.
SCENARIO_OCP_BEFORE = 13.826729
# Varied test scenario 1 of seed 0: a pontoon across the straight way to the goal.
VARIED = family_scenario("varied", scenario_seed(0, "test", 1))
CLEARANCE_RADIUS = footprint_radius(CYBERSHIP_II.length, CYBERSHIP_II.beam)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 11, 12])
def test_harbour_boxes_are_free_water_that_holds_spawn_and_target(seed):
    scenario = make_scenario(seed)
    waterway, column = harbour_boxes(scenario)
    for b in (waterway, column):
        assert box(*b).intersection(scenario.obstacle_union).area == pytest.approx(0.0, abs=1e-12)
    assert box(*column).contains(scenario.footprint(scenario.target))
    assert box(*waterway).contains(scenario.footprint(scenario.spawn))
    assert box(*column).intersects(box(*waterway))


def test_half_plane_separates_a_square_from_a_segment_as_solved_by_hand():
    square = box(0.0, 0.0, 1.0, 1.0)
    # Above the square: y >= 1 + margin.
    n, b = separating_half_plane(np.array([[-1.0, 2.0], [3.0, 2.0]]), square, margin=0.1)
    np.testing.assert_allclose(n, [0.0, -1.0], atol=1e-12)
    assert b == pytest.approx(-1.1)
    # Diagonal segment on x + y = 3: the line x + y = 2 through the corner (1, 1).
    n, b = separating_half_plane(np.array([[3.0, 0.0], [0.0, 3.0]]), square)
    np.testing.assert_allclose(n, -np.ones(2) / math.sqrt(2), atol=1e-12)
    assert b == pytest.approx(-math.sqrt(2))
    with pytest.raises(OracleFailure, match="touches the convex hull"):
        separating_half_plane(np.array([[0.5, -1.0], [0.5, 2.0]]), square)


def _blocked(scenario, obstacle):
    """``scenario`` with ``obstacle`` added (a hand-made piece of clutter)."""
    return dataclasses.replace(scenario, obstacles=(*scenario.obstacles, obstacle))


def _check_corridor(scenario, route, margin):
    """Every region is free water, holds the vessel on its segment at any heading, and
    consecutive regions share their path vertex."""
    for i, region in enumerate(route.regions):
        poly = region.polygon()
        assert poly.intersection(scenario.obstacle_union).area == pytest.approx(0.0, abs=1e-9)
        seg = LineString(route.path[i : i + 2])
        assert poly.buffer(1e-9).contains(seg.buffer(CLEARANCE_RADIUS - margin, quad_segs=32))
    for i in range(len(route.regions) - 1):
        vertex = route.path[i + 1 : i + 2]
        assert route.regions[i].contains(vertex) and route.regions[i + 1].contains(vertex)


def test_corridor_bends_round_a_hand_made_block_and_excludes_it():
    paper = make_scenario(6)  # a 7.8 m straight way from the spawn to the pre-docking point
    approach = pre_docking_point(paper, PlannerConfig().approach_distance)
    mid = 0.5 * (np.array(paper.spawn[:2]) + np.array(approach))
    block = box(mid[0] - 0.3, mid[1] - 0.3, mid[0] + 0.3, mid[1] + 0.3)
    scenario = _blocked(paper, Obstacle("anchored", block))
    assert LineString([paper.spawn[:2], approach]).intersects(block)
    route = corridor(scenario, margin=0.05)
    assert len(route.path) >= 4  # spawn, a bend, pre-docking point, target
    assert all(len(r.offsets) == 1 for r in route.regions[:-1])  # the block, once per segment
    _check_corridor(scenario, route, margin=0.05)
    # The region's polygon and its point test agree (points off the boundary by > 1 mm).
    rng = np.random.default_rng(0)
    for region in route.regions:
        poly = region.polygon()
        x0, y0, x1, y1 = region.box
        pts = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1], size=(400, 2))
        pts = pts[[poly.exterior.distance(Point(p)) > 1e-3 for p in pts]]
        np.testing.assert_array_equal(region.contains(pts), [poly.contains(Point(p)) for p in pts])
    # The shortest path keeps the planner's radius from the block.
    radius = CLEARANCE_RADIUS + PlannerConfig().safety_margin
    assert LineString(route.path).distance(block) >= radius - 1e-9


def test_paper_corridor_is_the_straight_line_in_the_old_boxes():
    route = corridor(SCENARIO, margin=0.05)
    approach = pre_docking_point(SCENARIO, PlannerConfig().approach_distance)
    np.testing.assert_allclose(
        route.path, [SCENARIO.spawn[:2], approach, SCENARIO.target[:2]], atol=1e-12
    )
    assert [r.box for r in route.regions] == list(harbour_boxes(SCENARIO, 0.05))
    assert all(len(r.offsets) == 0 for r in route.regions)


def test_varied_corridor_is_free_water():
    route = corridor(VARIED, margin=0.05)
    _check_corridor(VARIED, route, margin=0.05)


@pytest.fixture(scope="module")
def solved():
    model = VesselModel(CYBERSHIP_II)
    checker = make_edge_checker(SCENARIO, PlannerConfig())
    config = OracleConfig()
    route = corridor(SCENARIO, config.margin)
    warm = build_reference(route.path, SCENARIO.spawn[2], model, checker)
    return warm, config, solve_min_time(SCENARIO, warm, config, route=route)


def test_paper_ocp_is_unchanged_by_the_shortest_path_corridor(solved):
    _, _, sol = solved
    assert sol.duration == pytest.approx(SCENARIO_OCP_BEFORE, abs=1e-3)


def test_ocp_reaches_target_at_rest_faster_than_expert_within_limits(solved):
    warm, config, sol = solved
    assert sol.status == "Solve_Succeeded"
    np.testing.assert_allclose(sol.x[0], [*SCENARIO.spawn, 0, 0, 0], atol=1e-8)
    target = np.array(SCENARIO.target)
    assert sol.x[-1, :2] == pytest.approx(target[:2], abs=1e-6)
    assert math.cos(sol.x[-1, 2] - target[2]) == pytest.approx(1.0, abs=1e-9)
    assert np.abs(sol.x[-1, 3:]).max() < 1e-6
    assert sol.duration < 0.6 * warm.duration  # the expert flies slowly on purpose
    limit = config.thrust_fraction * np.array(CYBERSHIP_II.tau_max)
    assert np.all(np.abs(sol.tau) <= limit + 1e-6)


def test_ocp_nodes_are_collision_free_with_margin(solved):
    _, config, sol = solved
    for pose in sol.x[:, :3]:
        assert not SCENARIO.in_collision(pose)
        assert SCENARIO.clearance(pose) >= config.margin - 1e-6


def test_ocp_states_follow_the_simulators_dynamics(solved):
    # Integrate each interval with the plant's numeric model (fine RK4 sub-steps): an
    # independent check that the transcription uses the one definition of the dynamics.
    _, _, sol = solved
    model = VesselModel(CYBERSHIP_II)
    for k in range(0, len(sol.tau), 7):
        h = sol.t[k + 1] - sol.t[k]
        if h < 1e-6:
            continue
        x = model.step(sol.x[k], sol.tau[k], h, substeps=20)
        x[2] = sol.x[k + 1, 2] + math.remainder(x[2] - sol.x[k + 1, 2], 2 * math.pi)
        np.testing.assert_allclose(x, sol.x[k + 1], atol=2e-3)


def test_registered_oracle_docks_in_the_simulator_near_its_ocp_time():
    import benchmarks.oracle  # noqa: F401 - registers "oracle"

    oracle = controllers.build("oracle", model=None)
    assert isinstance(oracle, OracleController)
    episode = run_episode(SCENARIO, oracle)
    assert episode.outcome == "docked", episode.message
    assert 0.8 * oracle.solution.duration <= episode.duration <= oracle.solution.duration + 5.0


def test_bad_oracle_config_is_refused():
    from asv.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="thrust_fraction"):
        OracleConfig(thrust_fraction=1.5)
    with pytest.raises(ConfigurationError, match="nodes"):
        OracleConfig(nodes=(1, 40))


@pytest.fixture(scope="module")
def varied_episode():
    import benchmarks.oracle  # noqa: F401 - registers "oracle"

    oracle = controllers.build("oracle", model=None)
    return oracle, run_episode(VARIED, oracle)


@pytest.mark.slow
def test_varied_oracle_hull_never_touches_clutter_across_the_straight_way(varied_episode):
    approach = pre_docking_point(VARIED, PlannerConfig().approach_distance)
    straight = LineString([VARIED.spawn[:2], approach])
    clutter = [o.polygon for o in VARIED.obstacles if o.kind in ("anchored", "pontoon", "buoy")]
    assert any(straight.intersects(c) for c in clutter)  # the test's premise
    oracle, _ = varied_episode
    assert len(oracle.corridor.path) >= 4  # the corridor bends
    # The OCP's trajectory between its nodes, every 0.05 s (the OCP's own integrator).
    for pose in oracle.reference.eta:
        assert not VARIED.footprint(pose).intersects(VARIED.obstacle_union), pose
    assert np.all(np.abs(oracle.solution.tau) <= 0.9 * np.array(CYBERSHIP_II.tau_max) + 1e-6)


@pytest.mark.slow
def test_varied_oracle_docks_in_the_simulator(varied_episode):
    oracle, episode = varied_episode
    assert episode.outcome == "docked", episode.message
    assert episode.duration <= oracle.solution.duration + 5.0
    np.testing.assert_allclose(oracle.solution.x[0, 3:], VARIED.spawn_velocity, atol=1e-8)
