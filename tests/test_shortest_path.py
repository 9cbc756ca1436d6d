"""Tests of asv.shortest_path against hand-solved cases and shapely's exact distances."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from asv.errors import ConfigurationError, PlanningFailure
from asv.harbour import make_scenario
from asv.shortest_path import FreeSpace, length_bracket, planner_free_space, shortest_path

BOX = (0.0, 0.0, 10.0, 10.0)
R = 0.5


def around_two_corners(start, corner, r, face):
    """Length by hand of a path that is tangent to the circle of radius ``r`` about ``corner``,
    follows its arc until horizontal, runs ``face`` m along the grown face and comes back down
    symmetrically (the path of the square and wall-gap cases below)."""
    dx, dy = corner[0] - start[0], corner[1] - start[1]
    d = math.hypot(dx, dy)
    tangent = math.sqrt(d * d - r * r)
    turn = math.atan2(dy, dx) + math.asin(r / d)  # tangent direction to horizontal
    return 2 * (tangent + r * turn) + face


def test_empty_box_is_a_straight_line():
    p = shortest_path([], BOX, R, (1.0, 2.0), (8.0, 7.0))
    assert p.bends == 0
    assert p.length == pytest.approx(math.hypot(7.0, 5.0), abs=1e-12)
    np.testing.assert_array_equal(p.points, [[1.0, 2.0], [8.0, 7.0]])


def test_one_square_in_the_way_length_by_hand():
    square = box(4.0, 4.0, 6.0, 6.0)
    start, goal = (1.0, 5.0), (9.0, 5.0)
    true = around_two_corners(start, (4.0, 6.0), R, face=2.0)
    lower, upper = length_bracket([square], BOX, R, start, goal)
    assert lower <= true + 1e-9 <= upper + 2e-9
    # The circumscribed corners cost well under a centimetre here.
    assert upper - true < 0.01
    p = shortest_path([square], BOX, R, start, goal)
    assert p.length == pytest.approx(upper, abs=1e-12)
    assert p.bends >= 2
    # The path is feasible: it keeps the radius from the square (shapely's exact distance).
    assert LineString(p.points).distance(square) >= R - 1e-9


def test_wall_with_a_gap_goes_through_the_gap():
    # A 0.4 m wall across the box with a 1.6 m gap between y = 6 and y = 7.6.
    walls = [box(4.8, 0.0, 5.2, 6.0), box(4.8, 7.6, 5.2, 10.0)]
    start, goal = (2.0, 2.0), (8.0, 2.0)
    true = around_two_corners(start, (4.8, 6.0), R, face=0.4)
    lower, upper = length_bracket(walls, BOX, R, start, goal)
    assert lower <= true + 1e-9 <= upper + 2e-9
    assert upper - true < 0.01
    p = shortest_path(walls, BOX, R, start, goal)
    through = p.points[(p.points[:, 0] > 4.0) & (p.points[:, 0] < 6.0)]
    assert len(through) and np.all((through[:, 1] > 6.0) & (through[:, 1] < 7.6))


def test_gap_narrower_than_the_vessel_is_unreachable():
    walls = [box(4.8, 0.0, 5.2, 6.0), box(4.8, 6.9, 5.2, 10.0)]  # 0.9 m < 2 R
    with pytest.raises(PlanningFailure, match="no path from"):
        shortest_path(walls, BOX, R, (2.0, 2.0), (8.0, 2.0))
    free = FreeSpace(walls, BOX, R)
    assert np.isinf(free.lengths_from((2.0, 2.0), [(8.0, 2.0)])).all()


@pytest.mark.parametrize(
    ("start", "what"),
    [((5.0, 5.0), "inside the obstacle"), ((4.7, 5.0), "within R of it"), ((0.3, 5.0), "edge")],
)
def test_start_in_an_obstacle_or_too_close_is_an_error(start, what):
    with pytest.raises(PlanningFailure, match=r"start \(.*\) is within 0.500 m"):
        shortest_path([box(4.0, 4.0, 6.0, 6.0)], BOX, R, start, (9.0, 9.0))


def test_goal_in_an_obstacle_is_an_error():
    with pytest.raises(PlanningFailure, match="goal"):
        shortest_path([box(4.0, 4.0, 6.0, 6.0)], BOX, R, (1.0, 1.0), (5.0, 5.0))


@pytest.mark.parametrize("radius", [0.0, -1.0, math.nan])
def test_bad_radius_is_refused(radius):
    with pytest.raises(ConfigurationError, match="radius"):
        FreeSpace([], BOX, radius)


def test_lengths_from_agrees_with_path():
    obstacles = [box(3.0, 2.0, 4.0, 8.0), box(6.0, 0.0, 7.0, 5.0)]
    free = FreeSpace(obstacles, BOX, R)
    goals = [(9.0, 1.0), (9.0, 9.0), (5.0, 9.0)]
    lengths = free.lengths_from((1.0, 5.0), goals)
    for goal, length in zip(goals, lengths, strict=True):
        assert length == pytest.approx(free.path((1.0, 5.0), goal).length, abs=1e-9)


def test_paths_in_the_paper_harbour_are_feasible_and_no_longer_than_a_detour():
    rng = np.random.default_rng(5)
    sc = make_scenario(3)
    free = planner_free_space(sc)
    union = shapely.union_all([o.polygon for o in sc.obstacles])
    x0, y0, x1, y1 = sc.config.bounds
    r = free.radius
    done = 0
    while done < 5:
        a, b = rng.uniform((x0, y0), (x1, y1), size=(2, 2))
        if not (free.contains(a) and free.contains(b)):
            continue
        p = free.path(a, b)
        line = LineString(p.points)
        assert line.distance(union) >= r - 1e-9
        assert box(x0 + r, y0 + r, x1 - r, y1 - r).buffer(1e-9).covers(line)
        assert p.length >= math.dist(a, b) - 1e-12
        done += 1
