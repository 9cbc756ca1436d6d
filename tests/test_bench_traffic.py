"""``asvdock bench --traffic N``: the scenarios, the settings, the metric and the columns."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from test_bench_metrics import _record

from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.metrics import min_traffic_distance
from asv.traffic import TrafficVessel
from asv.traffic_draw import with_traffic
from benchmarks.config import BenchConfig, scenario_of
from benchmarks.report import controller_summary, traffic_table


def test_traffic_is_bounded_and_part_of_the_settings_only_when_on():
    for bad in (-1, 4, True, 1.0):
        with pytest.raises(ConfigurationError, match="--traffic"):
            BenchConfig(traffic=bad)
    assert "traffic" not in BenchConfig().result_settings()  # old results still resume
    assert BenchConfig(traffic=2).result_settings()["traffic"] == 2


def test_the_benchmark_draws_the_traffic_from_each_scenario_seed():
    plain, busy = BenchConfig(), BenchConfig(traffic=2)
    for index in range(3):
        scenario = scenario_of(busy, index)
        assert scenario.traffic == with_traffic(scenario_of(plain, index), 2).traffic
        assert len(scenario.traffic) == 2
        assert scenario_of(plain, index).traffic == ()


def test_least_distance_to_traffic_against_a_hand_made_episode():
    # A 2 m x 0.8 m vessel at the origin, heading east: y in [-0.4, 0.4]. The docking vessel
    # (1.255 m x 0.29 m) passes east at y = 2 and then y = 1.2: least gap 1.2 - 0.145 - 0.4.
    scenario = dataclasses.replace(
        make_scenario(0),
        traffic=(TrafficVessel("enter", ((0.0, 0.0), (1.0, 0.0)), 0.1, vanish=False),),
    )
    eta = np.array([[-3.0, 2.0, 0.0], [0.0, 2.0, 0.0], [0.0, 1.2, 0.0], [3.0, 1.2, 0.0]])
    traffic = np.zeros((4, 1, 3))
    episode = SimpleNamespace(eta=eta, traffic=traffic)
    assert min_traffic_distance(scenario, episode) == pytest.approx(1.2 - 0.145 - 0.4)
    traffic[2, 0] = np.nan  # gone at that step: not counted
    assert min_traffic_distance(scenario, episode) == pytest.approx(2.0 - 0.145 - 0.4)
    assert min_traffic_distance(make_scenario(0), SimpleNamespace(eta=eta, traffic=None)) is None


def test_traffic_collisions_are_collisions_and_counted_on_their_own():
    records = [
        _record(0, "x", 20.0, traffic_vessels=2, min_traffic_distance_m=0.8),
        _record(1, "x", None, "collision", outcome="traffic_collision", min_traffic_distance_m=0.0),
        _record(2, "x", None, "collision", min_traffic_distance_m=1.5),  # with the harbour
    ]
    s = controller_summary(records, {})
    assert s["collision_rate"] == pytest.approx(2 / 3)
    assert s["traffic_collisions"] == 1
    assert s["min_traffic_distance_m_median"] == pytest.approx(0.8)
    assert s["min_traffic_distance_m_min"] == 0.0
    table = traffic_table({"rows": ["x"], "controllers": {"x": s}})
    assert "| x | 1/3 | 0.80 / 0.00 | - |" in table


def test_the_command_line_refuses_more_traffic_than_it_draws():
    run = subprocess.run(
        [sys.executable, "-m", "asv.cli", "bench", "--traffic", "9", "--scenarios", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    assert "--traffic" in run.stderr


# ------------------------------------------------------------- the rules of the road
def _met(traffic_poses, eta=None, nu=None):
    """A hand-made episode: the docking vessel east along y = 0 at 0.2 m/s for 60 s, one
    2 m x 0.8 m traffic vessel where ``traffic_poses(t)`` puts it."""
    from asv.metrics import give_way_metrics, traffic_encounters

    t = np.arange(601) * 0.1
    if eta is None:
        eta = np.column_stack([-6.0 + 0.2 * t, np.zeros_like(t), np.zeros_like(t)])
    if nu is None:
        nu = np.tile([0.2, 0.0, 0.0], (len(t), 1))
    poses = np.array([traffic_poses(s) for s in t])[:, None, :]
    scenario = dataclasses.replace(
        make_scenario(0),
        traffic=(TrafficVessel("transit", ((0.0, 0.0), (1.0, 0.0)), 0.1, vanish=False),),
    )
    episode = SimpleNamespace(eta=eta, nu=nu, traffic=poses)
    return traffic_encounters(scenario, episode, 0.1), give_way_metrics(scenario, episode, 0.1)


def test_a_vessel_crossing_from_starboard_is_given_way_when_passed_astern():
    # North along x = 0 at 0.3 m/s from the south (the starboard side of a vessel going east).
    astern, counts = _met(lambda t: (0.0, -6.0 + 0.3 * t, math.pi / 2))  # past y=0 at 20 s
    assert [(e.kind, e.kept) for e in astern] == [("crossing-give-way", True)]
    assert counts["give_way_encounters"] == 1 and counts["give_way_kept"] == 1
    ahead, counts = _met(lambda t: (0.0, -12.0 + 0.3 * t, math.pi / 2))  # 3 m short at 30 s
    assert [(e.kind, e.kept) for e in ahead] == [("crossing-give-way", False)]
    assert counts["give_way_kept"] == 0
    # From port (south-going, from the north), the docking vessel stands on: not binding.
    port, counts = _met(lambda t: (0.0, 6.0 - 0.3 * t, -math.pi / 2))
    assert [(e.kind, e.kept) for e in port] == [("crossing-stand-on", None)]
    assert counts["give_way_encounters"] == 0


def test_head_on_vessels_pass_port_to_port_and_are_counted_apart_from_crossings():
    port, counts = _met(lambda t: (6.0 - 0.2 * t, 1.0, math.pi))  # west along y = +1: our port
    assert [(e.kind, e.kept) for e in port] == [("head-on", True)]
    assert (counts["head_on_encounters"], counts["head_on_kept"]) == (1, 1)
    assert counts["give_way_encounters"] == 0
    starboard, counts = _met(lambda t: (6.0 - 0.2 * t, -1.0, math.pi))
    assert [(e.kind, e.kept) for e in starboard] == [("head-on", False)]
    assert (counts["head_on_encounters"], counts["head_on_kept"]) == (1, 0)


def test_a_stopped_vessel_binds_nothing_and_standing_still_near_traffic_is_counted():
    t = np.arange(601) * 0.1
    still = np.column_stack([np.full_like(t, -2.0), np.zeros_like(t), np.zeros_like(t)])
    stopped, counts = _met(lambda s: (0.0, 2.0, 0.0), eta=still, nu=np.zeros((601, 3)))
    assert [e.kind for e in stopped] == ["stopped"]
    assert counts["give_way_encounters"] == 0
    assert counts["give_way_s"] == pytest.approx(60.0)  # 600 steps, all near (1.3 m) and still
    far, counts = _met(lambda s: (0.0, 9.0, 0.0))
    assert far == [] and counts["give_way_s"] == 0.0
