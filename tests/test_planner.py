"""Tests of asv.planner: the clearance field and the edge checker against shapely's exact
distances, and RRT* plans checked edge by edge with shapely."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, box

from asv.errors import ConfigurationError
from asv.harbour import HarbourConfig, Scenario, make_scenario
from asv.planner import (
    ClearanceField,
    EdgeChecker,
    PlannerConfig,
    PlanningFailure,
    footprint_radius,
    make_edge_checker,
    plan_path,
    pre_docking_point,
)
from asv.vessel import CYBERSHIP_II

L, B = CYBERSHIP_II.length, CYBERSHIP_II.beam
CFG = HarbourConfig()
PLAN_SEEDS = (0, 1, 2)


def exact_clearance(scenario: Scenario, x: float, y: float) -> float:
    """Distance to the nearest obstacle; 0 inside one or outside the basin."""
    union = shapely.union_all([o.polygon for o in scenario.obstacles])
    p = Point(x, y)
    if not box(*scenario.config.bounds).contains(p) or union.contains(p):
        return 0.0
    return float(p.distance(union))


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return make_scenario(0)


@pytest.fixture(scope="module")
def union(scenario):
    return shapely.union_all([o.polygon for o in scenario.obstacles])


@pytest.fixture(scope="module")
def checker(scenario) -> EdgeChecker:
    return make_edge_checker(scenario, PlannerConfig())


@pytest.fixture(scope="module")
def plans():
    """Default plans (10 000 RRT* iterations) for a few seeds."""
    out = {}
    for seed in PLAN_SEEDS:
        sc = make_scenario(seed)
        out[seed] = (sc, plan_path(sc))
    return out


# --------------------------------------------------------------------------- clearance field
def test_footprint_radius_holds_the_footprint(scenario):
    r = footprint_radius(L, B)
    assert r == pytest.approx(math.hypot(L / 2, B / 2))
    for psi in np.linspace(-math.pi, math.pi, 13):
        foot = scenario.footprint((3.0, 1.0, psi))
        assert Point(3.0, 1.0).hausdorff_distance(foot) <= r + 1e-12


def test_clearance_field_agrees_with_shapely(scenario, checker):
    field = checker.field
    assert field.lookup_error == pytest.approx(0.05 * math.sqrt(2) / 2)
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = CFG.bounds
    for _ in range(400):
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        assert abs(field(x, y) - exact_clearance(scenario, x, y)) <= field.lookup_error + 1e-12


def test_clearance_field_known_values(scenario, checker):
    field = checker.field
    # Mid waterway at x = 7.6 (the middle of a bay, 4 m from the rows' near edges): the nearest
    # obstacles are the pier corners (6.8, +-4) and (7.2, +-4), or a moored vessel further in.
    expected = exact_clearance(scenario, 7.0, 0.0)
    assert expected == pytest.approx(4.0)
    assert field(7.0, 0.0) == pytest.approx(4.0, abs=field.lookup_error)
    assert field(3.6, 5.5) == 0.0  # inside a pier
    assert field(-100.0, 0.0) == 0.0 and field(0.0, 100.0) == 0.0  # off the lattice


def test_clearance_field_coarse_resolution(scenario):
    field = ClearanceField(scenario, 0.2)
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y = rng.uniform(-2.3, 16.3), rng.uniform(-7.3, 7.3)
        assert abs(field(x, y) - exact_clearance(scenario, x, y)) <= field.lookup_error + 1e-12


# ------------------------------------------------------------------------------ edge checker
def test_edge_checker_never_accepts_an_edge_too_close(scenario, union, checker):
    rng = np.random.default_rng(42)
    x0, y0, x1, y1 = CFG.bounds
    accepted = 0
    for _ in range(3000):
        a = (rng.uniform(x0, x1), rng.uniform(-4.5, 4.5))
        # Short and long edges, some ending inside the bays.
        b = (a[0] + rng.normal(0, 3.0), a[1] + rng.normal(0, 3.0))
        if checker.edge_valid(*a, *b):
            accepted += 1
            d = LineString([a, b]).distance(union)
            assert d >= checker.radius, (a, b, d)
            assert box(x0, y0, x1, y1).contains(LineString([a, b]))
    assert accepted > 300, "the random edges should include many valid ones"


def test_edge_checker_accepts_edges_with_enough_room(scenario, union, checker):
    # Anything that keeps radius + 2 lookup errors + min_step is certainly accepted.
    margin = checker.radius + 2 * checker.field.lookup_error + checker.min_step + 1e-9
    rng = np.random.default_rng(7)
    tested = 0
    for _ in range(2000):
        a = (rng.uniform(-1, 15), rng.uniform(-3, 3))
        b = (a[0] + rng.normal(0, 3.0), a[1] + rng.normal(0, 2.0))
        if LineString([a, b]).distance(union) >= margin:
            tested += 1
            assert checker.edge_valid(*a, *b), (a, b)
    assert tested > 300


def test_edge_checker_hand_placed_edges(checker):
    # Along the waterway's centre line: 4 m from the piers, 2 m from the end walls.
    assert checker.edge_valid(1.0, 0.0, 13.0, 0.0)
    assert checker.edge_valid(13.0, 0.0, 1.0, 0.0)
    # Through the pier between bays 0 and 1.
    assert not checker.edge_valid(1.9, 0.0, 3.6, 5.5)
    # Across the waterway into a wall beyond the end.
    assert not checker.edge_valid(1.0, 0.0, -3.0, 0.0)
    # Outside the basin altogether.
    assert not checker.edge_valid(-50.0, 0.0, -40.0, 0.0)
    # A zero-length edge is as valid as its point.
    assert checker.edge_valid(5.0, 0.0, 5.0, 0.0)
    assert not checker.edge_valid(3.6, 5.5, 3.6, 5.5)
    assert checker.point_valid(5.0, 0.0) and not checker.point_valid(3.6, 5.5)


def test_edge_checker_radius_boundary(scenario):
    # A straight edge parallel to the end wall face x = -2 at a known distance.
    field = ClearanceField(scenario, 0.05)
    ch = EdgeChecker(field, radius=0.5, min_step=0.01)
    far = -2.0 + 0.5 + 2 * field.lookup_error + 0.02
    near = -2.0 + 0.5 - 0.01
    assert ch.edge_valid(far, -2.0, far, 2.0)
    assert not ch.edge_valid(near, -2.0, near, 2.0)
    assert not ch.edge_valid(1.0, 0.0, near, 0.0)


def test_make_edge_checker_radius(scenario):
    cfg = PlannerConfig(safety_margin=0.3)
    ch = make_edge_checker(scenario, cfg)
    assert ch.radius == pytest.approx(math.hypot(L / 2, B / 2) + 0.3)
    assert ch.required == pytest.approx(ch.radius + ch.field.lookup_error)


# ------------------------------------------------------------------------------------ plans
@pytest.mark.slow
@pytest.mark.parametrize("seed", PLAN_SEEDS)
def test_plan_keeps_clearance_on_every_edge(plans, seed):
    sc, plan = plans[seed]
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    assert plan.clearance_radius == pytest.approx(math.hypot(L / 2, B / 2) + 0.12)
    pts = plan.points
    assert pts.ndim == 2 and pts.shape[1] == 2 and len(pts) >= 3
    for k in range(len(pts) - 1):
        d = LineString([pts[k], pts[k + 1]]).distance(union)
        assert d >= plan.clearance_radius, (k, d)
    assert box(*sc.config.bounds).contains(LineString(pts))


@pytest.mark.slow
@pytest.mark.parametrize("seed", PLAN_SEEDS)
def test_plan_starts_at_spawn_and_enters_the_bay_along_its_axis(plans, seed):
    sc, plan = plans[seed]
    pts = plan.points
    np.testing.assert_allclose(pts[0], sc.spawn[:2], atol=1e-12)
    np.testing.assert_allclose(pts[-1], sc.target[:2], atol=1e-12)
    # The last edge: same x as the bay centre, from the waterway into the goal bay.
    (ax, ay), (bx, by) = pts[-2], pts[-1]
    assert ax == pytest.approx(sc.target[0], abs=1e-9) and bx == pytest.approx(sc.target[0])
    side = 1.0 if sc.goal_bay < 4 else -1.0
    assert side * ay < 4.0 < side * by + 1e-12  # starts in the waterway, ends past the entrance
    assert sc.goal_polygon.contains(Point(bx, by))
    assert LineString([pts[-2], pts[-1]]).crosses(sc.goal_polygon.exterior)
    assert abs(ay) == pytest.approx(4.0 - 1.3)  # approach_distance out from the entrance
    assert tuple(pts[-2]) == pytest.approx(pre_docking_point(sc, 1.3))


@pytest.mark.slow
@pytest.mark.parametrize("seed", PLAN_SEEDS)
def test_plan_runs_exactly_the_iterations_and_reports_lengths(plans, seed):
    _, plan = plans[seed]
    assert plan.iterations == PlannerConfig().iterations == 10_000
    seg = np.linalg.norm(np.diff(plan.points, axis=0), axis=1)
    assert plan.length == pytest.approx(seg.sum())
    assert plan.rrt_cost == pytest.approx(seg[:-1].sum(), rel=1e-9)
    # A path can be no shorter than the straight line.
    sc = make_scenario(seed)
    assert plan.length >= math.dist(sc.spawn[:2], sc.target[:2]) - 1e-9


@pytest.mark.parametrize("iterations", [10, 333, 1000])
def test_exact_iteration_count(scenario, checker, iterations):
    plan = plan_path(scenario, PlannerConfig(iterations=iterations), checker)
    assert plan.iterations == iterations


def test_same_seed_same_path_in_one_process(checker):
    cfg = PlannerConfig(iterations=1500)
    sc0 = make_scenario(0)
    first = plan_path(sc0, cfg, checker)
    for seed in (3, 4):  # other plans in between must not change the next plan for seed 0
        plan_path(make_scenario(seed), cfg)
    again = plan_path(sc0, cfg)  # a fresh checker as well
    np.testing.assert_array_equal(first.points, again.points)
    assert first.rrt_cost == again.rrt_cost


def test_different_seeds_different_paths():
    cfg = PlannerConfig(iterations=1500)
    sc = make_scenario(0)
    other = dataclasses.replace(sc, seed=1)  # same geometry, another RRT* seed
    a, b = plan_path(sc, cfg), plan_path(other, cfg)
    assert a.points.shape != b.points.shape or not np.array_equal(a.points, b.points)


def test_large_safety_margin_blocks_the_bay(scenario):
    cfg = PlannerConfig(safety_margin=1.6, iterations=100)
    # Grown by 0.64 + 1.6 m, the 3 m wide bay has no valid point on its axis.
    with pytest.raises(PlanningFailure):
        plan_path(scenario, cfg)
    # With the spawn in the middle of the waterway (4 m from both rows) it is the final
    # approach, not the spawn, that fails.
    mid = dataclasses.replace(scenario, spawn=(scenario.target[0], 0.0, 0.0))
    with pytest.raises(PlanningFailure, match="final approach"):
        plan_path(mid, cfg)


def test_spawn_too_close_is_a_planning_failure(scenario):
    near_pier = dataclasses.replace(scenario, spawn=(3.6, 3.5, 0.0))
    with pytest.raises(PlanningFailure, match="spawn"):
        plan_path(near_pier, PlannerConfig(iterations=100))


def test_too_few_iterations_is_a_planning_failure():
    # One RRT* iteration finds no exact solution for seed 0 (deterministic: OMPL is seeded).
    sc = make_scenario(0)
    with pytest.raises(PlanningFailure, match="no path in 1 iterations"):
        plan_path(sc, PlannerConfig(iterations=1))


def test_planning_failure_is_an_asv_error():
    from asv.errors import AsvError

    assert issubclass(PlanningFailure, AsvError)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"iterations": 0},
        {"safety_margin": 0.0},
        {"field_resolution": -0.05},
        {"min_step": 0.0},
        {"approach_distance": 0.0},
    ],
)
def test_invalid_planner_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        PlannerConfig(**kwargs)


def test_pre_docking_point_both_sides():
    for seed in range(20):
        sc = make_scenario(seed)
        x, y = pre_docking_point(sc, 1.0)
        assert x == sc.target[0]
        assert y == pytest.approx(3.0 if sc.target[1] > 0 else -3.0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", PLAN_SEEDS)
def test_rrt_star_is_no_shorter_than_the_exact_shortest_path(plans, seed):
    from asv.shortest_path import planner_free_space

    sc, plan = plans[seed]
    approach = pre_docking_point(sc, PlannerConfig().approach_distance)
    # The inscribed corners give a lower bound of the true shortest length (asv.shortest_path).
    exact = planner_free_space(sc, outer=False).path(sc.spawn[:2], approach)
    assert plan.rrt_cost >= exact.length - 1e-9


def test_clearance_field_sees_clutter_in_the_water(scenario):
    """Any obstacle that is not the layout's own structure (buoys, pontoons ...) is an obstacle
    to the planner, not only moored vessels."""
    from asv.harbour import Obstacle

    buoy = Point(3.0, 0.0).buffer(0.3)
    sc = dataclasses.replace(scenario, obstacles=(*scenario.obstacles, Obstacle("buoy", buoy)))
    field = ClearanceField(sc, 0.05)
    assert field(3.0, 0.0) == 0.0
    assert field(3.0, 1.0) == pytest.approx(0.7, abs=field.lookup_error)
    assert ClearanceField(scenario, 0.05)(3.0, 0.0) > 1.0
