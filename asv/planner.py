"""The expert's path planner: OMPL's RRT* for the vessel as a point in the plane.

The vessel is a point; obstacles are grown by the radius of the circle that circumscribes its
footprint plus a safety margin, so any heading is collision-free wherever the point is valid.
Edges are checked exactly, not by sampling at a fixed resolution (which cuts corners):
:class:`ClearanceField` holds the distance from every point of a fine lattice to the nearest
obstacle, and an edge is walked by *conservative advancement*. At a point p with clearance
d(p) (distance to the un-grown obstacles), every point within d(p) - r of p is at least r away
from the obstacles (distance is 1-Lipschitz), so the walk may jump ahead by d(p) - r. It
either reaches the end of the edge (the whole edge is valid) or finds a point closer than
r + ``min_step`` (invalid). The lattice lookup's error is at most half a cell diagonal, which is
added to r, so the test never accepts an edge that comes closer than r to an obstacle.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from asv.errors import ConfigurationError, PlanningFailure
from asv.harbour import STATIC_KINDS, VESSEL_KINDS, HarbourConfig, Scenario, static_structure

ou.setLogLevel(ou.LOG_WARN)  # OMPL's default level prints DEBUG lines from C++


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the RRT* expert planner."""

    iterations: int = 10_000  # RRT* iterations, exactly (the paper's figure)
    safety_margin: float = 0.12  # m added to the footprint's circumscribed radius
    field_resolution: float = 0.05  # m, lattice of the clearance field
    min_step: float = 0.01  # m, smallest advancement when walking an edge
    approach_distance: float = 1.3  # m, pre-docking point this far out from the bay entrance
    goal_bias: float = 0.05  # RRT* goal sampling probability (OMPL default)
    range: float = 0.0  # m, RRT* extension length; 0 lets OMPL choose (20 % of the extent)
    # m kept from moored, alongside and anchored vessels on top of the safety margin (the
    # harbour rules' clearance: asv.expert_rules); 0 treats them as any other obstacle.
    vessel_margin: float = 0.0

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ConfigurationError(f"iterations must be >= 1, got {self.iterations}")
        for name in ("safety_margin", "field_resolution", "min_step", "approach_distance"):
            if getattr(self, name) <= 0:
                raise ConfigurationError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.vessel_margin < 50:
            raise ConfigurationError(
                f"vessel_margin must be in [0, 50) m, got {self.vessel_margin}"
            )


@dataclass(frozen=True)
class PlannedPath:
    """A collision-free path of the point vessel from the spawn to the docking target.

    ``points[-2]`` is the pre-docking point on the bay axis and the last edge runs along the
    axis into the bay, so the final approach is straight and aligned with the bay.
    """

    points: np.ndarray  # (P, 2) m, spawn first, docking target last
    rrt_cost: float  # objective cost of the RRT* part (spawn to pre-docking); length in m
    clearance_radius: float  # m, every edge keeps at least this distance to obstacles
    iterations: int  # RRT* iterations run

    @property
    def length(self) -> float:
        """Total length of the polyline, m."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))


def _segment_distances(xx: np.ndarray, yy: np.ndarray, polygon) -> np.ndarray:
    """Distance (m) from points to the boundary of ``polygon``: min over its edges."""
    coords = np.asarray(polygon.exterior.coords)
    best = np.full(xx.shape, np.inf)
    for (ax, ay), (bx, by) in zip(coords[:-1], coords[1:], strict=True):
        ex, ey = bx - ax, by - ay
        f = np.clip(((xx - ax) * ex + (yy - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        np.minimum(best, np.hypot(xx - (ax + f * ex), yy - (ay + f * ey)), out=best)
    return best


def _distance_to_polygons(xx: np.ndarray, yy: np.ndarray, polygons) -> np.ndarray:
    """Exact distance (m) from points to the nearest of ``polygons``; 0 inside one."""
    dist = np.full(xx.shape, np.inf)
    for poly in polygons:
        d = _segment_distances(xx, yy, poly)
        d[shapely.contains_xy(poly, xx, yy)] = 0.0
        np.minimum(dist, d, out=dist)
    return dist


@functools.lru_cache(maxsize=8)
def _static_field(config: HarbourConfig, resolution: float):
    """Lattice and distance to the structure every scenario shares (piers, walls, basin edge).

    Cached per configuration: only the moored vessels and clutter differ between scenarios.
    """
    x0, y0, x1, y1 = config.bounds
    xs = np.arange(x0, x1 + 0.5 * resolution, resolution)
    ys = np.arange(y0, y1 + 0.5 * resolution, resolution)
    xx, yy = np.meshgrid(xs, ys)
    polygons = [o.polygon for o in static_structure(config)]
    dist = _distance_to_polygons(xx, yy, polygons)
    # The basin's outer edge: everything beyond it counts as obstacle.
    np.minimum(dist, np.minimum.reduce([xx - x0, x1 - xx, yy - y0, y1 - yy]), out=dist)
    for arr in (xx, yy, dist):
        arr.setflags(write=False)
    return xx, yy, dist


class ClearanceField:
    """Distance (m) to the nearest obstacle, on a lattice over the basin.

    Distances are exact at the lattice points (point-to-edge distances in numpy, 0 inside an
    obstacle); the shared structure is computed once per harbour configuration.

    Parameters
    ----------
    scenario : Scenario
        Obstacles; points outside the basin's bounds count as inside an obstacle.
    resolution : float
        Lattice spacing, m.
    vessel_margin : float
        m subtracted from the distance to vessels (:data:`~asv.harbour.VESSEL_KINDS`): a
        checker then keeps that much more water from them. The field stays 1-Lipschitz.
    """

    def __init__(self, scenario: Scenario, resolution: float, vessel_margin: float = 0.0) -> None:
        x0, y0, _, _ = scenario.config.bounds
        self.x0, self.y0, self.resolution = x0, y0, resolution
        xx, yy, static = _static_field(scenario.config, float(resolution))
        # Everything but the shared structure: moored vessels and any clutter in the water.
        extra = [o for o in scenario.obstacles if o.kind not in STATIC_KINDS]
        vessels = [o.polygon for o in extra if o.kind in VESSEL_KINDS]
        others = [o.polygon for o in extra if o.kind not in VESSEL_KINDS]
        self.values = np.minimum(static, _distance_to_polygons(xx, yy, others))
        if vessels:
            near = _distance_to_polygons(xx, yy, vessels) - vessel_margin
            np.minimum(self.values, np.maximum(near, 0.0), out=self.values)
        # Nested lists: scalar indexing of a list is several times faster than numpy's here,
        # and this lookup runs ~10^5 times per plan.
        self._rows = self.values.tolist()
        self._n_rows, self._n_cols = self.values.shape
        self.lookup_error = resolution * math.sqrt(0.5)  # half a cell diagonal

    def lattice_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The lattice points' coordinates ``(xx, yy)``, each (H, W), m (``values``' grid)."""
        n_rows, n_cols = self.values.shape
        return np.meshgrid(
            self.x0 + np.arange(n_cols) * self.resolution,
            self.y0 + np.arange(n_rows) * self.resolution,
        )

    def __call__(self, x: float, y: float) -> float:
        """Clearance at (x, y) from the nearest lattice point; 0 outside the lattice."""
        i = int((y - self.y0) / self.resolution + 0.5)
        j = int((x - self.x0) / self.resolution + 0.5)
        if i < 0 or j < 0 or i >= self._n_rows or j >= self._n_cols:
            return 0.0
        return self._rows[i][j]


class EdgeChecker:
    """Exact edge and point validity for a point that must keep ``radius`` from obstacles."""

    def __init__(self, field: ClearanceField, radius: float, min_step: float) -> None:
        self.field = field
        self.radius = radius
        self.required = radius + field.lookup_error
        self.min_step = min_step

    def point_valid(self, x: float, y: float) -> bool:
        return self.field(x, y) - self.required >= self.min_step

    def edge_valid(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """Walk the edge by conservative advancement (see the module docstring)."""
        # The field lookup is inlined: this loop is the planner's hot path.
        fld = self.field
        rows, n_rows, n_cols = fld._rows, fld._n_rows, fld._n_cols
        x0, y0, inv_res = fld.x0, fld.y0, 1.0 / fld.resolution
        required, min_step = self.required, self.min_step
        length = math.hypot(bx - ax, by - ay)
        s = 0.0
        while True:
            f = s / length if length > 0 else 0.0
            i = int((ay + (by - ay) * f - y0) * inv_res + 0.5)
            j = int((ax + (bx - ax) * f - x0) * inv_res + 0.5)
            if i < 0 or j < 0 or i >= n_rows or j >= n_cols:
                return False
            free = rows[i][j] - required
            if free < min_step:
                return False
            if s >= length:
                return True
            s = s + free if s + free < length else length

    def polyline_valid(self, points: np.ndarray) -> bool:
        return all(
            self.edge_valid(*points[k], *points[k + 1]) for k in range(len(points) - 1)
        ) and self.point_valid(*points[0])


class _OmplEdgeValidator(ob.MotionValidator):
    """OMPL motion validator that delegates to :class:`EdgeChecker`."""

    def __init__(self, si: ob.SpaceInformation, checker: EdgeChecker) -> None:
        super().__init__(si)
        self._checker = checker

    def checkMotion(self, s1, s2, *args) -> bool:  # noqa: N802 (OMPL's name)
        # States are indexed, never iterated: iterating an OMPL state segfaults.
        return bool(self._checker.edge_valid(s1[0], s1[1], s2[0], s2[1]))


def footprint_radius(length: float, beam: float) -> float:
    """Radius of the circle about the hull centre that holds the whole footprint, m."""
    return math.hypot(0.5 * length, 0.5 * beam)


def pre_docking_point(scenario: Scenario, approach_distance: float) -> tuple[float, float]:
    """Point on the goal bay's axis, ``approach_distance`` out into the waterway."""
    side = 1.0 if scenario.target[1] > 0 else -1.0
    entrance_y = side * scenario.config.waterway_width / 2
    return scenario.target[0], entrance_y - side * approach_distance


def _seed_ompl(seed: int) -> None:
    # OMPL's seed generator warns (at ERROR level) when reseeded after the first planner, but
    # it does reseed: every RNG created afterwards draws from the new seed, and a plan builds
    # all its objects anew, so the same seed gives the same path in any process.
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) % (2**31 - 2) + 1)  # OMPL ignores seed 0
    ou.setLogLevel(ou.LOG_WARN)


def make_edge_checker(scenario: Scenario, config: PlannerConfig) -> EdgeChecker:
    """The exact edge checker for the point vessel in ``scenario`` (obstacles grown by the
    footprint's circumscribed radius plus the safety margin)."""
    radius = footprint_radius(scenario.vessel_length, scenario.vessel_beam) + config.safety_margin
    field = ClearanceField(scenario, config.field_resolution, config.vessel_margin)
    return EdgeChecker(field, radius, config.min_step)


#: Builds RRT*'s optimisation objective for a space: ``(SpaceInformation) -> objective``.
ObjectiveFactory = Callable[[ob.SpaceInformation], ob.OptimizationObjective]


def plan_path(
    scenario: Scenario,
    config: PlannerConfig | None = None,
    checker: EdgeChecker | None = None,
    objective: ObjectiveFactory | None = None,
) -> PlannedPath:
    """Plan from the spawn to the docking target with RRT* (exactly ``config.iterations``).

    The RRT* part runs from the spawn position to the pre-docking point with a path-length
    objective (or the one ``objective`` builds: :mod:`asv.expert_rules` adds the harbour
    rules' costs); a straight, axis-aligned final approach to the docking target is appended.
    ``rrt_cost`` is then that objective's cost of the path.

    ``checker`` may be passed in to reuse a clearance field already built for ``scenario``.

    Raises
    ------
    PlanningFailure
        The spawn or the final approach is invalid for the grown obstacles, or RRT* found no
        exact solution in the given iterations.
    """
    config = config or PlannerConfig()
    checker = checker or make_edge_checker(scenario, config)
    start = scenario.spawn[:2]
    approach = pre_docking_point(scenario, config.approach_distance)
    target = scenario.target[:2]
    if not checker.point_valid(*start):
        raise PlanningFailure(f"seed {scenario.seed}: spawn {start} is too close to an obstacle")
    if not checker.edge_valid(*approach, *target):
        raise PlanningFailure(f"seed {scenario.seed}: final approach into bay is blocked")

    _seed_ompl(scenario.seed)
    space = ob.RealVectorStateSpace(2)
    x0, y0, x1, y1 = scenario.config.bounds
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, x0)
    bounds.setHigh(0, x1)
    bounds.setLow(1, y0)
    bounds.setHigh(1, y1)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda s: bool(checker.point_valid(s[0], s[1])))
    validator = _OmplEdgeValidator(si, checker)
    si.setMotionValidator(validator)
    si.setup()
    s_start, s_goal = space.allocState(), space.allocState()
    s_start[0], s_start[1] = start
    s_goal[0], s_goal[1] = approach
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(s_start, s_goal, 1e-6)
    objective_of_space = objective or ob.PathLengthOptimizationObjective
    pdef.setOptimizationObjective(objective_of_space(si))
    planner = og.RRTstar(si)
    planner.setGoalBias(config.goal_bias)
    if config.range > 0:
        planner.setRange(config.range)
    planner.setProblemDefinition(pdef)
    planner.setup()
    done = ob.PlannerTerminationCondition(lambda: planner.numIterations() >= config.iterations)
    planner.solve(done)
    iterations = planner.numIterations()
    if not pdef.hasExactSolution():
        raise PlanningFailure(
            f"seed {scenario.seed}: RRT* found no path in {iterations} iterations"
        )
    path = pdef.getSolutionPath()
    points = [(path.getState(k)[0], path.getState(k)[1]) for k in range(path.getStateCount())]
    rrt_cost = float(path.cost(pdef.getOptimizationObjective()).value())
    points = np.array(points + [target], dtype=float)
    return PlannedPath(
        points=points,
        rrt_cost=rrt_cost,
        clearance_radius=checker.radius,
        iterations=int(iterations),
    )
