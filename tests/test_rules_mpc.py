"""The harbour rules written down by hand for the NMPC (mpc-handcrafted-rules): the rules'
route of ``cost_to_go`` and the ``slow_zone`` term."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
from shapely.geometry import LineString

from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.planner import footprint_radius
from asv.rules import DEFAULT_RULES, lane_applies, vessel_polygons
from mpc.cost_to_go import GeodesicMap
from mpc.costs import CostToGo, SlowZone, build_term
from mpc.problem import StepInputs

# Paper seed 18 (goal: bay 3, north, x = 12.1) started at the west end in the south half: the
# shortest way cuts diagonally through the north (wrong, eastbound) half; the lane keeps south
# until the goal's release zone (x > 9.1). tests/test_rules.py flies the expert here.
SCENARIO = dataclasses.replace(make_scenario(18), spawn=(0.5, -2.0, 0.0))


def wrong_half_length(points: np.ndarray) -> float:
    """Length (m) of the route in the eastbound wrong half where the lane applies."""
    line = LineString(points)
    s = np.linspace(0.0, line.length, 4001)
    xy = np.array([line.interpolate(v).coords[0] for v in s])
    bad = lane_applies(SCENARIO, xy[:, 0], xy[:, 1], np.ones(len(xy)), DEFAULT_RULES.lane)
    return float(np.mean(bad & (xy[:, 1] > 0)) * line.length)


def test_the_rules_route_keeps_the_lane_and_the_shortest_does_not():
    shortest = CostToGo().geodesic_map(SCENARIO)
    keeping = CostToGo(rules=True).geodesic_map(SCENARIO)
    x, y = SCENARIO.spawn[:2]
    assert wrong_half_length(shortest.path(x, y)) > 3.0
    assert wrong_half_length(keeping.path(x, y)) < 0.3
    # The lane costs length: the rules' weighted distance is at least the plain one.
    assert keeping.distance_at(x, y) >= shortest.distance_at(x, y)


def test_the_rules_route_keeps_the_clearance_from_vessels():
    keeping = CostToGo(rules=True).geodesic_map(SCENARIO)
    path = LineString(keeping.path(*SCENARIO.spawn[:2]))
    radius = footprint_radius(SCENARIO.vessel_length, SCENARIO.vessel_beam)
    nearest = min(path.distance(p) for p in vessel_polygons(SCENARIO))
    # Lattice points a cell apart: within a cell of radius + 1 m.
    assert nearest >= radius + DEFAULT_RULES.clearance.vessels_m - 0.1


def _route_file(tmp_path, half: str) -> str:
    """A route model that charges a metre off one lane's centre line up to 10 /m more."""
    from irl.route import ROUTE_FEATURES, RouteModel, save_route

    weights = dict.fromkeys(ROUTE_FEATURES, 0.0) | {"length": 1.0, "near_obstacle": 2.0, half: 10.0}
    model = RouteModel(tuple(weights.values()), 0.5)
    return str(save_route(model, tmp_path / f"{half}.json"))


def test_a_learned_route_keeps_the_lane_when_its_weight_says_so_and_not_when_flipped(tmp_path):
    x, y = SCENARIO.spawn[:2]
    keeping = CostToGo(learned_route=_route_file(tmp_path, "off_starboard_lane"))
    flipped = CostToGo(learned_route=_route_file(tmp_path, "off_port_lane"))
    keeping, flipped = keeping.geodesic_map(SCENARIO), flipped.geodesic_map(SCENARIO)
    assert wrong_half_length(keeping.path(x, y)) < 0.3
    assert wrong_half_length(flipped.path(x, y)) > 3.0


def test_the_shipped_rules_route_keeps_the_lane_and_the_expert_route_does_not():
    """route-rules was learned from expert-rules demonstrations, route-expert from the paper
    expert's: the lane comes from the data (a flipped lane weight fails this test)."""
    x, y = SCENARIO.spawn[:2]
    rules = CostToGo(learned_route="route-rules").geodesic_map(SCENARIO)
    expert = CostToGo(learned_route="route-expert").geodesic_map(SCENARIO)
    assert wrong_half_length(rules.path(x, y)) < 0.5
    assert wrong_half_length(expert.path(x, y)) > 2.0


def test_bad_learned_route_options_are_refused(tmp_path):
    with pytest.raises(ConfigurationError, match="exclude each other"):
        build_term("cost_to_go", {"rules": True, "learned_route": "route-rules"})
    with pytest.raises(ConfigurationError, match="route name or file"):
        build_term("cost_to_go", {"learned_route": 3})
    with pytest.raises(ConfigurationError, match="no such route model"):
        build_term("cost_to_go", {"learned_route": str(tmp_path / "none.json")})


def test_bad_cell_factors_and_rules_options_are_refused():
    with pytest.raises(ConfigurationError, match="cell_factor"):
        GeodesicMap(SCENARIO, 0.1, 0.7, 0.3, cell_factor=np.ones((3, 3)))
    geodesic = GeodesicMap(SCENARIO, 0.1, 0.7, 0.3)
    with pytest.raises(ConfigurationError, match="factors >= 1"):
        GeodesicMap(SCENARIO, 0.1, 0.7, 0.3, cell_factor=np.full(geodesic.distance.shape, 0.5))
    with pytest.raises(ConfigurationError, match="lane_weight must be >= 0"):
        build_term("cost_to_go", {"rules": True, "lane_weight": -5.0})
    with pytest.raises(ConfigurationError, match="rules must be true or false"):
        build_term("cost_to_go", {"rules": 1})


def test_slow_zone_limit_near_a_zone_and_far_from_one():
    term = SlowZone()
    limit = DEFAULT_RULES.slow_zone.speed_mps * term.fraction

    def limit_at(x, y):
        inputs = StepInputs(t=0.0, state=np.array([x, y, 0, 0, 0, 0.0]), scenario=SCENARIO)
        return float(term.values(inputs)["speed_limit"][0])

    assert limit_at(*SCENARIO.target[:2]) == pytest.approx(limit)  # in the goal bay
    assert limit_at(0.5, -2.0) == 10.0  # the spawn: 2.4 m from bay 4's hull and beyond
    # Bay 4's hull ends at y = -4.4: the zone reaches y = -2.4, the term looks 0.5 m further.
    assert limit_at(1.9, -1.95) == pytest.approx(limit)
    assert limit_at(1.9, -1.8) == 10.0


def test_slow_zone_cost_is_the_squared_excess_over_the_limit():
    term = SlowZone()
    x, limit = ca.SX.sym("x", 6), ca.SX.sym("limit", 1)
    cost = ca.Function(
        "cost", [x, limit], [term.stage(SimpleNamespace(x=x, params={"speed_limit": limit}))]
    )

    def at(u, v, lim=0.2):
        return float(cost([0, 0, 0, u, v, 0], lim))

    assert at(0.1, 0.0) < 1e-3  # under the limit: about nothing
    assert at(0.3, 0.0) == pytest.approx(((0.3 - 0.2) / 0.2) ** 2, rel=0.02)
    # Speed over ground in any direction: sway counts like surge.
    assert at(0.0, 0.3) == pytest.approx(at(0.3, 0.0), rel=1e-6)
    assert at(0.3 / math.sqrt(2), 0.3 / math.sqrt(2)) == pytest.approx(at(0.3, 0.0), rel=1e-3)


@pytest.mark.slow
@pytest.mark.acceptance  # make test's longest test (about 30 s alone): CI runs it
def test_mpc_handcrafted_rules_keeps_lane_and_slow_zones_where_mpc_handcrafted_does_not():
    from asv.controllers import build
    from asv.metrics import rule_metrics
    from asv.sim import PlantConfig, run_episode

    measured = {}
    for name in ("mpc-handcrafted", "mpc-handcrafted-rules"):
        episode = run_episode(SCENARIO, build(name), PlantConfig(max_time=150))
        assert episode.outcome == "docked", name
        measured[name] = rule_metrics(SCENARIO, episode.t, episode.eta)
    plain, rules = measured["mpc-handcrafted"], measured["mpc-handcrafted-rules"]
    assert rules["lane_share"] >= 0.9 > plain["lane_share"]
    assert rules["slow_zone_share"] >= 0.9 > plain["slow_zone_share"]


def test_the_rules_route_takes_no_narrower_water_than_the_shortest():
    from asv.dataset import scenario_seed
    from asv.families import scenario_for

    # Varied test scenario 8: a buoy chain beside a vessel alongside the quay. Weighting the
    # lane and the vessels' water must not make a gap between buoys the cheaper way (with
    # narrow water only 10 times dearer, it did, and the NMPC stalled by the buoys for 280 s).
    scenario = scenario_for("varied", scenario_seed(0, "test", 8), 8, None)

    def narrowest(geodesic):
        points = geodesic.path(*scenario.spawn[:2])
        return min(geodesic._clearance_at(x, y) for x, y in points[1:-1])

    shortest = CostToGo().geodesic_map(scenario)
    keeping = CostToGo(rules=True).geodesic_map(scenario)
    assert narrowest(keeping) >= narrowest(shortest) - 1e-9


@pytest.mark.acceptance
def test_mpc_learned_route_keeps_lane_and_slow_zones_where_mpc_learned_does_not():
    """The learned route and pace in closed loop from the hand-solved start: measured
    2026-12-22, mpc-learned-route docks in 53 s keeping 90 % of the lane's time and 90 % of the
    slow zones' within 0.25 m/s; mpc-learned docks keeping 0 % and 34 %."""
    from asv.controllers import build
    from asv.metrics import rule_metrics
    from asv.sim import PlantConfig, run_episode

    episode = run_episode(SCENARIO, build("mpc-learned-route"), PlantConfig(max_time=150))
    assert episode.outcome == "docked"
    measured = rule_metrics(SCENARIO, episode.t, episode.eta)
    assert measured["lane_share"] >= 0.8
    assert measured["slow_zone_share"] >= 0.8
