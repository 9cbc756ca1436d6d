"""Harbour traffic: the motion model against hand-computed motion, the draw, the simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely

from asv.errors import ConfigurationError
from asv.families import family_scenario
from asv.harbour import make_scenario, scenario_from_dict, scenario_to_dict
from asv.hull import hull_polygon
from asv.sim import PlantConfig, run_episode
from asv.traffic import (
    BLEND_M,
    TrafficState,
    TrafficVessel,
    traffic_from_list,
    vessel_from_dict,
    vessel_to_dict,
)
from asv.traffic_draw import STATIC_CLEARANCE_M, with_traffic


def test_progress_and_pose_follow_hand_computed_motion():
    v = TrafficVessel("transit", ((0.0, 0.0), (10.0, 0.0)), 0.2, start_s=5.0)
    assert v.pose_at_time(0.0) == (0.0, 0.0, 0.0)
    assert v.pose_at_time(5.0) == (0.0, 0.0, 0.0)
    assert v.pose_at_time(15.0) == pytest.approx((2.0, 0.0, 0.0))
    assert v.pose_at_time(1000.0) == pytest.approx((10.0, 0.0, 0.0))
    assert not v.present_at(1000.0) and v.present_at(54.0)  # it vanishes at 10 m: t = 55 s
    stays = TrafficVessel("enter", ((0.0, 0.0), (10.0, 0.0)), 0.2, vanish=False)
    assert stays.present_at(1e4) and not stays.moving_at(1e4)


def test_a_pause_holds_the_vessel_where_and_as_long_as_asked():
    # 0.2 m/s from t = 5 s: 1 m reached at t = 10 s, held 4 s, then on.
    v = TrafficVessel("transit", ((0, 0), (10, 0)), 0.2, start_s=5.0, pause_at_m=1.0, pause_s=4.0)
    assert v.progress_at(10.0) == pytest.approx(1.0)
    assert v.progress_at(12.0) == pytest.approx(1.0)
    assert v.progress_at(14.0) == pytest.approx(1.0)
    assert v.progress_at(15.0) == pytest.approx(1.2)
    assert v.moving_at(9.0) and not v.moving_at(12.0) and v.moving_at(14.5)
    assert not v.moving_at(4.0)  # not yet started


def test_heading_turns_linearly_round_a_corner():
    v = TrafficVessel("enter", ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0)), 0.3)
    assert v.pose(4.0 - BLEND_M)[2] == pytest.approx(0.0)
    assert v.pose(4.0 - BLEND_M / 2)[2] == pytest.approx(math.pi / 8)
    assert v.pose(4.0)[2] == pytest.approx(math.pi / 4)
    assert v.pose(4.0 + BLEND_M)[2] == pytest.approx(math.pi / 2)
    assert v.pose(6.0)[:2] == pytest.approx((4.0, 2.0))
    # Westward to southward (pi to -pi/2) turns the short way, through -3 pi / 4.
    w = TrafficVessel("enter", ((4.0, 0.0), (0.0, 0.0), (0.0, -4.0)), 0.3)
    assert abs(math.remainder(w.pose(4.0)[2] + 3 * math.pi / 4, 2 * math.pi)) < 1e-9


def test_the_stepped_traffic_equals_the_pure_motion_when_nothing_is_in_its_way():
    vessels = (
        TrafficVessel("transit", ((0, 0), (6, 0), (6, 3)), 0.3, start_s=1.0),
        TrafficVessel("transit", ((0, 9), (8, 9)), 0.25, pause_at_m=2.0, pause_s=3.0),
    )
    state = TrafficState(vessels)
    for k in range(1, 301):
        state.step(0.1)
        for i, v in enumerate(vessels):
            expected = v.pose_at_time(0.1 * k) if v.present_at(0.1 * k) else (np.nan,) * 3
            np.testing.assert_allclose(state.poses()[i], expected, atol=1e-9)


def test_a_yielding_vessel_holds_for_a_hull_ahead_and_resumes_where_it_was():
    v = TrafficVessel("transit", ((0.0, 0.0), (20.0, 0.0)), 0.2, length=2.0, beam=0.8)
    state = TrafficState((v,))
    blocker = hull_polygon(1.0, 0.4, (2.5, 0.0, math.pi / 2))  # 0.5 m ahead of the bow at x=1
    for _ in range(50):
        state.step(0.1, blocker)  # 10 s: x 0 -> 1.0 m ... then held in front of the blocker
    held_at = state.poses()[0, 0]
    assert held_at < 2.5 - 1.0 - 0.5 + 0.05  # the bow stops short of the blocker
    for _ in range(30):
        state.step(0.1, blocker)
    assert state.poses()[0, 0] == pytest.approx(held_at)
    clock = state.clocks[0]
    for _ in range(10):
        state.step(0.1, None)
    assert state.poses()[0, 0] == pytest.approx(v.pose_at_time(clock + 1.0)[0])
    assert state.t == pytest.approx(9.0)
    stubborn = TrafficVessel("transit", ((0.0, 0.0), (20.0, 0.0)), 0.2, yields=False)
    s2 = TrafficState((stubborn,))
    for _ in range(80):
        s2.step(0.1, blocker)
    assert s2.poses()[0, 0] == pytest.approx(1.6)


def test_observations_hold_only_present_vessels_and_no_velocity():
    gone = TrafficVessel("transit", ((0.0, 0.0), (0.5, 0.0)), 0.4)
    stays = TrafficVessel("enter", ((3.0, 3.0), (3.0, 4.0)), 0.1, vanish=False, length=1.5)
    state = TrafficState((gone, stays))
    for _ in range(20):
        state.step(0.1)
    obs = state.observe()
    assert obs.ids.tolist() == [1]
    np.testing.assert_allclose(obs.poses[0], stays.pose_at_time(2.0))
    np.testing.assert_allclose(obs.sizes[0], [1.5, 0.8])
    assert not hasattr(obs, "velocities")
    assert np.isnan(state.poses()[0]).all()


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"speed": 1e9}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"kind": "pirate"}, "kind"),
        ({"path": [[0, 0]]}, "path"),
        ({"path": [[0, 0]] * 40}, "path"),
        ({"path": [[0, 0], [0, 0]]}, "equal waypoints"),
        ({"path": [[0, 0], ["a", 1]]}, "path"),
        ({"path": [[0, 0], [1e9, 0]]}, "path"),
        ({"path": [[0, 0], [10**400, 0]]}, "path"),  # beyond a float: no OverflowError
        ({"speed": 10**400}, "speed"),
        ({"start_s": 1e308}, "start_s"),
        ({"pause_at_m": 99.0}, "pause_at_m"),
        ({"colour": "red"}, "unknown key"),
        ({"vanish": 1}, "vanish"),
        ({"start_s": -1.0}, "start_s"),
    ],
)
def test_bad_vessel_tables_are_refused_with_the_field_named(change, words):
    table = {"kind": "transit", "path": [[0.0, 0.0], [5.0, 0.0]], "speed": 0.2, **change}
    with pytest.raises(ConfigurationError, match=words):
        vessel_from_dict(table, "harbour.traffic[0]")


def test_a_list_of_vessels_is_bounded():
    table = {"kind": "transit", "path": [[0.0, 0.0], [5.0, 0.0]], "speed": 0.2}
    with pytest.raises(ConfigurationError, match="at most"):
        traffic_from_list([table] * 9)
    with pytest.raises(ConfigurationError, match="list"):
        traffic_from_list({"kind": "transit"})


# ------------------------------------------------------------------------------ the draw
@pytest.mark.parametrize("family", ["paper", "varied"])
def test_drawn_traffic_is_seeded_sailable_and_keeps_to_starboard(family):
    for seed in range(6):
        scenario = family_scenario(family, seed)
        a, b = with_traffic(scenario, 3), with_traffic(scenario, 3)
        assert a.traffic == b.traffic and a.traffic_seed == seed
        assert with_traffic(scenario, 3, seed=seed + 100).traffic != a.traffic
        half = scenario.config.waterway_width / 2
        for v in a.traffic:
            assert len(v.path) >= 2 and 0.1 <= v.speed <= 0.4
            for s in np.linspace(0.0, v.path_length, 40):
                hull = v.hull(v.pose(s))
                assert scenario.obstacle_union.distance(hull) >= STATIC_CLEARANCE_M - 1e-9
            if v.kind == "transit":
                (x0, y0), (x1, y1) = v.path
                direction = np.sign(x1 - x0)
                assert y0 == y1 == pytest.approx(-direction * half / 2)  # starboard centre line
            if v.kind in ("leave", "enter"):
                bay_end = v.path[0] if v.kind == "leave" else v.path[-1]
                bays = {b.index: b for b in scenario.bays}
                inside = [
                    i for i, bay in bays.items() if bay.polygon.contains(shapely.Point(bay_end))
                ]
                assert inside and inside[0] not in scenario.occupied
                assert inside[0] != scenario.goal_bay


def test_with_traffic_bounds_its_count_and_zero_changes_nothing():
    scenario = make_scenario(3)
    assert with_traffic(scenario, 0) is scenario
    for bad in (-1, 9, 1.5, True):
        with pytest.raises(ConfigurationError, match="traffic"):
            with_traffic(scenario, bad)


def test_a_scenario_with_traffic_round_trips_through_its_dict():
    scenario = with_traffic(make_scenario(5), 3)
    data = scenario_to_dict(scenario)
    back = scenario_from_dict(data)
    assert back.traffic == scenario.traffic and back.traffic_seed == scenario.traffic_seed
    assert scenario_to_dict(back) == data
    assert "traffic" not in scenario_to_dict(make_scenario(5))  # old dicts stay as they were
    assert vessel_from_dict(vessel_to_dict(scenario.traffic[0])) == scenario.traffic[0]


# ------------------------------------------------------------------------- the simulator
class _Still:
    """Holds its place (zero force) and records what it observes."""

    def __init__(self) -> None:
        self.observed = []

    def reset(self, scenario) -> None:
        self.observed.clear()

    def act(self, t, state):
        return np.zeros(3)

    def observe_traffic(self, obs) -> None:
        self.observed.append(obs)


def _crossing(scenario, yields: bool) -> TrafficVessel:
    """A vessel that sails straight through the docking vessel's spawn position."""
    x, y, _ = scenario.spawn
    return TrafficVessel("transit", ((x - 4.0, y), (x + 4.0, y)), 0.4, yields=yields)


def test_a_vessel_that_does_not_yield_rams_a_still_vessel_and_that_is_its_own_outcome():
    base = make_scenario(2)
    scenario = dataclasses.replace(base, traffic=(_crossing(base, False),))
    controller = _Still()
    episode = run_episode(scenario, controller, PlantConfig(max_time=20.0))
    assert episode.outcome == "traffic_collision"
    assert episode.traffic.shape == (len(episode.t), 1, 3)
    # The controller saw the vessel at every step, where the plant had it.
    assert len(controller.observed) == len(episode.t) - 1
    for k, obs in enumerate(controller.observed):
        np.testing.assert_allclose(obs.poses[0], episode.traffic[k, 0])


def test_a_yielding_vessel_holds_short_of_a_still_vessel():
    base = make_scenario(2)
    scenario = dataclasses.replace(base, traffic=(_crossing(base, True),))
    episode = run_episode(scenario, _Still(), PlantConfig(max_time=20.0))
    assert episode.outcome == "timeout"
    foot = scenario.footprint(episode.eta[-1])
    last = episode.traffic[-1, 0]
    assert hull_polygon(2.0, 0.8, tuple(last)).distance(foot) > 0.0


def test_without_traffic_an_episode_records_none():
    episode = run_episode(make_scenario(2), _Still(), PlantConfig(max_time=1.0))
    assert episode.traffic is None


# ------------------------------------------------------------------------ harbour files
_BUSY = """
name = "busy"
[[traffic]]
kind = "transit"
path = [[-1.0, -2.0], [15.0, -2.0]]
speed = 0.25
[[traffic]]
kind = "enter"
path = [[15.5, 2.0], [8.5, 2.0], [8.5, 5.5]]
speed = 0.2
vanish = false
"""


def test_a_harbour_file_gives_every_scenario_its_traffic_and_draws_add_to_it(tmp_path):
    from asv.families import draw_harbour
    from asv.harbour_file import load_harbour, spec_from_dict, spec_to_dict

    path = tmp_path / "busy.toml"
    path.write_text(_BUSY)
    spec = load_harbour(path)
    assert [v.kind for v in spec.traffic] == ["transit", "enter"]
    assert spec.traffic[1].path == ((15.5, 2.0), (8.5, 2.0), (8.5, 5.5))
    assert spec_from_dict(spec_to_dict(spec)).traffic == spec.traffic
    scenario = draw_harbour(spec, 3).scenario
    assert scenario.traffic == spec.traffic
    more = with_traffic(scenario, 2)
    assert more.traffic[:2] == spec.traffic and len(more.traffic) == 4


def test_a_bad_traffic_table_in_a_harbour_file_names_it(tmp_path):
    from asv.harbour_file import load_harbour

    path = tmp_path / "bad.toml"
    path.write_text(_BUSY.replace("speed = 0.25", "speed = 25.0"))
    with pytest.raises(ConfigurationError, match=r"\[\[traffic\]\]\[0\].*speed"):
        load_harbour(path)


# ---------------------------------------------------------------------------- the expert
def test_the_expert_gives_way_to_a_vessel_that_will_not_and_docks_clear():
    from asv.dataset import scenario_seed
    from asv.expert import GiveWayPolicy, RrtStarPdExpert
    from asv.metrics import min_traffic_distance
    from benchmarks.traffic_encounters import crossing

    scenario = make_scenario(scenario_seed(0, "test", 3))
    blind = RrtStarPdExpert(give_way=GiveWayPolicy(enabled=False))
    plant = PlantConfig(max_time=150.0)
    free = run_episode(scenario, blind, plant)
    busy = dataclasses.replace(scenario, traffic=(crossing(scenario, free),))
    assert run_episode(busy, blind, plant).outcome == "traffic_collision"
    seeing = RrtStarPdExpert()
    episode = run_episode(busy, seeing, plant)
    assert episode.outcome == "docked"
    assert min_traffic_distance(busy, episode) >= 0.5
    assert seeing.diagnostics.evasions  # it stepped off the vessel's track
    # Without traffic the expert never looks for it: the same episode as the blind one.
    again = run_episode(scenario, RrtStarPdExpert(), plant)
    np.testing.assert_array_equal(again.eta, free.eta)


def test_a_vessel_leaving_a_bay_waits_for_traffic_at_the_mouth():
    leave = TrafficVessel("leave", ((0.0, 6.0), (0.0, 3.0), (5.0, 2.0)), 0.3, start_s=1.0)
    near = hull_polygon(1.2, 0.3, (1.5, 2.5, 0.0))  # 1.5 m from the mouth (0, 3)
    state = TrafficState((leave,))
    for _ in range(100):
        state.step(0.1, near)
    assert state.poses()[0, :2] == pytest.approx((0.0, 6.0))  # still in its bay
    for _ in range(50):
        state.step(0.1, None)
    assert state.poses()[0, 1] == pytest.approx(6.0 - 0.3 * 5.0)  # held at its start time, then off


def test_a_vessel_held_too_long_gives_up_and_leaves():
    from asv.traffic import GIVE_UP_S

    v = TrafficVessel("transit", ((0.0, 0.0), (20.0, 0.0)), 0.2, length=2.0, beam=0.8)
    state = TrafficState((v,))
    blocker = hull_polygon(1.0, 0.4, (1.5, 0.0, math.pi / 2))  # just ahead of the bow at x=0
    for _ in range(int(round((GIVE_UP_S - 1.0) / 0.1))):
        state.step(0.1, blocker)
    assert state.present() == [0]
    for _ in range(10):
        state.step(0.1, blocker)
    assert state.present() == [] and np.isnan(state.poses()[0]).all()


def test_the_legend_names_the_traffic_only_where_there_is_some():
    from asv.plotting import TRAFFIC_MARK_S, legend_handles

    plain = make_scenario(0)
    busy = dataclasses.replace(plain, traffic=(TrafficVessel("transit", ((0, 0), (5, 0)), 0.2),))
    labels = [h.get_label() for h in legend_handles(busy)]
    assert f"traffic, every {TRAFFIC_MARK_S:.0f} s (labelled: time)" in labels
    assert "traffic's path" in labels
    assert not [s for s in (h.get_label() for h in legend_handles(plain)) if "traffic" in s]
