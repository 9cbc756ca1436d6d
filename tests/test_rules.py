"""Harbour rules: the rules file, the rule metrics against hand-made trajectories, and the
harbour-master expert's plan in a hand-solved harbour."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from asv.errors import ConfigurationError
from asv.harbour import Obstacle, make_scenario
from asv.metrics import RULE_METRIC_KEYS, rule_metrics
from asv.planner import footprint_radius
from asv.rules import (
    DEFAULT_RULES,
    HarbourRules,
    LaneRule,
    lane_applies,
    load_rules,
    rules_from_table,
    rules_to_table,
    vessel_polygons,
)

# Paper seed 3: goal bay 5 (south, x = 5.3), vessels moored in bays 0, 1 (north, x = 1.9,
# 5.3), 4 and 7 (south, x = 1.9, 12.1); the waterway is 8 m wide (|y| < 4).
SCENARIO = make_scenario(3)
GOAL_X = SCENARIO.target[0]


def straight(x0, y0, x1, y1, speed, psi=None, dt=0.1):
    """t (N,), eta (N, 3) of a straight run at constant ``speed`` from (x0, y0) to (x1, y1)."""
    length = math.hypot(x1 - x0, y1 - y0)
    n = int(round(length / (speed * dt))) + 1
    f = np.linspace(0.0, 1.0, n)
    heading = math.atan2(y1 - y0, x1 - x0) if psi is None else psi
    eta = np.column_stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0), np.full(n, heading)])
    return np.arange(n) * dt, eta


def join(*runs):
    """One trajectory from runs laid end to end (each run's time shifted to follow)."""
    ts, etas, clock = [], [], 0.0
    for t, eta in runs:
        ts.append(t + clock)
        etas.append(eta)
        clock = ts[-1][-1] + (t[1] - t[0])
    return np.concatenate(ts), np.concatenate(etas)


# ------------------------------------------------------------------------- the rules file
def test_defaults_and_round_trip():
    assert rules_from_table({}) == DEFAULT_RULES
    table = rules_to_table(DEFAULT_RULES)
    assert table["slow_zone"] == {
        "enabled": True,
        "radius_m": 2.0,
        "speed_mps": 0.25,
        "in_bay": True,
    }
    assert rules_from_table(table) == DEFAULT_RULES
    changed = rules_from_table({"lane": {"enabled": False}, "slow_zone": {"speed_mps": 0.3}})
    assert not changed.lane.enabled and changed.slow_zone.speed_mps == 0.3
    assert changed.clearance == DEFAULT_RULES.clearance


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"lanes": {}}, "unknown rule 'lanes'"),
        ({"lane": {"width": 2}}, "unknown key rules.lane.width"),
        ({"lane": {"enabled": 1}}, "rules.lane.enabled must be true or false"),
        ({"slow_zone": {"speed_mps": True}}, "rules.slow_zone.speed_mps must be a number"),
        ({"slow_zone": {"speed_mps": 0.0}}, "speed_mps must be a number > 0.0"),
        ({"clearance": {"vessels_m": 1e300}}, "<= 50"),
        ({"clearance": {"vessels_m": float("nan")}}, "vessels_m"),
        ({"approach": 3}, "[rules.approach] must be a table"),
        ([1], "[rules] must be a table"),
    ],
)
def test_bad_tables_are_one_line_errors(table, words):
    with pytest.raises(ConfigurationError) as err:
        rules_from_table(table, "f.toml")
    assert words in str(err.value) and "\n" not in str(err.value)


def test_load_rules_reads_the_rules_table(tmp_path):
    path = tmp_path / "rules.toml"
    path.write_text("[rules.lane]\nrelease_m = 4.5\n[rules.approach]\nenabled = false\n")
    rules = load_rules(path)
    assert rules.lane.release_m == 4.5 and not rules.approach.enabled
    path.write_text("[rules.lane\n")
    with pytest.raises(ConfigurationError, match="not valid TOML"):
        load_rules(path)


# ------------------------------------------------------------------------------ the lane
def test_lane_share_east_and_west():
    # East, away from the goal's release zone (x < 5.3 - 3): starboard is the south half.
    assert rule_metrics(SCENARIO, *straight(-1.0, -2.0, 2.0, -2.0, 0.2))["lane_share"] == 1.0
    assert rule_metrics(SCENARIO, *straight(-1.0, 2.0, 2.0, 2.0, 0.2))["lane_share"] == 0.0
    # West beyond it (x > 8.3): starboard is the north half.
    assert rule_metrics(SCENARIO, *straight(13.0, 2.0, 9.0, 2.0, 0.2))["lane_share"] == 1.0
    assert rule_metrics(SCENARIO, *straight(13.0, -2.0, 9.0, -2.0, 0.2))["lane_share"] == 0.0


def test_lane_share_is_a_share_of_time():
    # Both legs on their starboard side (east in the south half, west in the north half);
    # the crossing between them runs across the waterway and is not counted.
    east_right = straight(-1.0, -2.0, 2.0, -2.0, 0.1)  # 30 s
    t, eta = join(
        east_right, straight(2.0, -2.0, 2.0, 2.0, 0.2), straight(2.0, 2.0, -1.0, 2.0, 0.3)
    )
    assert rule_metrics(SCENARIO, t, eta)["lane_share"] == pytest.approx(1.0, abs=0.01)
    # Both on the wrong side.
    east_wrong = straight(-1.0, 2.0, 2.0, 2.0, 0.1)
    t, eta = join(
        east_wrong, straight(2.0, 2.0, 2.0, -2.0, 0.2), straight(2.0, -2.0, -1.0, -2.0, 0.3)
    )
    assert rule_metrics(SCENARIO, t, eta)["lane_share"] == pytest.approx(0.0, abs=0.01)
    # 30 s east on the right side, then 10 s west on the wrong side: 3/4 of the time.
    t, eta = join(
        east_right, straight(2.0, -2.0, 2.0, -3.0, 0.2), straight(2.0, -3.0, -1.0, -3.0, 0.3)
    )
    assert rule_metrics(SCENARIO, t, eta)["lane_share"] == pytest.approx(0.75, abs=0.01)


def test_lane_lapses_near_the_goal_at_rest_and_when_off():
    near_goal = straight(GOAL_X - 2.5, 2.0, GOAL_X + 2.5, 2.0, 0.2)
    assert rule_metrics(SCENARIO, *near_goal)["lane_share"] is None
    t = np.arange(50) * 0.1
    at_rest = np.tile([0.0, 2.0, 0.0], (50, 1))
    assert rule_metrics(SCENARIO, t, at_rest)["lane_share"] is None
    off = dataclasses.replace(DEFAULT_RULES, lane=LaneRule(enabled=False))
    assert rule_metrics(SCENARIO, *straight(-1.0, 2.0, 2.0, 2.0, 0.2), off)["lane_share"] is None


def test_no_lane_where_clutter_fills_the_starboard_half():
    pontoon = Obstacle("pontoon", box(-1.0, -3.5, 1.0, -0.5))
    cluttered = dataclasses.replace(SCENARIO, obstacles=(*SCENARIO.obstacles, pontoon))
    xs = np.array([-0.5, 0.0, 0.5, 2.0])
    applies = lane_applies(cluttered, xs, np.zeros(4), np.ones(4), DEFAULT_RULES.lane)
    # On the pontoon there is no lane; 1 m beyond it (more than the hull's 0.68 m radius)
    # there is again.
    assert applies.tolist() == [False, False, False, True]
    # Westbound (starboard = north) the pontoon is not in the way.
    west = lane_applies(cluttered, np.array([0.0]), np.zeros(1), -np.ones(1), DEFAULT_RULES.lane)
    assert west.tolist() == [True]


# ------------------------------------------------------------------ clearance to vessels
def test_vessel_clearance_is_the_gap_between_hulls():
    # Bay 4's moored hull ends at y = -4.4 (its stern, towards the waterway). Heading east
    # the docking hull's side is beam / 2 from its centre: a centre at -4.4 + b/2 + 0.5 leaves
    # 0.5 m between them.
    (moored,) = [p for p in vessel_polygons(SCENARIO) if p.bounds[1] < -4 and p.bounds[0] < 3]
    assert moored.bounds[3] == pytest.approx(-4.4)
    y = -4.4 + SCENARIO.vessel_beam / 2 + 0.5
    t, eta = straight(1.7, y, 2.1, y, 0.1, psi=0.0)
    got = rule_metrics(SCENARIO, t, eta)["vessel_clearance_m"]
    assert got == pytest.approx(0.5, abs=1e-9)
    shapely_gap = min(shapely.distance(SCENARIO.footprint(p), moored) for p in eta)
    assert got == pytest.approx(shapely_gap)


# ---------------------------------------------------------------------------- slow zones
def test_slow_zone_speed_and_share_inside_the_goal_bay():
    inside = dict(psi=-math.pi / 2)
    slow = straight(GOAL_X, -4.3, GOAL_X, -5.5, 0.2, **inside)
    fast = straight(GOAL_X, -4.3, GOAL_X, -5.5, 0.4, **inside)
    m = rule_metrics(SCENARIO, *slow)
    assert m["slow_zone_speed_p95_mps"] == pytest.approx(0.2, rel=1e-6)
    assert m["slow_zone_share"] == 1.0
    m = rule_metrics(SCENARIO, *fast)
    assert m["slow_zone_speed_p95_mps"] == pytest.approx(0.4, rel=1e-6)
    assert m["slow_zone_share"] == 0.0
    # Half the distance slow (3 s), half fast (1.5 s): 2/3 of the time within the limit.
    t, eta = join(
        straight(GOAL_X, -4.3, GOAL_X, -4.9, 0.2, **inside),
        straight(GOAL_X, -4.9, GOAL_X, -5.5, 0.4, **inside),
    )
    assert rule_metrics(SCENARIO, t, eta)["slow_zone_share"] == pytest.approx(2 / 3, abs=0.03)


def test_slow_zone_reaches_radius_m_round_a_vessel():
    # Bay 7's moored hull (x 11.65..12.55) ends at y = -4.4: 2 m out is y = -2.4.
    t, eta = straight(12.1, -2.3, 12.1, -2.0, 0.5, psi=math.pi / 2)  # outside: 2.1..2.4 m
    assert rule_metrics(SCENARIO, t, eta)["slow_zone_share"] is None
    t, eta = straight(12.1, -2.6, 12.1, -2.5, 0.5, psi=math.pi / 2)  # inside: 1.8..1.9 m
    assert rule_metrics(SCENARIO, t, eta)["slow_zone_share"] == 0.0


# ------------------------------------------------------------------ heading at the mouth
def test_heading_error_where_the_hull_crosses_the_mouth():
    skew = math.radians(10.0)
    t, eta = straight(GOAL_X, -3.0, GOAL_X, -5.0, 0.2, psi=-math.pi / 2 + skew)
    assert rule_metrics(SCENARIO, t, eta)["mouth_heading_err_deg"] == pytest.approx(10.0)
    t, eta = straight(GOAL_X, -2.0, GOAL_X, -3.5, 0.2, psi=-math.pi / 2)
    assert rule_metrics(SCENARIO, t, eta)["mouth_heading_err_deg"] is None  # never entered


def test_every_measure_is_none_for_an_empty_or_nan_trajectory():
    assert rule_metrics(SCENARIO, np.zeros(0), np.zeros((0, 3))) == dict.fromkeys(RULE_METRIC_KEYS)
    t, eta = straight(-1.0, -2.0, 2.0, -2.0, 0.2)
    eta[3, 1] = np.nan
    assert rule_metrics(SCENARIO, t, eta) == dict.fromkeys(RULE_METRIC_KEYS)


def test_rules_are_frozen_data():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_RULES.lane = LaneRule(enabled=False)  # type: ignore[misc]
    assert HarbourRules() == DEFAULT_RULES


# ------------------------------------------------------------------- the rules expert
def _lane_keeping_scenario():
    """Paper seed 18 (goal: bay 3, north, x = 12.1) started at the west end, south half.

    Hand-solved: the shortest way crosses the waterway diagonally through the north
    (wrong, eastbound) half; keeping the lane, the vessel runs east in the south half until
    it is within ``release_m`` of the goal's axis (x > 9.1) and only then crosses.
    """
    scenario = make_scenario(18)
    assert scenario.goal_bay == 3
    return dataclasses.replace(scenario, spawn=(0.5, -2.0, 0.0))


def _wrong_half_length(scenario, points) -> float:
    """Length (m) of the polyline in the eastbound wrong half (y > 0) where the lane applies,
    by fine sampling of :func:`asv.rules.lane_applies` (independent of the expert's boxes)."""
    line = LineString(points)
    s = np.linspace(0.0, line.length, 4001)
    xy = np.array([line.interpolate(v).coords[0] for v in s])
    bad = lane_applies(scenario, xy[:, 0], xy[:, 1], np.ones(len(xy)), DEFAULT_RULES.lane)
    bad &= xy[:, 1] > 0
    return float(np.mean(bad) * line.length)


@pytest.fixture(scope="module")
def lane_plans():
    from asv.expert import RrtStarPdExpert
    from asv.expert_rules import RulesExpert

    scenario = _lane_keeping_scenario()
    plans = {}
    for name, expert in (("expert", RrtStarPdExpert()), ("rules", RulesExpert())):
        expert.reset(scenario)
        plans[name] = expert
    return scenario, plans


def test_rules_expert_keeps_the_lane_the_paper_expert_crosses(lane_plans):
    scenario, plans = lane_plans
    shortest = plans["expert"].diagnostics.plan.points
    keeping = plans["rules"].diagnostics.plan.points
    # The paper's expert cuts across the north half (metres of it); the rules expert keeps
    # to the south half to within its lattice (a flipped lane weight sends it north).
    assert _wrong_half_length(scenario, shortest) > 3.0
    assert _wrong_half_length(scenario, keeping) < 0.3
    # It pays for the lane in length, not in safety: the plan is valid for the planner.
    assert plans["rules"]._checker.polyline_valid(keeping)


def test_rules_expert_keeps_the_clearance_from_vessels(lane_plans):
    scenario, plans = lane_plans
    expert = plans["rules"]
    assert expert.rules_diagnostics.vessel_margin_m == pytest.approx(
        DEFAULT_RULES.clearance.vessels_m - expert.planner_config.safety_margin
    )
    radius = footprint_radius(scenario.vessel_length, scenario.vessel_beam)
    line = LineString(expert.diagnostics.plan.points)
    nearest = min(line.distance(p) for p in vessel_polygons(scenario))
    # The centre keeps radius + 1 m, so any heading keeps 1 m between the hulls.
    assert nearest >= radius + DEFAULT_RULES.clearance.vessels_m


def test_rules_expert_lane_cost_matches_a_fine_integral(lane_plans):
    scenario, plans = lane_plans
    lane = plans["rules"]._lane
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = scenario.config.bounds
    for _ in range(20):
        a = rng.uniform([x0, -4.0], [x1, 4.0])
        b = rng.uniform([x0, -4.0], [x1, 4.0])
        s = (np.arange(20000) + 0.5) / 20000
        xy = a + s[:, None] * (b - a)
        inside = np.array([lane(x, y) for x, y in xy])
        reference = inside.mean() * float(np.linalg.norm(b - a))
        assert lane.integral(*a, *b) == pytest.approx(reference, abs=2e-3)


def test_rules_expert_reference_keeps_the_slow_zones(lane_plans):
    scenario, plans = lane_plans
    expert = plans["rules"]
    reference = expert.diagnostics.reference
    speed = np.hypot(reference.eta_dot[:, 0], reference.eta_dot[:, 1])
    capped = np.isfinite(expert._speed_cap(reference.eta[:, :2]))
    assert capped.any()
    limit = expert.planning.slow_zone_fraction * DEFAULT_RULES.slow_zone.speed_mps
    assert speed[capped].max() <= limit + 0.01


def test_rule_summary_takes_medians_and_the_least_clearance():
    from asv.metrics import rule_summary

    rows = [
        {"lane_share": 1.0, "vessel_clearance_m": 2.0, "slow_zone_share": None},
        {"lane_share": 0.0, "vessel_clearance_m": 0.5, "slow_zone_share": 0.5},
        {"lane_share": 0.4, "vessel_clearance_m": None, "slow_zone_share": 1.0},
    ]
    summary = rule_summary(rows)
    assert summary["lane_share_median"] == 0.4
    assert summary["vessel_clearance_m_min"] == 0.5
    assert summary["slow_zone_share_median"] == 0.75
    assert summary["mouth_heading_err_deg_median"] is None
    assert rule_summary([]) == {
        "lane_share_median": None,
        "vessel_clearance_m_min": None,
        "slow_zone_speed_p95_mps_median": None,
        "slow_zone_share_median": None,
        "mouth_heading_err_deg_median": None,
    }


def test_generate_records_who_flew_the_demonstrations(tmp_path):
    import json

    from asv.dataset import GenerationConfig, generate, load
    from asv.errors import DatasetError
    from asv.planner import PlannerConfig

    config = GenerationConfig(
        n_train=1, n_test=0, seed=3, expert="expert-rules", planner=PlannerConfig(iterations=300)
    )
    generate(tmp_path / "ds", config, workers=1, progress=False)
    assert json.loads((tmp_path / "ds" / "manifest.json").read_text())["expert"] == "expert-rules"
    (demo,) = load(tmp_path / "ds", "train")
    assert demo.outcome == "docked"
    # The set-up point is the rules' (1.5 m out), not the paper expert's 1.3 m.
    mouth = abs(demo.scenario.config.waterway_width / 2)
    assert abs(demo.path[-2][1]) == pytest.approx(mouth - DEFAULT_RULES.approach.setup_m)
    with pytest.raises(DatasetError, match="unknown expert 'pilot'"):
        GenerationConfig(expert="pilot")


def test_shortcut_drops_vertices_only_where_the_cost_does_not_rise(lane_plans):
    scenario, plans = lane_plans
    expert = plans["rules"]
    setup, target = expert.diagnostics.plan.points[-2], expert.diagnostics.plan.points[-1]
    points = np.array([(0.5, -2.0), (3.0, -2.0), (6.0, -2.0), (9.5, -1.0), setup, target])
    short = expert._shortcut(points, expert._checker)
    # The collinear (3, -2) and the (6, -2) the straight way to (9.5, -1) saves go; (9.5, -1)
    # stays: cutting from the start to the set-up point runs metres through the north half.
    assert short.tolist() == [[0.5, -2.0], [9.5, -1.0], list(setup), list(target)]

    def cost(p):
        return sum(expert._edge_cost(p[k], p[k + 1]) for k in range(len(p) - 1))

    assert cost(short) <= cost(points) + 1e-9


def test_rules_expert_flies_the_shorter_of_turning_first_and_on_the_way(lane_plans):
    from asv.reference import build_reference

    scenario, plans = lane_plans
    expert = plans["rules"]
    assert expert.reference_config.turn_while_moving
    points, heading = expert.diagnostics.plan.points, scenario.spawn[2]
    durations = [
        build_reference(
            points,
            heading,
            expert.model,
            expert._checker,
            dataclasses.replace(expert.reference_config, turn_while_moving=way),
            speed_cap=expert._speed_cap,
        ).duration
        for way in (True, False)
    ]
    assert expert.diagnostics.reference.duration == pytest.approx(min(durations))


def test_a_blocked_set_up_point_falls_back_to_the_papers_approach():
    from asv.expert_rules import RulesExpert

    # A buoy 2.4 m out from the goal bay's mouth, 0.9 m beyond the rules' set-up point (1.5 m
    # out), too near it for the planner's radius; the paper's approach point (1.3 m) is free.
    goal_x, mouth = SCENARIO.target[0], -SCENARIO.config.waterway_width / 2
    buoy = Obstacle("buoy", shapely.Point(goal_x, mouth + 1.5 + 0.9).buffer(0.15))
    scenario = dataclasses.replace(SCENARIO, obstacles=(*SCENARIO.obstacles, buoy))
    expert = RulesExpert()
    expert.reset(scenario)
    # Only the set-up point is given up: the clearance from vessels stays.
    assert expert.rules_diagnostics.relaxed == ("approach",)
    assert expert.rules_diagnostics.vessel_margin_m > 0
    assert expert.diagnostics.plan.points[-2][1] == pytest.approx(mouth + 1.3)


def test_where_the_clearance_closes_the_way_the_expert_keeps_what_it_can():
    from asv.dataset import scenario_seed
    from asv.expert_rules import RulesExpert
    from asv.families import scenario_for

    # Varied test scenario 8: buoys beside a vessel alongside the quay leave a passage
    # narrower than the rule's 1 m; a quarter of the margin still goes through.
    scenario = scenario_for("varied", scenario_seed(0, "test", 8), 8, None)
    expert = RulesExpert()
    expert.reset(scenario)
    wanted = DEFAULT_RULES.clearance.vessels_m - expert.planner_config.safety_margin
    margin = expert.rules_diagnostics.vessel_margin_m
    assert 0.0 < margin < wanted and expert.rules_diagnostics.relaxed == ()
    radius = footprint_radius(scenario.vessel_length, scenario.vessel_beam)
    line = LineString(expert.diagnostics.plan.points)
    nearest = min(line.distance(p) for p in vessel_polygons(scenario))
    assert nearest >= radius + expert.planner_config.safety_margin + margin


def test_generate_rules_file_sets_the_rules_the_expert_keeps(tmp_path, capsys):
    """`generate --rules FILE`: a set-up point 2.5 m out instead of 1.5 m, recorded in the
    manifest; with the paper expert it is refused in one line before any work."""
    import json

    from asv.cli import main

    rules = tmp_path / "rules.toml"
    rules.write_text("[rules.approach]\nsetup_m = 2.5\n[rules.lane]\nenabled = false\n")
    out = tmp_path / "ds"
    argv = ["generate", "--out", str(out), "--n-train", "1", "--n-test", "0", "--seed", "3"]
    assert main([*argv, "--rules", str(rules)]) == 2
    assert "--rules needs --expert expert-rules" in capsys.readouterr().err
    assert main([*argv, "--expert", "expert-rules", "--rules", str(rules), "--no-progress"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["rules"]["approach"]["setup_m"] == 2.5
    assert manifest["rules"]["lane"]["enabled"] is False
    from asv.dataset import load

    (demo,) = load(out, "train")
    mouth = abs(demo.scenario.config.waterway_width / 2)
    assert abs(demo.path[-2][1]) == pytest.approx(mouth - 2.5)
    bad = tmp_path / "bad.toml"
    bad.write_text("[rules.lane]\nrelease_m = -1\n")
    assert main([*argv, "--expert", "expert-rules", "--rules", str(bad)]) == 2
    assert "rules.lane.release_m" in capsys.readouterr().err
