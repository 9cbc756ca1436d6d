"""The reward figure's ``bend`` case: a state before the exact shortest path's bend round clutter.

Checked against geometry (shapely): the state lies on the path, 1.5 m of path before a vertex on
a clutter obstacle's grown outline, and the straight line from it to the pre-docking point is
blocked, so the window really has to see round something.
"""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from asv.errors import ConfigurationError
from asv.families import CLUTTER_KINDS, family_scenario
from asv.harbour import make_scenario
from asv.planner import PlannerConfig, pre_docking_point
from asv.shortest_path import planner_free_space
from irl.figures import BEND_LEAD, bend_state, clutter_bend, preset_seed, reward_figure


@pytest.fixture(scope="module")
def varied():
    return family_scenario("varied", preset_seed("varied"))


def test_the_bend_state_is_on_the_path_before_a_turn_round_clutter(varied):
    points, k = clutter_bend(varied)
    state, history = bend_state(varied)
    path = LineString(points)
    here = Point(state[:2])
    assert path.distance(here) < 1e-9
    # 1.5 m of path from the state to the bend's first vertex.
    assert path.project(Point(points[k])) - path.project(here) == pytest.approx(BEND_LEAD)
    nearest = min(varied.obstacles, key=lambda o: o.polygon.distance(Point(points[k])))
    assert nearest.kind in CLUTTER_KINDS
    # Heading along the path, the history behind the vessel on the path, oldest first.
    tangent = (points[k] - state[:2]) / np.linalg.norm(points[k] - state[:2])
    assert np.allclose([np.cos(state[2]), np.sin(state[2])], tangent, atol=1e-9)
    assert all(path.distance(Point(p)) < 1e-9 for p in history)
    assert np.allclose(history[-1], state[:2])
    assert path.project(Point(history[0])) < path.project(here)


def test_the_straight_way_from_the_bend_state_is_blocked(varied):
    state, _ = bend_state(varied)
    space = planner_free_space(varied)
    goal = pre_docking_point(varied, PlannerConfig().approach_distance)
    assert not space.free.contains(LineString([state[:2], goal]))


def test_paper_scenarios_have_no_clutter_to_bend_round():
    for seed in range(3):
        scenario = make_scenario(seed)
        assert clutter_bend(scenario) is None
        with pytest.raises(ConfigurationError, match="no clutter"):
            bend_state(scenario)


@pytest.mark.slow
def test_the_varied_figure_draws_the_bend_front_and_inside(tmp_path, varied):
    summary = reward_figure(tmp_path / "f.png", family="varied")
    assert (tmp_path / "f.png").stat().st_size > 0
    assert summary["family"] == "varied" and summary["seed"] == varied.seed
    assert list(summary["cases"]) == ["bend", "front", "inside"]
    assert np.allclose(summary["cases"]["bend"]["state"], bend_state(varied)[0])


def test_the_route_row_draws_the_learned_route_from_the_spawn_and_its_pace(tmp_path):
    """One state and the route row: the route starts at the spawn and ends at the target, and
    the pace's least value is the learned one near a hull (below the cruise)."""
    from irl.route import load_route

    summary = reward_figure(
        tmp_path / "f.png", seed=0, state=np.array([2.0, 0.0, 0.0]), route="route-rules"
    )
    assert (tmp_path / "f.png").stat().st_size > 0
    row = summary["route"]
    assert row["route"] == "route-rules" and row["route_points"] > 10
    assert row["pace_mps_min"] < 0.8 * load_route("route-rules").cruise
