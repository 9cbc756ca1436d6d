"""Tests of asv.features against cells, distances and coverages computed by hand or with shapely.

The harbour geometry used here is written again from the ``HarbourConfig`` defaults (bays 3 m
wide and deep, piers 0.4 m wide, an 8 m waterway, 0.3 m walls): the north row's piers are
``x in [k * 3.4, k * 3.4 + 0.4]``, ``y in [4, 7]`` and the back wall is ``y in [7, 7.3]``
over the whole basin ``x in [-2.3, 16.3]``. Scenario seed 0 has bays 0 and 1 free and bay 1
(``x in [3.8, 6.8]``, ``y in [4, 7]``, target (5.3, 5.5)) as its goal.

Floating point note on cell boundaries: ``world_to_cell`` floors ``(p - centre + extent / 2) /
resolution``. A point exactly on a cell boundary goes to the upper cell (the cell whose lower
edge it is), and the grid's lower edge is on the grid while its upper edge is not. With a
resolution that is not a binary fraction (0.1) a decimal boundary such as x = 0.3 is not
representable, and the float nearest to it may land on either side; the boundary convention is
therefore checked with a binary-exact resolution (0.125) and at exactly representable points.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from asv.errors import ConfigurationError
from asv.features import (
    CHANNEL_NAMES,
    N_ENV_CHANNELS,
    N_KIN_CHANNELS,
    FeatureNormaliser,
    GridSpec,
    chain_cells,
    feature_maps,
    trajectory_samples,
)
from asv.harbour import make_scenario

GRID = GridSpec()  # 40 x 40 cells of 0.1 m
RES = 0.1

# Hand-written layout (HarbourConfig defaults), see the module docstring.
PIER_1 = (3.4, 4.0, 3.8, 7.0)  # north pier k = 1, between bays 0 and 1
BACK_WALL_NORTH = (-2.3, 7.0, 16.3, 7.3)
GOAL_BAY_1 = (3.8, 4.0, 6.8, 7.0)
TARGET_1 = (5.3, 5.5)

# A grid centred half a cell off the 0.1 m lattice, so that every pier/wall edge runs through
# the middle of a cell: with subsamples=2 the coverages are then exactly 0, .25, .5, .75, 1
# and equal the covered area fractions. Grid: x in [1.65, 5.65], y in [3.55, 7.55].
PIER_CENTRE = (3.65, 5.55)


@pytest.fixture(scope="module")
def scenario():
    sc = make_scenario(0)
    # The hand-written expectations below rely on this draw.
    assert sc.goal_bay == 1
    assert 0 not in sc.occupied and 1 not in sc.occupied
    assert sc.target[:2] == pytest.approx(TARGET_1)
    return sc


def state_at(x, y, psi=0.0, u=0.0, v=0.0, r=0.0):
    return np.array([x, y, psi, u, v, r], dtype=float)


# ------------------------------------------------------------------------------ GridSpec
class TestGridSpecValidation:
    @pytest.mark.parametrize(
        "kwargs",
        [
            {"size": 7},
            {"size": 0},
            {"resolution": 0.0},
            {"resolution": -0.1},
            {"goal_scale": 0.0},
            {"goal_scale": -1.0},
            {"history_s": -0.1},
            {"subsamples": 0},
        ],
    )
    def test_invalid_values_raise(self, kwargs):
        with pytest.raises(ConfigurationError):
            GridSpec(**kwargs)

    def test_configuration_error_is_a_value_error(self):
        with pytest.raises(ValueError):
            GridSpec(size=3)

    def test_boundary_values_are_accepted(self):
        g = GridSpec(size=8, history_s=0.0, subsamples=1)
        assert g.size == 8 and g.extent == pytest.approx(0.8)

    @pytest.mark.parametrize(
        "kwargs",
        [
            {"resolution": float("nan")},
            {"resolution": float("inf")},
            {"goal_scale": float("nan")},
            {"size": 40.5},
        ],
    )
    def test_non_finite_or_non_integer_values_raise(self, kwargs):
        with pytest.raises(ConfigurationError):
            GridSpec(**kwargs)


class TestGridConventions:
    def test_extent_and_offsets(self):
        assert GRID.extent == pytest.approx(4.0)
        off = GRID.offsets()
        assert off.shape == (40,)
        assert off[0] == pytest.approx(-1.95)
        assert off[-1] == pytest.approx(1.95)
        np.testing.assert_allclose(np.diff(off), RES)
        np.testing.assert_allclose(off, -off[::-1], atol=1e-12)  # symmetric about the centre

    def test_odd_size_has_a_cell_centred_on_the_grid_centre(self):
        off = GridSpec(size=9, resolution=0.5).offsets()
        np.testing.assert_allclose(off, [-2, -1.5, -1, -0.5, 0, 0.5, 1, 1.5, 2], atol=1e-12)

    def test_cell_centres(self):
        xs, ys = GRID.cell_centres((10.0, -3.0))
        np.testing.assert_allclose(xs, 10.0 - 2.0 + (np.arange(40) + 0.5) * RES)
        np.testing.assert_allclose(ys, -3.0 - 2.0 + (np.arange(40) + 0.5) * RES)

    @pytest.mark.parametrize(
        ("point", "cell"),
        [
            ((10.01, -2.99), (20, 20)),  # just NE of the centre
            ((9.99, -2.99), (20, 19)),  # just west: column (x) changes, row (y) does not
            ((10.01, -3.01), (19, 20)),  # just south: row changes
            ((8.001, -4.999), (0, 0)),  # lower-left corner cell
            ((11.999, -4.999), (0, 39)),  # lower-right: x -> column 39
            ((8.001, -1.001), (39, 0)),  # upper-left: y -> row 39
            ((11.999, -1.001), (39, 39)),
            ((10.0 + 1.25, -3.0 - 0.75), (12, 32)),  # rel (3.25, 1.25) m -> col 32, row 12
        ],
    )
    def test_world_to_cell_row_is_y_col_is_x(self, point, cell):
        got = GRID.world_to_cell(np.array([point]), (10.0, -3.0))
        assert got.shape == (1, 2) and got.dtype == np.int64
        assert tuple(got[0]) == cell

    def test_boundary_goes_to_the_upper_cell(self):
        g = GridSpec(size=16, resolution=0.125)  # binary-exact, extent 2 m
        # x = 0.25 is the boundary between columns 9 ([0.125, 0.25)) and 10 ([0.25, 0.375)).
        pts = np.array([[0.25, 0.0], [0.0, 0.25], [-0.125, -0.375], [0.0, 0.0]])
        np.testing.assert_array_equal(
            g.world_to_cell(pts, (0.0, 0.0)), [[8, 10], [10, 8], [5, 7], [8, 8]]
        )

    def test_grid_edges_lower_on_upper_off(self):
        pts = np.array([[-2.0, 0.0], [0.0, -2.0], [2.0, 0.0], [0.0, 2.0]])
        cells = GRID.world_to_cell(pts, (0.0, 0.0))
        np.testing.assert_array_equal(cells, [[20, 0], [0, 20], [20, 40], [40, 20]])
        np.testing.assert_array_equal(GRID.on_grid(cells), [True, True, False, False])

    def test_round_trip_at_cell_centres(self):
        centre = (12.3456, -7.891)
        ii, jj = np.meshgrid(np.arange(40), np.arange(40), indexing="ij")
        cells = np.stack([ii.ravel(), jj.ravel()], axis=1)
        world = GRID.cell_to_world(cells, centre)
        xs, ys = GRID.cell_centres(centre)
        np.testing.assert_allclose(world[:, 0], xs[cells[:, 1]])
        np.testing.assert_allclose(world[:, 1], ys[cells[:, 0]])
        np.testing.assert_array_equal(GRID.world_to_cell(world, centre), cells)

    def test_world_to_cell_accepts_a_single_point(self):
        np.testing.assert_array_equal(GRID.world_to_cell([1.0, 1.0], (1.0, 1.0)), [[20, 20]])

    def test_on_grid(self):
        cells = np.array([[0, 0], [39, 39], [-1, 0], [0, 40], [40, -1], [20, 39]])
        np.testing.assert_array_equal(GRID.on_grid(cells), [1, 1, 0, 0, 0, 1])
        batched = cells.reshape(2, 3, 2)
        np.testing.assert_array_equal(GRID.on_grid(batched), [[1, 1, 0], [0, 0, 1]])


# -------------------------------------------------------------------------- feature maps
def ref_coverage(rects, centre, grid=GRID):
    """Covered area fraction of every cell by the union of axis-aligned rectangles (shapely)."""
    union = shapely.union_all([box(*r) for r in rects])
    h = grid.extent / 2
    out = np.zeros((grid.size, grid.size))
    for i in range(grid.size):
        for j in range(grid.size):
            x0 = centre[0] - h + j * grid.resolution
            y0 = centre[1] - h + i * grid.resolution
            cell = box(x0, y0, x0 + grid.resolution, y0 + grid.resolution)
            out[i, j] = cell.intersection(union).area / cell.area
    return out


@pytest.fixture(scope="module")
def maps(scenario):
    """Features of a vessel at PIER_CENTRE, at rest, heading east, no history."""
    return feature_maps(scenario, state_at(*PIER_CENTRE), None, GRID)


class TestFeatureMaps:
    def test_shape_dtype_and_channel_order(self, maps):
        assert maps.shape == (9, 40, 40) and maps.dtype == np.float32
        assert len(CHANNEL_NAMES) == 9 == N_ENV_CHANNELS + N_KIN_CHANNELS
        assert CHANNEL_NAMES == (
            "environment",
            "goal_proximity",
            "goal_region",
            "past_trajectory",
            "vx",
            "vy",
            "yaw_rate",
            "pos_x",
            "pos_y",
        )

    def test_pier_cells_by_hand(self, maps):
        # Grid x in [1.65, 5.65], y in [3.55, 7.55]; column j spans x in [1.65 + .1 j, ...],
        # row i spans y in [3.55 + .1 i, ...]. Pier x in [3.4, 3.8] -> column 17 half, 18-20
        # full, 21 half; pier y from 4 -> row 4 half; back wall y in [7, 7.3] -> row 34 half
        # (pier below it in columns 17-21), rows 35-36 full, row 37 half; rows 38-39 outside.
        env = maps[0]
        exp = np.zeros((40, 40))
        exp[4, 17:22] = [0.25, 0.5, 0.5, 0.5, 0.25]  # pier's south end (corners quarter)
        exp[5:34, 17:22] = [0.5, 1, 1, 1, 0.5]
        exp[34, :] = 0.5
        exp[34, 17:22] = [0.75, 1, 1, 1, 0.75]  # concave corners of pier and back wall
        exp[35:37, :] = 1.0
        exp[37, :] = 0.5
        np.testing.assert_array_equal(env, exp.astype(np.float32))
        # A few cells named explicitly.
        assert env[20, 19] == 1.0  # inside the pier
        assert env[20, 10] == 0.0  # bay 0 water
        assert env[20, 30] == 0.0  # bay 1 water
        assert env[4, 17] == 0.25 and env[20, 21] == 0.5 and env[34, 21] == 0.75
        assert set(np.unique(env)) == {0.0, 0.25, 0.5, 0.75, 1.0}

    def test_obstacle_coverage_equals_shapely_area_fraction(self, maps):
        ref = ref_coverage([PIER_1, BACK_WALL_NORTH], PIER_CENTRE)
        np.testing.assert_allclose(maps[0], ref, atol=1e-9)

    def test_cell_aligned_grid_has_no_fractional_coverage(self, scenario):
        # Centre on the 0.1 m lattice: the pier's faces are cell boundaries.
        maps = feature_maps(scenario, state_at(3.6, 5.5), None, GRID)
        ref = ref_coverage([PIER_1, BACK_WALL_NORTH], (3.6, 5.5))
        np.testing.assert_allclose(maps[0], ref, atol=1e-9)
        assert set(np.unique(maps[0])) == {0.0, 1.0}
        # x in [1.6, 5.6]: pier columns 18..21; y in [3.5, 7.5]: pier rows from 5.
        assert maps[0][5:35, 18:22].min() == 1.0
        assert maps[0][5:35, 17].max() == 0.0 and maps[0][5:35, 22].max() == 0.0
        assert maps[0][4, 18:22].max() == 0.0

    def test_goal_proximity_by_hand(self, maps):
        # Cell (i, j) centre: (1.7 + 0.1 j, 3.6 + 0.1 i); target (5.3, 5.5), goal_scale 2 m.
        cases = {
            (19, 36): 0.0,  # the target's own cell centre
            (0, 0): math.hypot(5.3 - 1.7, 5.5 - 3.6),
            (39, 39): math.hypot(5.6 - 5.3, 7.5 - 5.5),
            (10, 20): math.hypot(5.3 - 3.7, 5.5 - 4.6),
        }
        for (i, j), d in cases.items():
            assert maps[1][i, j] == pytest.approx(math.exp(-d / 2.0), rel=1e-6), (i, j)
        assert maps[1].max() == pytest.approx(1.0, rel=1e-6)
        assert np.unravel_index(np.argmax(maps[1]), (40, 40)) == (19, 36)

    def test_goal_proximity_scale_and_far_goal(self, scenario):
        g = GridSpec(goal_scale=0.5)
        # Vessel 5.5 m south of the target in the waterway: goal off the grid.
        maps = feature_maps(scenario, state_at(5.3, 0.0), None, g)
        xs, ys = g.cell_centres((5.3, 0.0))
        d = np.hypot(xs[None, :] - 5.3, ys[:, None] - 5.5)
        np.testing.assert_allclose(maps[1], np.exp(-d / 0.5), rtol=1e-5)
        assert np.all(np.diff(maps[1][:, 20]) > 0)  # grows towards the goal (north)

    def test_goal_region_covers_the_goal_bay_only(self, maps):
        # Bay 1: x in [3.8, 6.8] -> column 21 half, 22-39 full; y in [4, 7] -> row 4 half,
        # rows 5-33 full, row 34 half. Bay 0 (x < 3.4, free but not the goal) stays 0.
        exp = np.zeros((40, 40))
        exp[5:34, 22:] = 1.0
        exp[5:34, 21] = 0.5
        exp[4, 22:] = 0.5
        exp[34, 22:] = 0.5
        exp[4, 21] = exp[34, 21] = 0.25
        np.testing.assert_array_equal(maps[2], exp.astype(np.float32))
        np.testing.assert_allclose(maps[2], ref_coverage([GOAL_BAY_1], PIER_CENTRE), atol=1e-9)
        assert maps[2][:, :17].max() == 0.0  # bay 0

    def test_goal_region_empty_far_from_the_goal(self, scenario):
        maps = feature_maps(scenario, state_at(12.0, 0.0), None, GRID)
        assert maps[2].max() == 0.0

    def test_no_history_gives_an_empty_trajectory_map(self, maps, scenario):
        assert maps[3].max() == 0.0
        empty = feature_maps(scenario, state_at(*PIER_CENTRE), np.zeros((0, 2)), GRID)
        assert empty[3].max() == 0.0

    def test_past_trajectory_marks_exactly_the_cells_passed(self, scenario):
        cx, cy = 6.0, 1.0  # open water
        # East along y = cy + 0.05 (row 20) from x = cx - 0.95 (column 10) to cx + 0.05
        # (column 20), then north along x = cx + 0.05 (column 20) up to y = cy + 0.55 (row 25).
        history = np.array([[cx - 0.95, cy + 0.05], [cx + 0.05, cy + 0.05], [cx + 0.05, cy + 0.55]])
        maps = feature_maps(scenario, state_at(cx, cy), history, GRID)
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[20, 10:21] = 1.0
        exp[20:26, 20] = 1.0
        np.testing.assert_array_equal(maps[3], exp)

    def test_past_trajectory_ignores_the_off_grid_part(self, scenario):
        cx, cy = 6.0, 1.0
        # From 3 m west (off the grid) to the vessel, along row 20: columns 0..20 only.
        history = np.array([[cx - 3.0, cy + 0.05], [cx + 0.05, cy + 0.05]])
        maps = feature_maps(scenario, state_at(cx, cy), history, GRID)
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[20, 0:21] = 1.0
        np.testing.assert_array_equal(maps[3], exp)
        # Leaves and re-enters: both on-grid parts are drawn.
        history = np.array(
            [[cx + 0.05, cy - 1.55], [cx + 0.05, cy - 3.0], [cx + 1.05, cy - 3.0], [cx + 1.05, cy]]
        )
        maps = feature_maps(scenario, state_at(cx, cy), history, GRID)
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[0:5, 20] = 1.0  # x = cx + 0.05: column 20, from y = cy - 1.55 (row 4) south
        # x = cx + 1.05: column 30, from the grid's lower edge up to y = cy, which is the
        # lower boundary of row 20 and so lies in row 20.
        exp[0:21, 30] = 1.0
        np.testing.assert_array_equal(maps[3], exp)

    def test_past_trajectory_against_shapely_for_segments_crossing_the_window(self, scenario):
        """Independent rasterisation: a cell is marked if the polyline crosses it for more
        than 1.5 sampling steps (sampling is at a fifth of a cell, 0.02 m), and only if it
        touches it. Segments that start and end off the grid, or far away, cross it."""
        c = (6.0, 1.0)
        histories = [
            np.array(
                [[c[0] - 3.0, c[1] - 2.7], [c[0] + 2.5, c[1] + 2.9]]
            ),  # through, off-grid ends
            np.array([[c[0] + 0.3, c[1] - 0.2], [c[0] + 4.0e5, c[1] + 3.0e5]]),  # to far away
            np.array([[c[0] - 2.2, c[1] + 1.0], [c[0] + 0.7, c[1] - 2.4], [c[0] + 0.1, c[1]]]),
        ]
        for history in histories:
            got = feature_maps(scenario, state_at(*c), history, GRID)[3]
            line = LineString(history)
            must = np.zeros((40, 40), dtype=bool)
            may = np.zeros((40, 40), dtype=bool)
            for i in range(40):
                for j in range(40):
                    cell = cell_box((i, j), c)
                    must[i, j] = cell.intersection(line).length > 1.5 * RES / 5
                    may[i, j] = cell.buffer(1e-9).intersects(line)
            assert must.sum() > 20
            assert np.all(got[must] == 1.0) and np.all(got[~may] == 0.0)

    def test_far_outlier_in_the_history_is_clipped_not_sampled(self, scenario):
        """One pose 1000 km away: only the segments' parts in the grid's window are sampled
        (before: 0.02 m steps all the way, 1e8 points, 36 s and 12 GB), and the map is the
        one drawn without the far part."""
        c = np.array([6.0, 1.0])
        near = c + np.array([[-1.0, 0.05], [-0.5, 0.05], [0.0, 0.25]])
        history = np.insert(near, 2, c + [1.0e6, 0.05], axis=0)
        samples = trajectory_samples(history, c, GRID)
        # At most the window's diagonal per segment, at 0.02 m steps.
        per_segment = math.hypot(GRID.extent + 2 * RES, GRID.extent + 2 * RES) / (RES / 5)
        assert len(samples) <= len(history) * (per_segment + 2)
        maps = feature_maps(scenario, state_at(*c), history, GRID)
        # East along y = 1.05 (row 20) from x = 5 (column 10) off the grid, back along
        # y = 1.25 (row 22, it drops 0.2 m in 1000 km) to x = 6 (column 20).
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[20, 10:] = 1.0
        exp[22, 20:] = 1.0
        np.testing.assert_array_equal(maps[3], exp)

    def test_past_trajectory_skips_non_finite_points(self, scenario):
        c = (6.0, 1.0)
        history = np.array([[6.05, 1.05], [np.nan, 1.0], [6.25, 1.05]])
        maps = feature_maps(scenario, state_at(*c), history, GRID)
        exp = np.zeros((40, 40), dtype=np.float32)
        exp[20, 20:23] = 1.0
        np.testing.assert_array_equal(maps[3], exp)

    def test_trajectory_samples_are_chain_cells_samples_in_the_window(self):
        """The same map as rasterising chain_cells' full chain, for random polylines that
        wander on and off the grid (the map did not change where it was right)."""
        rng = np.random.default_rng(5)
        for _ in range(200):
            c = rng.uniform(-5, 5, 2)
            pts = c + rng.uniform(-4, 4, size=(int(rng.integers(1, 7)), 2)) * rng.choice([0.5, 2])
            full = chain_cells(pts, c, GRID, stop_at_edge=False)
            full = {tuple(map(int, cell)) for cell in full[GRID.on_grid(full)]}
            cells = GRID.world_to_cell(trajectory_samples(pts, c, GRID), c)
            mine = {tuple(map(int, cell)) for cell in cells[GRID.on_grid(cells)]}
            assert mine == full

    @pytest.mark.parametrize(
        ("psi", "u", "v", "vx", "vy"),
        [
            (math.pi / 2, 0.2, 0.0, 0.0, 0.2),
            (0.0, 0.3, -0.1, 0.3, -0.1),
            (math.pi, 0.2, 0.1, -0.2, -0.1),
            (math.pi / 6, 0.4, 0.2, 0.4 * math.sqrt(3) / 2 - 0.1, 0.2 + 0.2 * math.sqrt(3) / 2),
            (-math.pi / 2, 0.0, 0.25, 0.25, 0.0),
        ],
    )
    def test_kinematic_channels_world_frame(self, scenario, psi, u, v, vx, vy):
        maps = feature_maps(scenario, state_at(6.0, 1.0, psi, u, v, -0.07), None, GRID)
        for ch, val in ((4, vx), (5, vy), (6, -0.07)):
            np.testing.assert_allclose(maps[ch], np.full((40, 40), val), atol=1e-7)

    def test_position_encodings(self, maps):
        enc = (np.arange(40) - 19.5) / 19.5
        # Channel 7 varies along columns (x), channel 8 along rows (y).
        np.testing.assert_allclose(maps[7], np.tile(enc, (40, 1)), atol=1e-7)
        np.testing.assert_allclose(maps[8], np.tile(enc[:, None], (1, 40)), atol=1e-7)
        assert maps[7][0, 0] == -1.0 and maps[7][0, -1] == 1.0
        assert maps[8][0, 0] == -1.0 and maps[8][-1, 0] == 1.0
        assert maps[7].min() == -1.0 and maps[7].max() == 1.0
        # Same everywhere: independent of the vessel's position.

    def test_position_encodings_do_not_depend_on_position(self, scenario, maps):
        other = feature_maps(scenario, state_at(10.0, -1.0, 1.0, 0.1), None, GRID)
        np.testing.assert_array_equal(other[7:], maps[7:])

    @pytest.mark.parametrize(
        "state",
        [
            [np.nan, 0, 0, 0, 0, 0],
            [1.0, 1.0, 0, np.inf, 0, 0],
            [1.0, 1.0, 0, 0, 0],
            [1.0, 1.0, 0, 0, 0, 0, 0],
            [[1.0, 1.0, 0, 0, 0, 0]],
        ],
    )
    def test_invalid_state_raises(self, scenario, state):
        with pytest.raises(ConfigurationError):
            feature_maps(scenario, np.array(state, dtype=float), None, GRID)


# ----------------------------------------------------------------------------- chain_cells
def cell_box(cell, centre, grid=GRID):
    h = grid.extent / 2
    x0 = centre[0] - h + cell[1] * grid.resolution
    y0 = centre[1] - h + cell[0] * grid.resolution
    return box(x0, y0, x0 + grid.resolution, y0 + grid.resolution)


def random_polyline(rng, centre, n_max=6, spread=3.0):
    n = int(rng.integers(2, n_max + 1))
    return np.asarray(centre) + rng.uniform(-spread, spread, size=(n, 2))


class TestChainCells:
    def test_empty_input(self):
        out = chain_cells(np.zeros((0, 2)), (0.0, 0.0), GRID)
        assert out.shape == (0, 2) and out.dtype == np.int64

    def test_single_point(self):
        out = chain_cells(np.array([[0.01, 0.01]]), (0.0, 0.0), GRID)
        np.testing.assert_array_equal(out, [[20, 20]])

    def test_start_off_grid_gives_empty_chain(self):
        pts = np.array([[-2.5, 0.05], [0.05, 0.05]])
        out = chain_cells(pts, (0.0, 0.0), GRID, stop_at_edge=True)
        assert out.shape == (0, 2)
        full = chain_cells(pts, (0.0, 0.0), GRID, stop_at_edge=False)
        assert len(full) > 0 and not GRID.on_grid(full[0])

    def test_stop_at_edge_stops_before_first_leaving(self):
        c = (0.0, 0.0)
        # East along row 20 out of the grid, north, then back west into it.
        pts = np.array([[0.05, 0.05], [3.0, 0.05], [3.0, 0.55], [0.05, 0.55]])
        out = chain_cells(pts, c, GRID, stop_at_edge=True)
        np.testing.assert_array_equal(out, np.stack([np.full(20, 20), np.arange(20, 40)], 1))
        full = chain_cells(pts, c, GRID, stop_at_edge=False)
        assert len(full) > len(out)
        np.testing.assert_array_equal(full[: len(out)], out)
        assert not GRID.on_grid(full[len(out)])
        np.testing.assert_array_equal(full[-1], [25, 20])  # back on the grid at the end

    def test_stop_at_edge_going_west_and_south(self):
        # The grid's lower edge is on the grid: from the centre cell (20, 20) westwards the
        # chain has 21 cells (columns 20..0), eastwards 20 (columns 20..39).
        c = (0.0, 0.0)
        west = chain_cells(np.array([[0.0, 0.05], [-3.0, 0.05]]), c, GRID)
        np.testing.assert_array_equal(west, np.stack([np.full(21, 20), np.arange(20, -1, -1)], 1))
        south = chain_cells(np.array([[0.05, 0.0], [0.05, -3.0]]), c, GRID)
        np.testing.assert_array_equal(south, np.stack([np.arange(20, -1, -1), np.full(21, 20)], 1))

    def test_exact_diagonal(self):
        # Along x = y through cell corners: a pure diagonal chain (k, k).
        pts = np.array([[-1.95, -1.95], [1.95, 1.95]])
        out = chain_cells(pts, (0.0, 0.0), GRID)
        np.testing.assert_array_equal(out, np.stack([np.arange(40), np.arange(40)], 1))

    def test_staircase(self):
        # In cell units from the grid's lower-left corner: y = (x + 0.5) / 2 from x = 0.5 to
        # 8.5. Crossings: columns at x = 1..8, rows at x = 1.5, 3.5, 5.5, 7.5 (never a corner).
        c = (0.0, 0.0)
        pts = np.array([[0.5, 0.5], [8.5, 4.5]]) * RES - 2.0
        expected = [
            (0, 0),
            (0, 1),
            (1, 1),
            (1, 2),
            (1, 3),
            (2, 3),
            (2, 4),
            (2, 5),
            (3, 5),
            (3, 6),
            (3, 7),
            (4, 7),
            (4, 8),
        ]
        out = chain_cells(pts, c, GRID)
        np.testing.assert_array_equal(out, expected)
        # Independent: the cells whose interior the line crosses (shapely), ordered along it.
        line = LineString(pts)
        crossed = [
            (i, j)
            for i in range(6)
            for j in range(10)
            if cell_box((i, j), c).buffer(-1e-9).intersects(line)
        ]
        assert sorted(crossed) == sorted(expected)

    @pytest.mark.parametrize("stop_at_edge", [True, False])
    def test_random_polylines_gap_free_and_no_duplicates(self, stop_at_edge):
        rng = np.random.default_rng(1234)
        c = (3.0, -1.0)
        for _ in range(60):
            pts = random_polyline(rng, c)
            pts[0] = np.asarray(c) + rng.uniform(-1.9, 1.9, 2)  # start on the grid
            out = chain_cells(pts, c, GRID, stop_at_edge=stop_at_edge)
            assert out.dtype == np.int64 and out.ndim == 2 and out.shape[1] == 2
            assert len(out) >= 1
            step = np.abs(np.diff(out, axis=0))
            assert np.all(step.max(axis=1) <= 1), "gap in the chain"
            assert np.all(step.max(axis=1) >= 1), "consecutive duplicate"
            np.testing.assert_array_equal(out[0], GRID.world_to_cell(pts[:1], c)[0])
            if stop_at_edge:
                assert GRID.on_grid(out).all()
            else:
                np.testing.assert_array_equal(out[-1], GRID.world_to_cell(pts[-1:], c)[0])

    def test_random_polylines_against_shapely(self):
        """Every chain cell touches the polyline, and every cell the polyline crosses for more
        than a quarter of a cell is in the chain (sampling is at a fifth of a cell)."""
        rng = np.random.default_rng(99)
        c = (0.0, 0.0)
        for _ in range(25):
            pts = random_polyline(rng, c, n_max=4, spread=1.9)
            line = LineString(pts)
            out = chain_cells(pts, c, GRID, stop_at_edge=False)
            got = {tuple(map(int, cell)) for cell in out}
            for cell in got:
                assert cell_box(cell, c).buffer(1e-9).intersects(line), cell
            lo = GRID.world_to_cell(pts.min(0)[None], c)[0]
            hi = GRID.world_to_cell(pts.max(0)[None], c)[0]
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    if cell_box((i, j), c).intersection(line).length > 0.25 * RES:
                        assert (i, j) in got, (i, j)

    def test_stop_at_edge_is_the_prefix_before_first_off_grid_cell(self):
        rng = np.random.default_rng(7)
        c = (0.0, 0.0)
        for _ in range(40):
            pts = random_polyline(rng, c, spread=3.5)
            full = chain_cells(pts, c, GRID, stop_at_edge=False)
            on = GRID.on_grid(full)
            n = len(full) if on.all() else int(np.argmin(on))
            stopped = chain_cells(pts, c, GRID, stop_at_edge=True)
            np.testing.assert_array_equal(stopped, full[:n].reshape(-1, 2))

    def test_repeated_points_merge(self):
        pts = np.array([[0.05, 0.05], [0.05, 0.05], [0.06, 0.06], [0.25, 0.05]])
        out = chain_cells(pts, (0.0, 0.0), GRID)
        np.testing.assert_array_equal(out, [[20, 20], [20, 21], [20, 22]])


# ------------------------------------------------------------------------ FeatureNormaliser
class TestFeatureNormaliser:
    def test_fit_apply_zero_mean_unit_std(self):
        rng = np.random.default_rng(0)
        means = rng.uniform(-5, 5, 9)
        stds = rng.uniform(0.1, 3.0, 9)
        x = means[None, :, None, None] + stds[None, :, None, None] * rng.standard_normal(
            (6, 9, 10, 10)
        )
        norm = FeatureNormaliser.fit(x)
        assert isinstance(norm.mean, tuple) and len(norm.mean) == 9
        assert all(type(m) is float for m in norm.mean + norm.std)
        np.testing.assert_allclose(norm.mean, x.mean(axis=(0, 2, 3)), rtol=1e-12)
        np.testing.assert_allclose(norm.std, x.std(axis=(0, 2, 3)), rtol=1e-12)
        y = norm.apply(x)
        assert y.dtype == np.float32 and y.shape == x.shape
        np.testing.assert_allclose(y.mean(axis=(0, 2, 3)), 0.0, atol=1e-5)
        np.testing.assert_allclose(y.std(axis=(0, 2, 3)), 1.0, atol=1e-5)
        # Independent: the affine map written out per channel.
        for ch in range(9):
            ref = (x[:, ch] - x[:, ch].mean()) / x[:, ch].std()
            np.testing.assert_allclose(y[:, ch], ref, atol=1e-4)

    def test_apply_to_a_single_stack(self):
        rng = np.random.default_rng(1)
        x = rng.standard_normal((4, 9, 5, 5))
        norm = FeatureNormaliser.fit(x)
        np.testing.assert_allclose(norm.apply(x[2]), norm.apply(x)[2], atol=1e-6)

    def test_constant_channel_gets_min_std(self):
        rng = np.random.default_rng(2)
        x = rng.standard_normal((3, 9, 6, 6))
        x[:, 6] = 0.3  # e.g. yaw rate always the same
        x[:, 2] = 1.0 + 1e-6 * rng.standard_normal((3, 6, 6))  # near-constant
        norm = FeatureNormaliser.fit(x)
        assert norm.std[6] == 1e-3 and norm.std[2] == 1e-3
        assert norm.mean[6] == pytest.approx(0.3)
        y = norm.apply(x)
        assert np.all(np.isfinite(y))
        np.testing.assert_allclose(y[:, 6], 0.0, atol=1e-4)
        assert np.abs(y[:, 2]).max() < 0.05  # spread 1e-6 over a floor of 1e-3
        loose = FeatureNormaliser.fit(x, min_std=0.5)
        assert loose.std[6] == 0.5


# ------------------------------------------------------------------------------ kinematic frames
class TestKinematicFrames:
    """encode_kinematics against the geometry: the unit vector to the target from the state."""

    @pytest.mark.parametrize(
        ("x", "y", "psi", "u", "v"),
        [(2.0, 2.0, 0.3, 0.4, 0.1), (8.0, 1.0, -2.0, 0.2, -0.15), (5.3, 2.5, 1.0, 0.3, 0.0)],
    )
    def test_goal_frame_is_along_and_left_of_the_target_direction(self, scenario, x, y, psi, u, v):
        from asv.features import encode_kinematics, goal_directions

        maps = feature_maps(scenario, state_at(x, y, psi, u, v, 0.05), None, GRID)[None]
        to_goal = np.array(TARGET_1) - (x, y)
        to_goal /= np.linalg.norm(to_goal)
        np.testing.assert_allclose(goal_directions(maps, GRID)[0], to_goal, atol=1e-3)
        vel = np.array([maps[0, 4, 0, 0], maps[0, 5, 0, 0]], dtype=float)
        out = encode_kinematics(maps, GRID, "goal")
        along = vel @ to_goal
        left = to_goal[0] * vel[1] - to_goal[1] * vel[0]
        np.testing.assert_allclose(out[0, 4], along, atol=1e-3)
        np.testing.assert_allclose(out[0, 5], left, atol=1e-3)
        np.testing.assert_array_equal(out[:, [0, 1, 2, 3, 6, 7, 8]], maps[:, [0, 1, 2, 3, 6, 7, 8]])

    def test_speed_frame_and_world_frame(self, scenario):
        from asv.features import encode_kinematics

        maps = feature_maps(scenario, state_at(2.0, 2.0, 0.5, 0.3, -0.4, 0.1), None, GRID)[None]
        out = encode_kinematics(maps, GRID, "speed")
        np.testing.assert_allclose(out[0, 4], 0.5, atol=1e-6)
        np.testing.assert_array_equal(out[0, 5], 0.0)
        np.testing.assert_array_equal(out[0, 6], maps[0, 6])
        assert encode_kinematics(maps, GRID, "world") is maps

    def test_unknown_frame(self):
        from asv.features import encode_kinematics

        with pytest.raises(ConfigurationError, match="world, goal, speed"):
            encode_kinematics(np.zeros((1, 9, 40, 40), np.float32), GRID, "body")
