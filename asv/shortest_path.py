"""The exact shortest path of the point vessel: a visibility graph in the planner's C-space.

The planner (:mod:`asv.planner`) treats the vessel as a point that must keep ``radius`` (the
footprint's circumscribed radius plus the safety margin) from every obstacle and from the
basin's outer edge. Its free space is therefore the basin box shrunk by ``radius`` minus the
obstacles grown by ``radius``. In a polygonal free space the shortest path between two points
is a polyline whose interior vertices are reflex corners of the free space, and each of its
edges lies in the free space: a visibility graph on those corners holds it, and Dijkstra's
algorithm (``scipy.sparse.csgraph``) finds it.

Round corners. Growing a polygon by ``radius`` rounds its convex corners into circular arcs,
which a visibility graph cannot hold exactly. :class:`FreeSpace` replaces each arc by a polygon:

* ``outer=True`` (the default): the arc's *circumscribed* polygon. Shapely places the buffer's
  vertices on a circle; a buffer distance of ``radius / cos(pi / (4 quad_segs))`` puts every
  chord at least ``radius`` from the corner, so the grown polygons contain the true grown
  obstacles and every path found is feasible for the planner (it is what the planner could
  follow). Straight faces move out by the same factor (0.5 % of ``radius`` for the default
  ``quad_segs=8``, under 4 mm for CyberShip II).
* ``outer=False``: the inscribed polygon (shapely's plain buffer), contained in the true grown
  obstacles, so its shortest path is never longer than the true one.

The true shortest length therefore lies between the two (:func:`length_bracket`), which is how
the error of the outer approximation is measured rather than assumed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Point, Polygon, box

from asv.errors import ConfigurationError, PlanningFailure

Point2 = tuple[float, float]

#: Tolerance (m) of the visibility test: an edge may graze the free space's boundary by this.
_GRAZE = 1e-9


@dataclass(frozen=True)
class ShortestPath:
    """A shortest collision-free polyline of the point vessel."""

    points: np.ndarray  # (P, 2) m, start first, goal last
    length: float  # m

    @property
    def bends(self) -> int:
        """Number of interior vertices: 0 for a straight segment."""
        return len(self.points) - 2


class FreeSpace:
    """Free configuration space of a point that keeps ``radius`` from obstacles and the basin edge.

    Parameters
    ----------
    obstacles : sequence of shapely Polygons
        Obstacles in the world frame, m.
    bounds : (xmin, ymin, xmax, ymax)
        The basin; outside it counts as obstacle, m.
    radius : float
        Clearance the point keeps, m (> 0).
    quad_segs : int
        Segments per quarter circle of the grown corners.
    outer : bool
        Circumscribed (feasible, slightly long) or inscribed (never too long) corner polygons;
        see the module docstring.
    """

    def __init__(
        self,
        obstacles: Sequence[Polygon],
        bounds: tuple[float, float, float, float],
        radius: float,
        quad_segs: int = 8,
        outer: bool = True,
    ) -> None:
        if not (math.isfinite(radius) and radius > 0):
            raise ConfigurationError(f"radius must be a positive number of metres, got {radius}")
        if quad_segs < 1:
            raise ConfigurationError(f"quad_segs must be >= 1, got {quad_segs}")
        self.radius = float(radius)
        grow = radius / math.cos(math.pi / (4 * quad_segs)) if outer else radius
        x0, y0, x1, y1 = bounds
        if x1 - x0 <= 2 * grow or y1 - y0 <= 2 * grow:
            raise PlanningFailure(
                f"the basin {bounds} is narrower than twice the clearance radius {grow:.3f} m"
            )
        basin = box(x0 + grow, y0 + grow, x1 - grow, y1 - grow)
        polys = np.asarray(list(obstacles), dtype=object)
        grown = (
            shapely.union_all(shapely.buffer(polys, grow, quad_segs=quad_segs))
            if len(polys)
            else Polygon()
        )
        free = shapely.difference(basin, grown)
        self.free = free
        # A hair wider for the visibility test, so that edges along the boundary and tangent
        # to a corner (where floating point may put them a rounding error outside) count.
        self._free_tol = free.buffer(_GRAZE, join_style="mitre")
        shapely.prepare(self._free_tol)
        self.corners = _reflex_corners(free)

    def contains(self, point: Point2) -> bool:
        """True when ``point`` (x, y) lies in the free space (boundary included)."""
        return bool(self._free_tol.covers(Point(point)))

    def _graph(self, points: np.ndarray) -> csr_matrix:
        """Visibility graph on ``points`` (N, 2): edge weights are lengths, m."""
        n = len(points)
        i, j = np.triu_indices(n, k=1)
        segs = shapely.linestrings(np.stack([points[i], points[j]], axis=1))
        visible = shapely.covers(self._free_tol, segs)
        i, j = i[visible], j[visible]
        w = np.hypot(*(points[i] - points[j]).T)
        # csgraph drops explicit zeros; a zero-length edge (coincident points) gets a hair.
        w = np.maximum(w, 1e-12)
        return csr_matrix((np.concatenate([w, w]), (np.r_[i, j], np.r_[j, i])), shape=(n, n))

    def lengths_from(self, start: Point2, goals: Iterable[Point2]) -> np.ndarray:
        """Shortest path lengths (m) from ``start`` to each goal; ``inf`` where unreachable.

        One Dijkstra run serves all goals. A start or goal outside the free space is
        unreachable (``inf``), not an error.
        """
        goals = [tuple(map(float, g)) for g in goals]
        if not self.contains(start):
            return np.full(len(goals), np.inf)
        points = np.array([start, *goals, *self.corners], dtype=float).reshape(-1, 2)
        dist = dijkstra(self._graph(points), indices=0)
        lengths = dist[1 : 1 + len(goals)]
        inside = np.array([self.contains(g) for g in goals], dtype=bool)
        return np.where(inside, lengths, np.inf)

    def path(self, start: Point2, goal: Point2) -> ShortestPath:
        """The shortest path from ``start`` to ``goal`` (x, y), m.

        Raises
        ------
        PlanningFailure
            ``start`` or ``goal`` lies inside a grown obstacle or outside the shrunk basin, or
            no path joins them.
        """
        for name, p in (("start", start), ("goal", goal)):
            if not self.contains(p):
                raise PlanningFailure(
                    f"{name} {tuple(map(float, p))} is within {self.radius:.3f} m of an "
                    "obstacle or the basin edge: no path can start or end there"
                )
        points = np.array([start, goal, *self.corners], dtype=float).reshape(-1, 2)
        dist, pred = dijkstra(self._graph(points), indices=0, return_predecessors=True)
        if not np.isfinite(dist[1]):
            raise PlanningFailure(
                f"no path from {tuple(map(float, start))} to {tuple(map(float, goal))}: "
                "the goal is cut off by obstacles grown by the clearance radius"
            )
        order = [1]
        while order[-1] != 0:
            order.append(int(pred[order[-1]]))
        return ShortestPath(points=points[order[::-1]], length=float(dist[1]))


def _reflex_corners(free) -> np.ndarray:
    """Vertices (K, 2) where the free space's boundary turns away from the free space.

    Only these can be interior vertices of a shortest path. Rings are oriented so that the
    free space lies to their left (exterior counter-clockwise, holes clockwise); a right turn
    there is a reflex corner.
    """
    corners = []
    for poly in getattr(free, "geoms", [free]):
        if poly.is_empty:
            continue
        poly = shapely.geometry.polygon.orient(poly, sign=1.0)
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)[:-1]
            prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
            a, b = c - prev, nxt - c
            cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            corners.append(c[cross < 0])
    return np.concatenate(corners) if corners else np.zeros((0, 2))


def shortest_path(
    obstacles: Sequence[Polygon],
    bounds: tuple[float, float, float, float],
    radius: float,
    start: Point2,
    goal: Point2,
    quad_segs: int = 8,
) -> ShortestPath:
    """Shortest path of a point keeping ``radius`` (m) from ``obstacles`` and the basin edge.

    The feasible (outer) approximation of :class:`FreeSpace`.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> p = shortest_path([], (0.0, 0.0, 10.0, 4.0), 0.5, (1.0, 2.0), (9.0, 2.0))
    >>> round(p.length, 9), p.bends
    (8.0, 0)
    """
    return FreeSpace(obstacles, bounds, radius, quad_segs).path(start, goal)


def length_bracket(
    obstacles: Sequence[Polygon],
    bounds: tuple[float, float, float, float],
    radius: float,
    start: Point2,
    goal: Point2,
    quad_segs: int = 8,
) -> tuple[float, float]:
    """(lower, upper) bounds (m) on the true shortest length with round grown corners.

    ``lower`` from the inscribed corner polygons, ``upper`` from the circumscribed ones (the
    length :func:`shortest_path` returns).
    """
    inner = FreeSpace(obstacles, bounds, radius, quad_segs, outer=False).path(start, goal)
    outer = FreeSpace(obstacles, bounds, radius, quad_segs, outer=True).path(start, goal)
    return inner.length, outer.length


def planner_free_space(scenario, planner=None, outer: bool = True) -> FreeSpace:
    """The free space of ``scenario`` as :mod:`asv.planner` sees it (same radius, same basin).

    Parameters
    ----------
    scenario : asv.harbour.Scenario
    planner : asv.planner.PlannerConfig, optional
        Its ``safety_margin`` is added to the footprint's circumscribed radius.
    """
    from asv.planner import PlannerConfig, footprint_radius  # noqa: PLC0415 (OMPL import)

    planner = planner or PlannerConfig()
    radius = footprint_radius(scenario.vessel_length, scenario.vessel_beam) + planner.safety_margin
    polygons = [o.polygon for o in scenario.obstacles]
    return FreeSpace(polygons, scenario.config.bounds, radius, outer=outer)
