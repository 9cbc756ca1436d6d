"""The learned route (irl.route): soft value, visitation, gradient, demonstrations, files."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from irl import route
from irl.route import BasinMDP, RouteModel, RouteTrainConfig

R = 0.5


def _toy_mdp(seed: int = 0) -> BasinMDP:
    """A 5 x 6 lattice with a wall of three blocked cells; goal at the right end."""
    free = np.ones((5, 6), dtype=bool)
    free[1:4, 3] = False
    features = np.random.default_rng(seed).uniform(0, 1, (len(route.ROUTE_FEATURES), 5, 6))
    features[0] = 1.0
    return BasinMDP(0.0, 0.0, R, free, features, (2, 5))


def _dense_value(mdp: BasinMDP, cost: np.ndarray) -> np.ndarray:
    """The soft value by a dense linear solve of the desirability Z = exp(V):
    Z(s) = sum_moves exp(-l c(s')) Z(s') for s != goal, Z(goal) = 1 (a second method)."""
    n_rows, n_cols = cost.shape
    cells = [(i, j) for i in range(n_rows) for j in range(n_cols) if mdp.free[i, j]]
    index = {c: k for k, c in enumerate(cells)}
    a = np.eye(len(cells))
    b = np.zeros(len(cells))
    for (i, j), k in index.items():
        if (i, j) == mdp.goal:
            b[k] = 1.0
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                nxt = (i + di, j + dj)
                if (di, dj) == (0, 0) or nxt not in index:
                    continue
                a[k, index[nxt]] -= math.exp(-math.hypot(di, dj) * R * cost[nxt])
    z = np.linalg.solve(a, b)
    out = np.full(cost.shape, -np.inf)
    for c, k in index.items():
        out[c] = math.log(z[k])
    return out


def test_soft_value_matches_a_dense_linear_solve():
    mdp = _toy_mdp()
    cost = route.cost_floor(R) + np.random.default_rng(1).uniform(0, 3, mdp.free.shape)
    value = route.soft_value(mdp, cost)
    reference = _dense_value(mdp, cost)
    assert np.array_equal(np.isfinite(value), mdp.free)
    assert np.allclose(value[mdp.free], reference[mdp.free], atol=1e-7)
    assert value[mdp.goal] == 0.0


def test_soft_value_is_at_least_the_hard_least_cost_and_near_it_when_costs_are_high():
    """V >= -(least path cost); with costs 50x the floor the entropy term is small."""
    mdp = _toy_mdp()
    start = (2, 0)
    # Least cost with a uniform cost c: the octile distance around the wall, times c.
    for scale in (1.0, 50.0):
        c = scale * route.cost_floor(R)
        value = route.soft_value(mdp, np.full(mdp.free.shape, c))
        least = c * R * (2 * math.sqrt(2) + 1 + 2 * math.sqrt(2))  # (2,0)->(4,2)->(4,3)->(2,5)
        assert value[start] >= -least - 1e-9
        if scale == 50.0:
            assert value[start] <= -least + 2.0


def test_soft_value_refuses_costs_below_the_floor():
    mdp = _toy_mdp()
    with pytest.raises(ConfigurationError, match="floor"):
        route.soft_value(mdp, np.full(mdp.free.shape, 0.5 * route.cost_floor(R)))


def test_expected_entries_are_minus_the_value_gradient():
    """dV(start)/dc(s') = -(expected length entered into s'), checked by finite differences."""
    mdp = _toy_mdp(2)
    cost = route.cost_floor(R) + np.random.default_rng(3).uniform(0, 2, mdp.free.shape)
    start = (0, 0)
    entries = route.expected_entries(mdp, cost, [start])[0]
    assert entries[~mdp.free].sum() == 0.0
    # Every path ends by entering the goal once: at least one cell length, at most a diagonal.
    assert R - 1e-9 <= entries[mdp.goal] <= R * math.sqrt(2) + 1e-9
    h = 1e-5
    for cell in [(0, 1), (4, 2), (2, 4), (1, 1), mdp.goal]:
        up, down = cost.copy(), cost.copy()
        up[cell] += h
        down[cell] -= h
        fd = route.soft_value(mdp, up)[start] - route.soft_value(mdp, down)[start]
        assert -fd / (2 * h) == pytest.approx(entries[cell], rel=1e-4, abs=1e-7)


def test_nll_gradient_matches_finite_differences():
    mdp = _toy_mdp(4)
    cells = [(0, 0), (0, 1), (0, 2), (0, 3), (1, 4), (2, 5)]
    problem = (mdp, route._demo_entries(mdp, cells)[None], [cells[0]])
    w = np.array([1.5, 0.3, 0.2, 0.4, 0.6, 0.1])
    nll, grad = route._nll_and_gradient(w, [problem], 0.05)
    for k in range(len(w)):
        e = np.zeros_like(w)
        e[k] = 1e-6
        fd = (
            route._nll_and_gradient(w + e, [problem], 0.05)[0]
            - route._nll_and_gradient(w - e, [problem], 0.05)[0]
        ) / 2e-6
        assert grad[k] == pytest.approx(fd, rel=1e-4, abs=1e-6)
    assert nll > 0  # a probability below one


def test_demo_cells_fill_jumps_stop_at_the_goal_and_refuse_blocked_chains():
    mdp = _toy_mdp()
    # Points 1 m apart: every jump of two cells is filled in; the chain stops in the goal.
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 2.0], [2.5, 1.0], [9.0, 9.0]])
    cells = route.demo_cells(mdp, xy)
    assert cells[0] == (0, 0) and cells[-1] == mdp.goal
    steps = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(cells[:-1], cells[1:], strict=True)]
    assert all(max(abs(di), abs(dj)) == 1 for di, dj in steps)
    assert route.demo_cells(mdp, np.array([[0.0, 0.0], [1.0, 0.5]])) is None  # misses the goal
    # Straight through the wall at column 3.
    assert route.demo_cells(mdp, np.array([[0.0, 1.0], [2.5, 1.0]])) is None


def test_the_lane_features_are_zero_on_each_lanes_centre_line_for_travel_to_the_goal():
    scenario = make_scenario(3)
    half = scenario.config.waterway_width / 2
    tx = scenario.target[0]
    # West of the goal the vessel travels east: starboard is south (y < 0); east of it, north.
    xs = np.array([tx - 5.0, tx - 5.0, tx + 5.0, tx + 5.0, tx - 5.0, tx - 5.0])
    ys = np.array([-half / 2, half / 2, -half / 2, half / 2, 0.0, -half / 4])
    features = route.route_features(scenario, xs, ys)
    starboard = features[route.ROUTE_FEATURES.index("off_starboard_lane")]
    port = features[route.ROUTE_FEATURES.index("off_port_lane")]
    assert starboard.tolist() == [0.0, 1.0, 1.0, 0.0, 1.0, 0.5]
    assert port.tolist() == [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    assert np.all(features >= 0.0) and np.all(features <= 1.0)


def _sample_path(mdp, solved, start, rng, limit=400):
    """One path from the MaxEnt policy (the model's own demonstrations)."""
    n_cols = mdp.free.shape[1]
    cell, out = start, [start]
    while cell != mdp.goal and len(out) < limit:
        here = np.flatnonzero(solved.src == cell[0] * n_cols + cell[1])
        p = solved.prob[here]
        k = here[rng.choice(len(p), p=p / p.sum())]
        cell = divmod(int(solved.dst[k]), n_cols)
        out.append(cell)
    return out


@pytest.mark.parametrize("half", ["off_starboard_lane", "off_port_lane"])
def test_training_recovers_which_lane_the_data_keeps_and_how_strongly(half):
    """Paths drawn from a known model that charges the water off one lane: the fit charges the
    same by about as much, and the other lane about nothing (the NLL is convex)."""
    scenario = make_scenario(3)
    mdp = BasinMDP.build(scenario, R)
    weights = dict.fromkeys(route.ROUTE_FEATURES, 0.0) | {"length": 1.0, half: 6.0}
    truth = RouteModel(tuple(weights.values()), R)
    solved = route._solve(mdp, truth.cost(mdp.features))
    rng = np.random.default_rng(0)
    starts = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.isfinite(solved.value)), strict=True)]
    demos = []
    for k in rng.choice(len(starts), 40, replace=False):
        cells = _sample_path(mdp, solved, starts[k], rng)
        xy = np.array([mdp.centre(i, j) for i, j in cells])
        demos.append(SimpleNamespace(scenario=scenario, eta=np.column_stack([xy, 0 * xy[:, 0]])))
    model, report = route.train_route(demos, RouteTrainConfig(l2=1e-3, max_iterations=60))
    assert report["used"] == 40 and report["left_out"] == 0
    other = "off_port_lane" if half == "off_starboard_lane" else "off_starboard_lane"
    assert model.weight(half) == pytest.approx(6.0, abs=2.0)
    assert model.weight(other) < 1.0
    assert route.route_nll(model, demos)[0] <= route.route_nll(truth, demos)[0] + 1e-6


def test_route_model_files_round_trip_and_refuse_what_is_not_one(tmp_path):
    model = RouteModel((2.0, 1.0, 0.5, 0.7, 0.0, 0.2), 0.5, {"used": 3}, (0.1,) * 7)
    path = route.save_route(model, tmp_path / "r.json")
    assert route.load_route(path) == model
    good = json.loads(path.read_text())

    def refused(payload, match):
        bad = tmp_path / "bad.json"
        bad.write_text(payload if isinstance(payload, str) else json.dumps(payload))
        with pytest.raises(ConfigurationError, match=match):
            route.load_route(bad)

    refused("{", "not a JSON")
    refused({**good, "magic": "x"}, "not an asv-docking route")
    refused({**good, "schema_version": 2}, "schema")
    refused({**good, "features": ["length"]}, "features")
    refused({**good, "weights": [1e9, 0, 0, 0, 0, 0]}, "finite weights")
    refused({**good, "weights": [-1, 0, 0, 0, 0, 0]}, "finite weights")
    refused({**good, "weights": [1, 0, 0, 0]}, "finite weights")
    refused({**good, "weights": [0.0] * 5000}, "got 5000 values")
    refused({**good, "pace": {"features": ["constant"], "weights": [0.0]}}, "pace must be")
    refused({**good, "pace": {**good["pace"], "weights": [99.0] * 7}}, "finite weights")
    refused({**good, "weights": "1,2"}, "must be a list")
    refused({**good, "resolution": 0.01}, "resolution")
    refused("[" * 100 + "]" * 100, "deeper")
    refused(" " * (route.MAX_ROUTE_BYTES + 1), "larger|bytes")
    with pytest.raises(ConfigurationError):
        route.load_route(tmp_path / "missing.json")


def _pace_demos(scenario, weights, n=4000, seed=0):
    """Positions across the basin, speeds exp(b . g) x U(0.5, 1): a known upper quantile."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = scenario.config.bounds
    xy = rng.uniform((x0, y0), (x1, y1), (n, 2))
    speed = route.RouteModel((0.0,) * 6, 0.5, {}, weights).pace_limit(
        route.pace_features(scenario, xy[:, 0], xy[:, 1])
    ) * rng.uniform(0.5, 1.0, n)
    nu = np.column_stack([speed, np.zeros(n), np.zeros(n)])
    eta = np.column_stack([xy, np.zeros(n)])
    return [SimpleNamespace(scenario=scenario, eta=eta, nu=nu)]


def test_fit_pace_recovers_a_known_upper_speed():
    """Quantile 0.9 of exp(b . g) U(0.5, 1) is exp(b . g) x 0.95: the fitted limit is that,
    everywhere (the features at three scales are collinear, so the weights themselves are not
    what to compare)."""
    scenario = make_scenario(3)
    truth = (math.log(0.3), -0.8, 0.0, 0.0, -0.5, 0.0, 0.0)
    (demo,) = _pace_demos(scenario, truth)
    weights, report = route.fit_pace([demo], quantile=0.9, every=1)
    assert report["samples"] == 4000
    g = route.pace_features(scenario, demo.eta[:, 0], demo.eta[:, 1])
    fitted = RouteModel((0.0,) * 6, 0.5, {}, weights).pace_limit(g)
    expected = 0.95 * RouteModel((0.0,) * 6, 0.5, {}, truth).pace_limit(g)
    assert np.median(np.abs(fitted / expected - 1.0)) < 0.03
    assert np.mean(demo.nu[:, 0] <= fitted) == pytest.approx(0.9, abs=0.01)


def test_the_slow_zone_term_keeps_the_learned_pace_only_where_it_is_slow(tmp_path):
    from mpc.costs import SlowZone
    from mpc.problem import StepInputs

    scenario = make_scenario(3)
    pace = (math.log(0.4), -1.5, 0.0, 0.0, 0.0, 0.0, 0.0)  # 0.4 m/s, 0.09 m/s at a hull
    path = route.save_route(RouteModel((0.0,) * 6, 0.5, {}, pace), tmp_path / "pace.json")
    term = SlowZone(learned_pace=str(path), fraction=1.0)
    hull = route.vessel_polygons(scenario)[0].exterior.coords[0]

    def limit(x, y):
        state = np.array([x, y, 0.0, 0.0, 0.0, 0.0])
        inputs = StepInputs(t=0.0, state=state, scenario=scenario)
        return float(term.values(inputs)["speed_limit"][0])

    assert limit(*hull) == pytest.approx(0.4 * math.exp(-1.5), rel=1e-6)
    far = (scenario.spawn[0], 0.0)
    assert limit(*far) == 10.0  # no limit where the pace is its cruise
    with pytest.raises(ConfigurationError, match="no learned pace"):
        bare = route.save_route(RouteModel((0.0,) * 6, 0.5), tmp_path / "bare.json")
        SlowZone(learned_pace=str(bare))


def test_train_route_writes_a_model_that_loads_and_routes(tmp_path):
    """The command end to end on a two-demonstration dataset: a route file that loads, with its
    pace, its report, and weights in bounds."""
    from asv.cli import main
    from asv.dataset import GenerationConfig, generate
    from asv.planner import PlannerConfig

    data = tmp_path / "ds"
    config = GenerationConfig(n_train=2, n_test=1, seed=5, planner=PlannerConfig(iterations=300))
    generate(data, config, workers=1, progress=False)
    out, report = tmp_path / "r.json", tmp_path / "r.report.json"
    assert main(["train-route", "--data", str(data), "--out", str(out), "--json", str(report)]) == 0
    model = route.load_route(out)
    assert model.pace is not None and all(0.0 <= w <= route.MAX_ROUTE_WEIGHT for w in model.weights)
    written = json.loads(report.read_text())
    assert written["used"] + written["left_out"] == 2 and written["test_used"] == 1
    assert model.trained_on["expert"] == "expert"


def test_a_basin_too_large_for_a_route_lattice_is_refused_before_it_is_built(monkeypatch):
    scenario = make_scenario(3)
    monkeypatch.setattr(route, "MAX_BASIN_CELLS", 100)
    with pytest.raises(ConfigurationError, match="more than a route lattice may have"):
        BasinMDP.build(scenario, 0.5)
