"""The shortest free-water distance to the docking target, and a waypoint on that path.

Why: a cost that pulls the vessel straight at the target (``goal_pose``'s distance) has a local
minimum wherever a pier or a moored hull stands between the two: in the bay next to the goal the
straight pull points into the pier, the collision constraint holds the vessel, and it sits still
(``mpc-handcrafted`` stopped 2.43 m from the target, bow in, in the free bay beside the goal, for
the rest of the episode). The distance along the shortest path through free water has no such
point: every free position but the target has a neighbour closer to the target along it.

:class:`GeodesicMap` computes that distance once per scenario (Dijkstra on an 8-connected
lattice of the basin, :func:`scipy.sparse.csgraph.dijkstra`, from the target), over the cells
whose clearance (:class:`asv.planner.ClearanceField`) is at least ``inflate``, and keeps the
shortest-path tree. :meth:`GeodesicMap.waypoint` walks that tree from the vessel's position and
returns the farthest point within ``lookahead`` (path length) whose straight chord from the
vessel stays in free water; the ``cost_to_go`` term (:mod:`mpc.costs`) pulls towards it. At
rest anywhere but at the target that waypoint is a different point in free water in a
direction the vessel can move, so the pull never vanishes and never points into an obstacle.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.planner import ClearanceField

__all__ = ["GeodesicMap"]

# 8-connected moves (row, column) and their lengths in cells; each undirected edge once.
_MOVES = ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0)))


class GeodesicMap:
    """Shortest-path distance (m) to a scenario's target through free water.

    Parameters
    ----------
    scenario : asv.harbour.Scenario
        Obstacles, basin and target.
    resolution : float
        Lattice spacing, m (> 0).
    inflate : float
        Clearance the path keeps where it can, m (> 0). The ``cost_to_go`` term passes the
        hull's circumscribed radius, so that the vessel can turn at any heading on the path.
    min_clearance : float
        Least clearance of a free cell, m (> 0, at most ``inflate``): about the half beam plus a
        margin, the narrowest water the vessel fits through lengthwise.
    tight_cost : float
        Factor (>= 1) on the length of a move through a cell with less than ``inflate``
        clearance. Such cells get the vessel out of a tight spot (between a pier and a moored
        hull, where no cell with ``inflate`` is near), but the path takes no narrow gap to
        save length: a gap of length L is worth it only when it saves ``tight_cost`` x L.
    cell_factor : ndarray (H, W), optional
        Factor (>= 1) on the length of a move, per lattice cell (a move takes the larger of
        its two cells'), on the lattice of :class:`asv.planner.ClearanceField`: the harbour
        rules' route (``cost_to_go`` with ``rules = true``) makes the wrong half of the
        waterway and the water near vessels cost more. None: 1 everywhere.

    Attributes
    ----------
    distance : ndarray (H, W)
        Weighted path length from each lattice point to the target, m (plain path length where
        the path keeps ``inflate``); inf where not free or not connected to the target.
    """

    def __init__(
        self,
        scenario: Scenario,
        resolution: float = 0.1,
        inflate: float = 0.3,
        min_clearance: float = 0.3,
        tight_cost: float = 10.0,
        cell_factor: np.ndarray | None = None,
    ) -> None:
        for name, value in (
            ("resolution", resolution),
            ("inflate", inflate),
            ("min_clearance", min_clearance),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"GeodesicMap {name} must be > 0 m, got {value!r}")
        if min_clearance > inflate:
            raise ConfigurationError(
                f"GeodesicMap min_clearance {min_clearance} m must not exceed inflate {inflate} m"
            )
        if not (math.isfinite(tight_cost) and tight_cost >= 1.0):
            raise ConfigurationError(f"GeodesicMap tight_cost must be >= 1, got {tight_cost!r}")
        self.scenario = scenario
        self.resolution = float(resolution)
        self.inflate = float(inflate)
        self.min_clearance = float(min_clearance)
        field = ClearanceField(scenario, self.resolution)
        self.x0, self.y0 = field.x0, field.y0
        self.clearance = field.values
        n_rows, n_cols = self.clearance.shape
        tx, ty = scenario.target[0], scenario.target[1]
        self.target = np.array([tx, ty], dtype=float)
        target_cell = self._cell(tx, ty)
        free = self.clearance >= self.min_clearance
        free[target_cell] = True  # the bay centre: always free in a real scenario
        self.free = free
        tight = self.clearance < self.inflate
        tight[target_cell] = False
        if cell_factor is None:
            cell_factor = np.ones((n_rows, n_cols))
        cell_factor = np.asarray(cell_factor, dtype=float)
        if cell_factor.shape != (n_rows, n_cols) or not np.all(cell_factor >= 1.0):
            raise ConfigurationError(
                f"GeodesicMap cell_factor must be {n_rows} x {n_cols} factors >= 1 (the "
                f"lattice's), got shape {cell_factor.shape}"
            )
        index = np.arange(n_rows * n_cols).reshape(n_rows, n_cols)
        rows, cols, lengths = [], [], []
        for di, dj, length in _MOVES:
            a = (slice(0, n_rows - di), slice(max(0, -dj), n_cols - max(0, dj)))
            b = (slice(di, n_rows), slice(max(0, dj), n_cols - max(0, -dj)))
            ok = free[a] & free[b]
            if di and dj:  # no corner cutting: both cells beside a diagonal move free too
                ok &= free[a[0], b[1]] & free[b[0], a[1]]
            rows.append(index[a][ok])
            cols.append(index[b][ok])
            factor = np.where((tight[a] | tight[b])[ok], tight_cost, 1.0)
            factor = factor * np.maximum(cell_factor[a], cell_factor[b])[ok]
            lengths.append(factor * length * self.resolution)
        n = n_rows * n_cols
        graph = coo_matrix(
            (np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()
        dist, pred = dijkstra(
            graph, directed=False, indices=int(index[target_cell]), return_predecessors=True
        )
        self.distance = dist.reshape(n_rows, n_cols)
        self._pred = pred
        self._n_cols = n_cols
        self._target_index = int(index[target_cell])

    # -------------------------------------------------------------------------- lattice
    def _cell(self, x: float, y: float) -> tuple[int, int]:
        n_rows, n_cols = self.clearance.shape
        i = int(round((y - self.y0) / self.resolution))
        j = int(round((x - self.x0) / self.resolution))
        return min(max(i, 0), n_rows - 1), min(max(j, 0), n_cols - 1)

    def _point(self, index: int) -> np.ndarray:
        i, j = divmod(index, self._n_cols)
        return np.array([self.x0 + j * self.resolution, self.y0 + i * self.resolution])

    def _clearance_at(self, x: float, y: float) -> float:
        return float(self.clearance[self._cell(x, y)])

    def _start(self, x: float, y: float) -> int | None:
        """The lattice point the path starts from: the vessel's own, or, when that is not
        connected (too close to an obstacle), the connected one within 1 m that minimises
        straight distance plus path length."""
        i, j = self._cell(x, y)
        if math.isfinite(self.distance[i, j]):
            return i * self._n_cols + j
        r = int(math.ceil(1.0 / self.resolution))
        n_rows, n_cols = self.distance.shape
        i0, i1, j0, j1 = (
            max(0, i - r),
            min(n_rows, i + r + 1),
            max(0, j - r),
            min(n_cols, j + r + 1),
        )
        block = self.distance[i0:i1, j0:j1]
        ii, jj = np.mgrid[i0:i1, j0:j1]
        px, py = self.x0 + jj * self.resolution, self.y0 + ii * self.resolution
        total = block + np.hypot(px - x, py - y)
        if not np.isfinite(total).any():
            return None
        k = np.unravel_index(int(np.argmin(total)), total.shape)
        return int(ii[k]) * self._n_cols + int(jj[k])

    def _chord_free(self, a: np.ndarray, b: np.ndarray, floor: float) -> bool:
        """Every point of the segment a-b (sampled at half a cell) keeps ``floor`` clearance."""
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / (0.5 * self.resolution))) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        pts = a + s * (b - a)
        n_rows, n_cols = self.clearance.shape
        i = np.clip(np.rint((pts[:, 1] - self.y0) / self.resolution).astype(int), 0, n_rows - 1)
        j = np.clip(np.rint((pts[:, 0] - self.x0) / self.resolution).astype(int), 0, n_cols - 1)
        return bool(np.all(self.clearance[i, j] >= floor))

    # ------------------------------------------------------------------------------ use
    def distance_at(self, x: float, y: float) -> float:
        """Path length (m) from the lattice point nearest (x, y); inf if not connected."""
        return float(self.distance[self._cell(x, y)])

    def path(self, x: float, y: float) -> np.ndarray:
        """The lattice path (P, 2), m, from the point nearest (x, y) to the target; the target
        alone when (x, y) is not connected (see :meth:`waypoint`)."""
        start = self._start(x, y)
        points = []
        node = start
        while node is not None and node != self._target_index and node >= 0:
            points.append(self._point(node))
            node = int(self._pred[node])
        points.append(self.target)
        return np.array(points, dtype=float)

    def waypoint(self, x: float, y: float, lookahead: float) -> np.ndarray:
        """The point (2,) the vessel at (x, y) should head for, m.

        The farthest point on the shortest path to the target within ``lookahead`` m of path
        length whose straight chord from (x, y) keeps the clearance the vessel has (at most
        ``inflate``); the target itself once it is that near. A position from which no
        connected point lies within 1 m gives the target (the straight pull, as before).
        """
        p = np.array([x, y], dtype=float)
        if not np.all(np.isfinite(p)):
            return self.target.copy()
        start = self._start(x, y)
        if start is None or start == self._target_index:
            return self.target.copy()
        floor = min(self.inflate, self._clearance_at(x, y)) - 0.5 * self.resolution
        # The path ahead within the lookahead, then the farthest point of it in plain sight.
        node, travelled, last = start, 0.0, self._point(start)
        ahead = [last]
        while node != self._target_index:
            node = int(self._pred[node])
            point = self.target if node == self._target_index else self._point(node)
            travelled += float(np.hypot(*(point - last)))
            if travelled > lookahead:
                break
            ahead.append(point)
            last = point
        for point in reversed(ahead):
            if self._chord_free(p, point, floor):
                return np.array(point, dtype=float)
        return np.array(ahead[0], dtype=float)
