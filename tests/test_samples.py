"""Tests of irl.samples on synthetic demonstrations whose chains can be counted by hand.

The demonstrations are straight lines at constant speed sampled every 0.1 s in a real
scenario. A grid is centred on the vessel, which sits on the corner of cell (20, 20) (the grid
has an even size), so a line along +x (y constant) covers row 20, columns 20..39 before it
leaves: 20 cells. A line that ends on the grid ``rem`` metres ahead covers columns
20..floor(20 + 10 rem). Speeds and lengths are chosen so that no chain ends on a cell boundary.
"""

from __future__ import annotations

import numpy as np
import pytest

from asv.dataset import Demonstration
from asv.errors import ConfigurationError
from asv.features import GridSpec, feature_maps
from asv.harbour import make_scenario
from irl.samples import (
    SampleConfig,
    SampleSet,
    future_chain,
    history_window,
    samples_from_demos,
)

DT = 0.1
GRID = GridSpec(history_s=4.5)  # 45 steps of history: ends mid-cell at 0.1 m/s


@pytest.fixture(scope="module")
def scenario():
    return make_scenario(0)


def line_demo(
    scenario,
    start=(3.0, 0.0),
    direction=(1.0, 0.0),
    speed=0.1,
    n_steps=305,
    outcome="docked",
    index=0,
):
    """A straight run: n_steps + 1 states at DT, heading along ``direction``."""
    t = np.arange(n_steps + 1) * DT
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    xy = np.asarray(start, dtype=float) + (speed * t)[:, None] * d
    psi = np.full(n_steps + 1, np.arctan2(d[1], d[0]))
    eta = np.column_stack([xy, psi])
    nu = np.tile([speed, 0.0, 0.0], (n_steps + 1, 1))
    tau = np.zeros((n_steps, 3))
    return Demonstration(
        scenario=scenario,
        t=t,
        eta=eta,
        nu=nu,
        tau=tau,
        path=xy[[0, -1]],
        outcome=outcome,
        index=index,
        attempt=0,
    )


def row20(cols):
    cols = np.asarray(list(cols))
    return np.stack([np.full(len(cols), 20), cols], axis=1)


# ------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "kwargs", [{"every_s": 0.0}, {"every_s": -1.0}, {"max_horizon": 0}, {"dock_stay": -1}]
)
def test_sample_config_validation(kwargs):
    with pytest.raises(ConfigurationError):
        SampleConfig(**kwargs)


# --------------------------------------------------------------------------- future_chain
class TestFutureChain:
    def test_stops_where_the_line_leaves_the_grid(self, scenario):
        demo = line_demo(scenario)  # 3.05 m along +x
        chain = future_chain(demo.eta, 0, GRID, SampleConfig())
        np.testing.assert_array_equal(chain, row20(range(20, 40)))  # 20 cells, no stay

    @pytest.mark.parametrize(
        ("direction", "expected"),
        [
            ((1.0, 0.0), row20(range(20, 40))),  # east: 20 cells
            ((-1.0, 0.0), row20(range(20, -1, -1))),  # west: 21 (lower edge is on the grid)
            ((0.0, 1.0), np.stack([np.arange(20, 40), np.full(20, 20)], 1)),  # north: 20
            ((0.0, -1.0), np.stack([np.arange(20, -1, -1), np.full(21, 20)], 1)),  # south: 21
        ],
    )
    def test_leaving_in_each_direction(self, scenario, direction, expected):
        demo = line_demo(scenario, start=(6.0, 0.0), direction=direction)
        np.testing.assert_array_equal(future_chain(demo.eta, 0, GRID, SampleConfig()), expected)

    @pytest.mark.parametrize("k", [120, 200, 280])
    def test_ending_on_grid_appends_dock_stay(self, scenario, k):
        demo = line_demo(scenario)  # ends 0.01 (305 - k) m ahead of step k
        rem = 0.01 * (305 - k)
        last_col = int(np.floor(20 + 10 * rem))  # 38, 30, 22
        chain = future_chain(demo.eta, k, GRID, SampleConfig(dock_stay=10))
        moving = row20(range(20, last_col + 1))
        np.testing.assert_array_equal(chain[: len(moving)], moving)
        np.testing.assert_array_equal(chain[len(moving) :], np.tile([[20, last_col]], (10, 1)))
        assert len(chain) == len(moving) + 10

    def test_dock_stay_zero_appends_nothing(self, scenario):
        demo = line_demo(scenario)
        chain = future_chain(demo.eta, 200, GRID, SampleConfig(dock_stay=0))
        np.testing.assert_array_equal(chain, row20(range(20, 31)))

    def test_capped_at_max_horizon_plus_one(self, scenario):
        demo = line_demo(scenario)
        cfg = SampleConfig(max_horizon=15)
        leaving = future_chain(demo.eta, 0, GRID, cfg)
        np.testing.assert_array_equal(leaving, row20(range(20, 36)))  # 16 cells of 20
        docked = future_chain(demo.eta, 120, GRID, cfg)  # 19 moving + 10 stay, cut to 16
        np.testing.assert_array_equal(docked, row20(range(20, 36)))
        long_stay = future_chain(demo.eta, 280, GRID, SampleConfig(max_horizon=5, dock_stay=50))
        np.testing.assert_array_equal(long_stay, row20([20, 21, 22, 22, 22, 22]))

    def test_leave_and_return_gets_no_dock_stay(self, scenario):
        # 3.05 m east, then back west to the start: ends on the grid, but the chain stops at
        # the east edge, where the vessel is not docked.
        out = line_demo(scenario, n_steps=305)
        back = line_demo(scenario, start=tuple(out.eta[-1, :2]), direction=(-1.0, 0.0))
        eta = np.concatenate([out.eta, back.eta[1:]])
        chain = future_chain(eta, 0, GRID, SampleConfig(dock_stay=10))
        np.testing.assert_array_equal(chain, row20(range(20, 40)))

    def test_chain_starts_at_the_vessel_cell_and_is_gap_free(self, scenario):
        demo = line_demo(scenario, start=(4.0, -1.0), direction=(2.0, 1.0), speed=0.13)
        for k in range(0, 300, 37):
            chain = future_chain(demo.eta, k, GRID, SampleConfig())
            np.testing.assert_array_equal(chain[0], [20, 20])
            steps = np.abs(np.diff(chain, axis=0)).max(axis=1)
            assert np.all(steps <= 1)


# ------------------------------------------------------------------------- history_window
class TestHistoryWindow:
    def test_covers_history_s(self, scenario):
        demo = line_demo(scenario)
        h = history_window(demo.eta, 100, DT, GRID)
        assert h.shape == (46, 2)  # 4.5 s / 0.1 s back plus the current step
        np.testing.assert_array_equal(h, demo.eta[55:101, :2])
        assert demo.t[100] - demo.t[55] == pytest.approx(GRID.history_s)

    def test_clipped_at_the_start(self, scenario):
        demo = line_demo(scenario)
        np.testing.assert_array_equal(history_window(demo.eta, 10, DT, GRID), demo.eta[:11, :2])
        np.testing.assert_array_equal(history_window(demo.eta, 0, DT, GRID), demo.eta[:1, :2])

    def test_zero_history_is_the_current_position(self, scenario):
        demo = line_demo(scenario)
        h = history_window(demo.eta, 50, DT, GridSpec(history_s=0.0))
        np.testing.assert_array_equal(h, demo.eta[50:51, :2])


# ---------------------------------------------------------------------- samples_from_demos
class TestSamplesFromDemos:
    def test_samples_every_every_s(self, scenario):
        demo = line_demo(scenario)
        for every_s, stride in ((2.0, 20), (0.5, 5), (1.0, 10)):
            s = samples_from_demos([demo], GRID, SampleConfig(every_s=every_s))
            np.testing.assert_array_equal(s.step_index, np.arange(0, 305, stride))
            np.testing.assert_allclose(np.diff(demo.t[s.step_index]), every_s)

    def test_every_s_below_dt_samples_every_step(self, scenario):
        demo = line_demo(scenario, n_steps=30)
        s = samples_from_demos([demo], GRID, SampleConfig(every_s=0.01))
        np.testing.assert_array_equal(s.step_index, np.arange(30))

    def test_contents_of_each_sample(self, scenario):
        demo = line_demo(scenario)
        s = samples_from_demos([demo], GRID, SampleConfig())
        assert len(s) == 16
        assert s.features.shape == (16, 9, 40, 40) and s.features.dtype == np.float32
        np.testing.assert_array_equal(s.demo_index, np.zeros(16))
        np.testing.assert_array_equal(s.centres, demo.eta[s.step_index, :2])
        for n, k in enumerate(s.step_index):
            rem = 0.01 * (305 - k)
            if rem >= 2.0:
                np.testing.assert_array_equal(s.paths[n], row20(range(20, 40)))
            else:
                last = int(np.floor(20 + 10 * rem))
                assert len(s.paths[n]) == last - 20 + 1 + 10
        # Features: the state at step k with its history (past trajectory by hand at k=100:
        # 0.45 m behind -> columns 15..20 of row 20).
        n100 = int(np.flatnonzero(s.step_index == 100)[0])
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[20, 15:21] = 1.0
        np.testing.assert_array_equal(s.features[n100, 3], exp)
        np.testing.assert_allclose(s.features[n100, 4], 0.1, atol=1e-7)  # vx
        np.testing.assert_allclose(s.features[n100, 5], 0.0, atol=1e-7)  # vy
        state = np.concatenate([demo.eta[100], demo.nu[100]])
        ref = feature_maps(scenario, state, demo.eta[55:101, :2], GRID)
        np.testing.assert_array_equal(s.features[n100], ref)

    def test_single_cell_chains_are_skipped(self, scenario):
        # At k = 300 the vessel has 0.05 m to go: one cell; with no dock stay that is not a
        # sample (no move to learn from).
        demo = line_demo(scenario)
        s = samples_from_demos([demo], GRID, SampleConfig(dock_stay=0))
        assert 300 not in s.step_index and 280 in s.step_index
        assert all(len(p) >= 2 for p in s.paths)

    def test_non_docked_demos_are_skipped(self, scenario):
        demos = [
            line_demo(scenario, outcome="collision", index=0),
            line_demo(scenario, start=(4.0, 1.0), index=1),
            line_demo(scenario, outcome="timeout", index=2),
            line_demo(scenario, n_steps=0, index=3),  # a single state: no step
        ]
        s = samples_from_demos(demos, GRID, SampleConfig())
        assert len(s) == 16
        np.testing.assert_array_equal(s.demo_index, np.ones(16))
        np.testing.assert_allclose(s.centres[0], [4.0, 1.0])

    def test_no_docked_demo_raises(self, scenario):
        demos = [line_demo(scenario, outcome="collision"), line_demo(scenario, outcome="timeout")]
        with pytest.raises(ConfigurationError):
            samples_from_demos(demos, GRID, SampleConfig())
        with pytest.raises(ConfigurationError):
            samples_from_demos([], GRID, SampleConfig())


class TestSampleSetSubset:
    def test_subset_keeps_arrays_aligned(self, scenario):
        demos = [
            line_demo(scenario, start=(3.0, 0.0), index=0),
            line_demo(scenario, start=(6.0, -1.0), direction=(0.0, 1.0), n_steps=215, index=1),
        ]
        s = samples_from_demos(demos, GRID, SampleConfig())
        assert isinstance(s, SampleSet) and len(s) == 16 + 11
        mask = np.zeros(len(s), dtype=bool)
        mask[[1, 5, 16, 20, 26]] = True
        sub = s.subset(mask)
        idx = np.flatnonzero(mask)
        assert len(sub) == 5
        np.testing.assert_array_equal(sub.features, s.features[idx])
        np.testing.assert_array_equal(sub.demo_index, s.demo_index[idx])
        np.testing.assert_array_equal(sub.step_index, s.step_index[idx])
        np.testing.assert_array_equal(sub.centres, s.centres[idx])
        for a, i in zip(sub.paths, idx, strict=True):
            np.testing.assert_array_equal(a, s.paths[i])
        # Each sample still belongs to its own demonstration and step.
        for n in range(len(sub)):
            demo = demos[sub.demo_index[n]]
            np.testing.assert_array_equal(sub.centres[n], demo.eta[sub.step_index[n], :2])
        np.testing.assert_array_equal(sub.demo_index, [0, 0, 1, 1, 1])

    def test_empty_subset(self, scenario):
        s = samples_from_demos([line_demo(scenario)], GRID, SampleConfig())
        sub = s.subset(np.zeros(len(s), dtype=bool))
        assert len(sub) == 0 and sub.features.shape == (0, 9, 40, 40)
