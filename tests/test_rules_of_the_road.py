"""The rules of the road: encounter kinds and the water each rule keeps the vessel out of."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from asv.rules_of_the_road import (
    BOW_ZONE_M,
    HEAD_ON_SIDE_M,
    LATCH_M,
    RELEASE_M,
    box_polygon,
    encounter_kind,
    keep_out_box,
    keep_out_boxes,
)
from asv.traffic import TrafficState, TrafficVessel
from asv.traffic_tracker import TrafficTracker

EAST = np.array([0.2, 0.0])


@pytest.mark.parametrize(
    ("relative", "theirs", "kind"),
    [
        ((3.0, -3.0), (0.0, 0.3), "crossing-give-way"),  # from starboard, going north
        ((3.0, 3.0), (0.0, -0.3), "crossing-stand-on"),  # from port
        ((5.0, 0.5), (-0.3, 0.0), "head-on"),
        ((5.0, 3.5), (-0.3, 0.0), "crossing-stand-on"),  # opposite courses, but well to port
        ((-3.0, 0.5), (0.3, 0.02), "overtaking"),
        ((3.0, -3.0), (0.0, 0.01), "stopped"),
    ],
)
def test_encounter_kinds_against_hand_made_geometry(relative, theirs, kind):
    assert encounter_kind(EAST, np.array(relative), np.array(theirs)) == kind
    assert encounter_kind(np.zeros(2), np.array(relative), np.array(theirs)) == "stopped"


def test_a_crossing_vessels_box_grows_ahead_of_its_bow_and_a_head_on_ones_to_its_starboard():
    box = np.array([0.0, 0.0, 1.0, 0.4, math.pi / 2])  # 2 m x 0.8 m, bow north
    ahead = box_polygon(keep_out_box(box, "crossing-give-way"))
    assert ahead.contains(shapely.Point(0.0, 1.0 + BOW_ZONE_M - 0.01))
    assert not ahead.contains(shapely.Point(0.0, 1.0 + BOW_ZONE_M + 0.01))
    assert ahead.contains(shapely.Point(0.0, -0.99)) and not ahead.contains(shapely.Point(0, -1.01))
    side = box_polygon(keep_out_box(box, "head-on"))  # bow north: starboard is east (+x)
    assert side.contains(shapely.Point(0.4 + HEAD_ON_SIDE_M - 0.01, 0.0))
    assert not side.contains(shapely.Point(-0.41, 0.0))
    np.testing.assert_array_equal(keep_out_box(box, "overtaking"), box)


def test_keep_out_boxes_grow_only_the_vessels_the_rules_bind_the_vessel_to():
    vessels = (
        TrafficVessel("transit", ((3.0, -6.0), (3.0, 6.0)), 0.3),  # crosses from starboard
        TrafficVessel("transit", ((-6.0, 3.0), (6.0, 3.0)), 0.3),  # overtakes to port
    )
    state, tracker = TrafficState(vessels), TrafficTracker()
    for _ in range(20):
        tracker.update(state.observe())
        state.step(0.1)
    tracker.update(state.observe())
    plain = tracker.predict([state.t])
    grown = keep_out_boxes(tracker, np.zeros(2), EAST, np.array([state.t]))
    assert grown[0, 0, 2] == pytest.approx(plain[0, 0, 2] + BOW_ZONE_M / 2)
    np.testing.assert_allclose(grown[0, 1], plain[0, 1])


def test_a_stack_of_boxes_grows_row_by_row_as_one_box_does():
    stack = np.array([[0.0, 0.0, 1.0, 0.4, 1.5], [1.0, 2.0, 0.9, 0.35, -0.4], [-3, 0.5, 1, 0.4, 3]])
    for kind in ("crossing-give-way", "head-on", "overtaking"):
        rows = [keep_out_box(b, kind) for b in stack]
        np.testing.assert_allclose(keep_out_box(stack, kind), rows)


def _tracked(x: float, y: float, vx: float, vy: float):
    """A tracker holding one 2 m x 0.8 m vessel at (x, y), heading along (vx, vy)."""
    from asv.traffic_tracker import Track

    tracker = TrafficTracker()
    heading = math.atan2(vy, vx) if vx or vy else 0.0
    tracker.tracks[0] = Track(
        np.array([x, y]), np.array([vx, vy]), heading, np.array([2.0, 0.8]), 0.0, updates=5
    )
    return tracker


def test_an_encounter_kind_is_fixed_within_the_latch_distance_while_either_vessel_stops():
    # Crossing from starboard, 3 m off the bow (hull 2.6 m from the vessel: latched).
    tracker = _tracked(3.0, -3.0, 0.0, 0.3)
    track = tracker.tracks[0]
    grown = keep_out_boxes(tracker, np.zeros(2), EAST, np.zeros(1))
    assert track.rule == "crossing-give-way"
    assert grown[0, 0, 2] == pytest.approx(1.0 + BOW_ZONE_M / 2)
    # The docking vessel stops to give way, and then the other vessel stops (it yields):
    # the kind stays, so does the keep-out water ahead of its bow.
    for mine, theirs in ((np.zeros(2), (0.0, 0.3)), (np.zeros(2), (0.0, 0.0))):
        track.velocity = np.array(theirs)
        grown = keep_out_boxes(tracker, np.zeros(2), mine, np.zeros(1))
        assert track.rule == "crossing-give-way"
        assert grown[0, 0, 2] == pytest.approx(1.0 + BOW_ZONE_M / 2)
    # Between the latch and the release distance it holds; beyond the release it is let go,
    # and a stopped vessel is then kept out of by its hull alone.
    between = 0.4 + 0.5 * (LATCH_M + RELEASE_M)  # from its port side (x = 3 - 0.4)
    keep_out_boxes(tracker, np.array([3.0 - between, -3.0]), EAST, np.zeros(1))
    assert track.rule == "crossing-give-way"
    far = keep_out_boxes(tracker, np.array([3.0 - 0.4 - RELEASE_M - 0.1, -3.0]), EAST, np.zeros(1))
    assert track.rule == "" and far[0, 0, 2] == pytest.approx(1.0)


def test_a_binding_kind_far_away_is_not_fixed():
    tracker = _tracked(12.0, -12.0, 0.0, 0.3)  # crossing from starboard, 16 m away
    grown = keep_out_boxes(tracker, np.zeros(2), EAST, np.zeros(1))
    assert tracker.tracks[0].rule == "" and grown[0, 0, 2] > 1.0  # grown, but not fixed
    tracker.tracks[0].velocity = np.zeros(2)
    assert keep_out_boxes(tracker, np.zeros(2), EAST, np.zeros(1))[0, 0, 2] == pytest.approx(1.0)


def test_without_the_latch_each_call_classifies_afresh():
    tracker = _tracked(3.0, -3.0, 0.0, 0.3)  # crossing from starboard, within the latch
    grown = keep_out_boxes(tracker, np.zeros(2), EAST, np.zeros(1), latch=False)
    assert tracker.tracks[0].rule == "" and grown[0, 0, 2] == pytest.approx(1.0 + BOW_ZONE_M / 2)
    tracker.tracks[0].velocity = np.zeros(2)  # it stops: nothing binds any more
    grown = keep_out_boxes(tracker, np.zeros(2), EAST, np.zeros(1), latch=False)
    assert grown[0, 0, 2] == pytest.approx(1.0)


# A vessel coming west along y = 0, its bow at x = 5; the docking vessel north of its lane
# (its starboard side), going east. The lane is 0.8 m wide; the clearance asked is 0.5 m.
CLEAR = 0.5


def _head_on(plan_y: tuple[float, ...], y0: float = 1.5):
    tracker = _tracked(6.0, 0.0, -0.3, 0.0)
    plan = np.array([[0.5 * (k + 1), y] for k, y in enumerate(plan_y)])
    grown = keep_out_boxes(
        tracker, np.array([0.0, y0]), EAST, np.zeros(1), plan=plan, clearance=CLEAR
    )
    return tracker.tracks[0], box_polygon(grown[0, 0])


def test_a_vessel_met_head_on_whose_lane_the_plan_keeps_clear_of_is_kept_out_of_ahead():
    """Varied test 2: the docking vessel turned away into its bay, and its stern swung
    through the water just ahead of a vessel met head-on."""
    track, water = _head_on((1.6, 1.8, 2.1, 2.5))  # turning away, north
    assert encounter_kind(EAST, np.array([6.0, -1.5]), track.velocity) == "head-on"
    assert track.keeps_side
    assert water.contains(shapely.Point(5.0 - BOW_ZONE_M + 0.01, 0.39))  # ahead, lane-wide
    assert not water.contains(shapely.Point(5.0 - BOW_ZONE_M - 0.01, 0.0))
    assert not water.contains(shapely.Point(6.0, 0.41))  # not beside it: no starboard strip
    assert not water.contains(shapely.Point(6.0, -0.41))


@pytest.mark.parametrize(
    ("plan_y", "y0", "why"),
    [
        ((1.0, 0.3, -0.5, -1.0), 1.5, "the plan crosses its lane ahead of it"),
        ((1.4, 1.2, 0.3, 0.2), 1.5, "the plan runs into its lane ahead of it"),
        ((0.9, 1.0, 1.2, 1.5), 0.8, "the lane is nearer than the clearance"),
    ],
)
def test_a_vessel_met_head_on_keeps_its_starboard_strip_otherwise(plan_y, y0, why):
    track, water = _head_on(plan_y, y0)
    assert not track.keeps_side, why
    assert water.contains(shapely.Point(6.0, 0.4 + HEAD_ON_SIDE_M - 0.01))  # the strip
    assert not water.contains(shapely.Point(4.9, 0.0))  # and nothing ahead


def test_once_it_keeps_to_its_side_the_lane_may_come_nearer_than_the_clearance():
    tracker = _tracked(6.0, 0.0, -0.3, 0.0)
    plan = np.array([[1.0, 1.6], [2.0, 1.8]])
    for y0, keeps in ((0.8, False), (1.5, True), (0.8, True), (0.3, False)):
        keep_out_boxes(tracker, np.array([0.0, y0]), EAST, np.zeros(1), plan=plan, clearance=CLEAR)
        assert tracker.tracks[0].keeps_side is keeps, y0


def test_without_a_plan_a_vessel_met_head_on_keeps_its_starboard_strip():
    tracker = _tracked(6.0, 0.0, -0.3, 0.0)
    grown = keep_out_boxes(tracker, np.array([0.0, 1.5]), EAST, np.zeros(1))
    assert grown[0, 0, 3] == pytest.approx(0.4 + HEAD_ON_SIDE_M / 2)
