"""The shortest free-water distance to the target and the cost_to_go term built on it: checked
against shapely's geometry, and in closed loop from the trap the straight goal pull had."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely

from asv.harbour import make_scenario
from asv.planner import footprint_radius
from asv.sim import Plant, PlantConfig
from benchmarks.config import BenchConfig
from benchmarks.docking import scenario_of
from mpc.config import TermSpec
from mpc.controller import VARIANTS, make_controller
from mpc.cost_to_go import GeodesicMap
from mpc.costs import CostToGo
from mpc.problem import StepInputs

METRICATION = 1.0 / np.cos(np.pi / 8)  # worst ratio of an 8-connected path to a straight line


@pytest.fixture(scope="module")
def trap():
    """Test scenario 12 and the pose where mpc-handcrafted sat still for 125 s (current
    0.05 m/s): bow in, in the free bay beside the goal, 2.43 m from the target."""
    scenario = scenario_of(BenchConfig(scenarios=13), 12)
    return scenario, np.array([4.318, 5.28, 1.626])


def _free_points(scenario, gmap, n, rng):
    x0, y0, x1, y1 = scenario.config.bounds
    pts = rng.uniform((x0, y0), (x1, y1), size=(4 * n, 2))
    ok = [np.isfinite(gmap.distance_at(*p)) and gmap._clearance_at(*p) >= gmap.inflate for p in pts]  # noqa: SLF001
    return pts[np.array(ok)][:n]


def test_the_distance_is_a_path_length_around_the_obstacles(trap):
    scenario, pose = trap
    gmap = GeodesicMap(scenario)
    obstacles = scenario.obstacle_union
    target = np.asarray(scenario.target[:2])
    assert gmap.distance_at(*target) == 0.0
    rng = np.random.default_rng(0)
    for p in _free_points(scenario, gmap, 200, rng):
        d, straight = gmap.distance_at(*p), float(np.hypot(*(p - target)))
        assert d >= straight - gmap.resolution, (p, d, straight)
        segment = shapely.LineString([p, target])
        if shapely.distance(segment, obstacles) > gmap.inflate + gmap.resolution:
            # In plain sight of the target: a straight line up to the lattice's metrication.
            assert d <= METRICATION * straight + 2 * gmap.resolution, (p, d, straight)
    # From the bay beside the goal the path goes out round the pier head: far longer than
    # the straight line through the pier.
    assert gmap.distance_at(*pose[:2]) > np.hypot(*(pose[:2] - target)) + 2.0


def test_every_waypoint_is_progress_along_a_free_chord(trap):
    """From anywhere in free water but the target the waypoint is a different point, nearer
    the target along the path, and the straight chord to it keeps the clearance (shapely's
    exact distance, not the lattice): the pull never vanishes and never points into a pier."""
    scenario, _ = trap
    gmap = GeodesicMap(scenario)
    obstacles = scenario.obstacle_union
    rng = np.random.default_rng(1)
    for p in _free_points(scenario, gmap, 300, rng):
        w = gmap.waypoint(*p, 1.5)
        if np.allclose(w, scenario.target[:2]):
            continue
        assert np.hypot(*(w - p)) > 0.3, (p, w)
        assert gmap.distance_at(*w) < gmap.distance_at(*p) - 0.3, (p, w)
        chord = shapely.LineString([p, w])
        assert shapely.distance(chord, obstacles) >= gmap.inflate - gmap.resolution, (p, w)
    # Where the target is in sight within the lookahead, the waypoint is the target itself.
    near = np.asarray(scenario.target[:2]) + np.array([0.0, -1.0])
    assert np.array_equal(gmap.waypoint(*near, 1.5), np.asarray(scenario.target[:2]))


def test_the_term_gives_the_waypoint_of_the_measured_position(trap):
    scenario, pose = trap
    term = CostToGo()
    state = np.array([*pose, 0.0, 0.0, 0.0])
    value = term.values(StepInputs(0.0, state, scenario))["waypoint"]
    hull = footprint_radius(scenario.vessel_length, scenario.vessel_beam)
    gmap = GeodesicMap(scenario, inflate=hull, min_clearance=term.min_clearance)
    assert np.array_equal(value, gmap.waypoint(*pose[:2], term.lookahead))
    assert value[1] < pose[1] - 0.5  # out of the bay first, not through the pier
    other = make_scenario(5)
    assert term.geodesic_map(other).scenario is other  # a new scenario, a new map
    assert term.geodesic_map(scenario).scenario is scenario


def _from_the_trap(spec, scenario, pose, seconds):
    plant = Plant(PlantConfig(max_time=seconds))
    plant.reset(scenario, np.array([*pose, 0.0, 0.0, 0.0]))
    controller = make_controller(spec)
    controller.reset(scenario)
    for k in range(int(round(seconds / 0.1))):
        plant.step(controller.act(0.1 * k, plant.measure()))
        if plant.is_docked():
            return True, plant.state
    return False, plant.state


@pytest.mark.slow
def test_the_vessel_leaves_the_bay_beside_the_goal_and_docks(trap):
    """Calm water, at rest where the straight goal pull trapped mpc-handcrafted: with the
    cost_to_go term it backs out round the pier and docks; the straight pull alone (the
    variant as it was: goal_pose everywhere, no cost_to_go) stays where it is."""
    scenario, pose = trap
    spec = VARIANTS["mpc-handcrafted-no-observer"]
    docked, _ = _from_the_trap(spec, scenario, pose, 60.0)
    assert docked
    old_terms = tuple(
        replace(
            t, options=tuple((k, v) for k, v in t.options if k not in ("active_within", "ramp"))
        )
        if t.name == "goal_pose"
        else t
        for t in spec.terms
        if t.name != "cost_to_go"
    )
    assert TermSpec("cost_to_go", 1.0) not in old_terms
    docked_old, state = _from_the_trap(replace(spec, terms=old_terms), scenario, pose, 20.0)
    assert not docked_old
    assert np.hypot(*(state[:2] - pose[:2])) < 0.3  # it sat still


def test_the_route_keeps_the_hull_radius_like_the_exact_shortest_path():
    """The term's route against a second implementation, the exact visibility-graph path
    (asv.shortest_path) with the same clearance: no shorter (it takes no gap the hull cannot
    turn in), and longer only by the lattice's metrication. Varied scenario 12 of the test
    split is where a 0.3 m clearance let the route squeeze between a pontoon and the quay
    (7.6 m to go instead of about 15 m) and mpc-learned stalled against the learned reward."""
    from asv.families import family_scenario
    from asv.shortest_path import FreeSpace

    rng = np.random.default_rng(2)
    for seed, points in ((2774424488, [(16.55, -4.38)]), (3, []), (11, [])):
        scenario = family_scenario("varied", seed)
        gmap = CostToGo().geodesic_map(scenario)
        assert gmap.inflate == footprint_radius(scenario.vessel_length, scenario.vessel_beam)
        space = FreeSpace(
            [o.polygon for o in scenario.obstacles], scenario.config.bounds, gmap.inflate
        )
        target = tuple(scenario.target[:2])
        for p in [*points, *map(tuple, _free_points(scenario, gmap, 8, rng))]:
            if not space.contains(p):
                continue
            exact = space.path(p, target).length
            d = gmap.distance_at(*p)
            assert exact - gmap.resolution <= d <= METRICATION * exact + 0.5, (seed, p, d, exact)
