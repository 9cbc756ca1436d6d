"""The oracle: a full-horizon minimum-time docking trajectory, then tracked in the simulator.

The oracle is the benchmark's physical reference point: what the vessel could do with complete
knowledge of the harbour (and of a constant current, when there is one) and the whole future,
limited only by its dynamics and thrust. It is a controller like any other: ``reset`` solves one
optimal control problem (OCP) from the spawn to the docking pose, ``act`` tracks the solution
with the expert's PD tracker (:class:`asv.expert.PDTracker`), so its time to dock is measured by
the same simulator, plant and docked predicate as every other row.

Formulation (what is optimised)
-------------------------------
State x = [x, y, psi, u, v, r] and force tau = [X, Y, N] as in :mod:`asv.vessel`, whose
:meth:`~asv.vessel.VesselModel.xdot_expr` is the only definition of the dynamics used here.

    minimise    sum_i T_i + w  sum_k h_k |tau_k / tau_max|^2
    subject to  x_{k+1} = RK4(x_k, tau_k, h_k)            (multiple shooting, ``substeps`` RK4
                                                            steps per interval, current known)
                x_0 = [spawn, spawn_velocity],  x_N = [target, 0, 0, 0]  (at rest at the end)
                |tau_k| <= thrust_fraction * tau_max      (elementwise)
                every hull vertex at node k inside the corridor region of node k's phase(s)
                T_i >= 0

The corridor (:func:`corridor`) follows the **exact shortest path** of the planner's point
vessel (:mod:`asv.shortest_path`) from the spawn to the pre-docking point, then the final
approach into the goal bay. Each path segment is one phase of free duration T_i and one convex
region: the **waterway** box (between the quay faces and the end walls; piers, walls and moored
vessels lie outside it) for the waterway segments, the goal bay's **column** box (its x range,
from the far side of the waterway to the back wall; the goal bay is free) for the final
approach, each cut by one half-plane per piece of clutter that overlaps the box. The half-plane
touches the obstacle's convex hull where the hull is nearest to the segment and is
perpendicular to that shortest link, so it separates the two and leaves the vessel all the
room the obstacle allows along that segment (:func:`separating_half_plane`), ``margin`` inside.
The segment keeps the planner's radius (circumscribed radius plus safety margin) from every
obstacle, so the vessel centred on it at any heading lies in its region: the shortest path is
a feasible route, and consecutive regions share the path vertex between them. A node between
two phases lies in both regions. The hull is the convex footprint of
:func:`asv.harbour.hull_polygon`, so its vertices inside a convex region put the whole hull
inside. The vessel may not nose into other free bays, a small restriction. A straight path
with no clutter in the boxes (the paper family) gives exactly the former two-box OCP. The
heading's final value is the target's, with the winding (multiple of 2 pi) the warm start ends
with.

Waterway segments share ``nodes[0]`` intervals in proportion to their lengths (at least
:data:`MIN_PHASE_NODES` each), the final approach has ``nodes[1]``; one NLP is built per phase
layout and number of half-planes (cached).

The OCP is non-convex: IPOPT finds a local optimum near its warm start, the expert's time
parameterisation (:func:`asv.reference.build_reference`) of the corridor's own path,
interpolated onto the nodes. Phases split where it passes the path's bends, and into the
column where its hull last lies in both boxes (as before the corridor followed the shortest
path, so that straight corridors keep their optimum). The oracle is therefore the best time
near the shortest route, not a proven global bound; a controller can in principle beat it
(ratio below 1).

Tracking (``thrust_fraction``): a minimum-time trajectory rides the force limits, which would
leave the tracker no authority to correct errors; the OCP uses 90 % of each limit by default and
the tracker has the rest. The OCP's own duration is reported next to the tracked time to dock.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from shapely.geometry import LineString, Polygon, box
from shapely.ops import nearest_points

from asv.controllers import register
from asv.errors import ConfigurationError, OracleFailure, PlanningFailure
from asv.expert import PDTracker, design_pd_gains
from asv.harbour import Scenario, hull_polygon
from asv.planner import PlannerConfig, make_edge_checker, pre_docking_point
from asv.reference import Reference, ReferenceConfig, build_reference
from asv.shortest_path import planner_free_space
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams, angle_near
from mpc.constraints import body_points_expr

Box = tuple[float, float, float, float]  # (xmin, ymin, xmax, ymax), m

#: Shooting intervals at least per waterway segment of a bending corridor. A constant, not an
#: :class:`OracleConfig` field: the configuration is part of the benchmark's result settings,
#: and paper results (whose corridors never bend) should keep resuming.
MIN_PHASE_NODES = 10


@dataclass(frozen=True)
class OracleConfig:
    """Transcription and solver settings of the oracle OCP."""

    nodes: tuple[int, int] = (60, 40)  # shooting intervals in the waterway and bay-column phases
    substeps: int = 2  # RK4 steps per shooting interval
    thrust_fraction: float = 0.9  # share of each force limit the OCP may use (rest: feedback)
    effort_weight: float = 0.01  # s per (force / tau_max)^2 s: small, so time dominates
    margin: float = 0.05  # m, hull vertices stay this far inside the corridor boxes
    speed_bound: tuple[float, float, float] = (1.0, 1.0, 1.0)  # |u|, |v| m/s, |r| rad/s (loose)
    max_duration: float = 300.0  # s, upper bound of each phase duration
    max_iter: int = 3000  # IPOPT iterations
    tol: float = 1e-6  # IPOPT tolerance
    reference_dt: float = 0.05  # s, sampling of the tracked reference

    def __post_init__(self) -> None:
        if len(self.nodes) != 2 or min(self.nodes) < 2:
            raise ConfigurationError(f"nodes needs two counts >= 2, got {self.nodes}")
        if self.substeps < 1 or self.max_iter < 1:
            raise ConfigurationError("substeps and max_iter must be >= 1")
        if not 0 < self.thrust_fraction <= 1:
            raise ConfigurationError(
                f"thrust_fraction must be in (0, 1], got {self.thrust_fraction}"
            )
        for name in ("effort_weight", "margin"):
            if getattr(self, name) < 0:
                raise ConfigurationError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("max_duration", "tol", "reference_dt"):
            if getattr(self, name) <= 0:
                raise ConfigurationError(f"{name} must be positive, got {getattr(self, name)}")
        if len(self.speed_bound) != 3 or min(self.speed_bound) <= 0:
            raise ConfigurationError(f"speed_bound needs 3 positive values, got {self.speed_bound}")


@dataclass(frozen=True)
class OcpSolution:
    """The oracle OCP's optimum on its nodes."""

    t: np.ndarray  # (N+1,) s, node times
    x: np.ndarray  # (N+1, 6) states [x, y, psi (unwrapped), u, v, r]
    tau: np.ndarray  # (N, 3) force held over each interval, N and N m
    phase_durations: tuple[float, ...]  # s, one per corridor segment (the last: the bay column)
    status: str  # IPOPT's return status
    iterations: int
    solve_seconds: float  # wall time of the IPOPT call
    objective: float = math.nan  # IPOPT objective value

    @property
    def duration(self) -> float:
        """Time from the spawn to the docking pose, s."""
        return float(self.t[-1])


@dataclass(frozen=True)
class Region:
    """A convex region of the corridor: a box cut by half-planes ``normals @ p <= offsets``.

    Every hull vertex of a node in this region's phase must lie in it.
    """

    box: Box  # (xmin, ymin, xmax, ymax), m
    normals: np.ndarray  # (H, 2) unit outward normals of the half-planes
    offsets: np.ndarray  # (H,) m

    def polygon(self) -> Polygon:
        """The region as a shapely polygon (empty when the constraints leave nothing)."""
        region = box(*self.box)
        x0, y0, x1, y1 = self.box
        far = 2.0 * (x1 - x0 + y1 - y0) + 1.0
        centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        for n, b in zip(self.normals, self.offsets, strict=True):
            # The half-plane as a big rectangle with one edge on the line n . p = b, about the
            # box centre's projection onto the line, wide and deep enough to hold the box.
            foot = centre - (n @ centre - b) * n
            tangent = np.array([-n[1], n[0]])
            depth = far + abs(n @ centre - b)
            corners = [foot + far * tangent, foot - far * tangent]
            corners += [corners[1] - depth * n, corners[0] - depth * n]
            region = region.intersection(Polygon(corners))
        return region

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(K,) bool: which of ``points`` (K, 2) lie in the region (within ``tol`` m)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        x0, y0, x1, y1 = self.box
        inside = (p[:, 0] >= x0 - tol) & (p[:, 0] <= x1 + tol)
        inside &= (p[:, 1] >= y0 - tol) & (p[:, 1] <= y1 + tol)
        if len(self.offsets):
            inside &= np.all(p @ self.normals.T <= self.offsets + tol, axis=1)
        return inside


@dataclass(frozen=True)
class Corridor:
    """The oracle's corridor: the exact shortest path and one convex region per segment."""

    path: np.ndarray  # (S+1, 2) m: spawn, bends, pre-docking point, docking target
    regions: tuple[Region, ...]  # (S,): segment i's phase keeps its hull in regions[i]


def harbour_boxes(scenario: Scenario, margin: float = 0.0) -> tuple[Box, Box]:
    """The waterway box and the goal bay's column box, each shrunk by ``margin`` (m).

    Returns
    -------
    waterway, column : (xmin, ymin, xmax, ymax)
        Waterway: between the end walls in x and the quay faces in y. Column: the goal bay's x
        range, from the far quay face of the waterway to the back wall of the goal bay. Piers,
        walls and moored vessels lie outside both; clutter may lie inside.
    """
    cfg = scenario.config
    x_lo, _, x_hi, _ = cfg.bounds
    half = cfg.waterway_width / 2
    waterway = (x_lo + cfg.wall_thickness, -half, x_hi - cfg.wall_thickness, half)
    bx0, by0, bx1, by1 = scenario.goal_polygon.bounds
    column = (bx0, min(by0, -half), bx1, max(by1, half))
    shrink = lambda b: (b[0] + margin, b[1] + margin, b[2] - margin, b[3] - margin)  # noqa: E731
    return shrink(waterway), shrink(column)


def separating_half_plane(
    segment: np.ndarray, obstacle: Polygon, margin: float = 0.0
) -> tuple[np.ndarray, float]:
    """The half-plane ``n @ p <= b`` on the segment's side of the obstacle's convex hull.

    Its line touches the hull at the hull's point nearest to the segment and is perpendicular
    to the shortest link between them (for two convex sets that line separates them), moved
    ``margin`` (m) towards the segment: the most room the obstacle leaves along the segment.
    Not :func:`mpc.constraints.separating_halfplanes`, which answers another question: a
    plane per point (a disc centre of the NMPC's reference) against an oriented box; here one
    plane per segment of the whole route against an obstacle's exact hull.

    Parameters
    ----------
    segment : (2, 2) m
    obstacle : shapely Polygon
    margin : float, m

    Returns
    -------
    n : (2,) unit normal, pointing at the obstacle
    b : float, m

    Raises
    ------
    OracleFailure
        The segment touches the obstacle's convex hull, so no line separates them (a
        non-convex obstacle whose hull covers the path).
    """
    line = LineString(segment)
    hull = obstacle.convex_hull
    gap = line.distance(hull)
    if gap <= 1e-9:
        raise OracleFailure(
            f"the corridor segment {segment.tolist()} touches the convex hull of an obstacle "
            f"at {np.round(hull.centroid.coords[0], 3).tolist()}: no half-plane separates them"
        )
    p_seg, p_obs = nearest_points(line, hull)
    n = (np.array(p_obs.coords[0]) - np.array(p_seg.coords[0])) / gap
    return n, float(n @ np.array(p_obs.coords[0])) - margin


def _clutter_in(scenario: Scenario, region_box: Box) -> list[Polygon]:
    """Obstacles that overlap the box by more than a touch (clutter in the waterway)."""
    b = box(*region_box)
    return [o.polygon for o in scenario.obstacles if o.polygon.intersection(b).area > 1e-9]


def corridor(
    scenario: Scenario, margin: float = 0.0, planner: PlannerConfig | None = None
) -> Corridor:
    """The oracle's corridor along the exact shortest path of ``scenario``.

    The path is :func:`asv.shortest_path.planner_free_space`'s shortest path from the spawn to
    the pre-docking point (the planner's configuration space), then the final approach to the
    docking target. Each waterway segment's region is the waterway box, the final approach's
    the goal bay's column box (:func:`harbour_boxes`, shrunk by ``margin``), each cut by one
    :func:`separating_half_plane` (``margin`` inside) per obstacle that overlaps its box.

    The vessel's footprint centred anywhere on a segment lies in that segment's region: the
    segment keeps the planner's radius (circumscribed radius plus ``planner.safety_margin``,
    which must exceed ``margin``) from every obstacle, so the shortest path itself, flown at
    any heading, is a feasible warm start, and consecutive regions share the path vertex
    between them.

    Raises
    ------
    OracleFailure
        No shortest path (spawn or pre-docking point too close to an obstacle, or cut off),
        or an obstacle that no half-plane separates from its segment.
    """
    planner = planner or PlannerConfig()
    free = planner_free_space(scenario, planner)
    approach = pre_docking_point(scenario, planner.approach_distance)
    try:
        route = free.path(scenario.spawn[:2], approach)
    except PlanningFailure as exc:
        raise OracleFailure(f"seed {scenario.seed}: no corridor: {exc}") from exc
    path = np.vstack([route.points, np.asarray(scenario.target[:2], dtype=float)])
    waterway, column = harbour_boxes(scenario, margin)
    regions = []
    for i in range(len(path) - 1):
        region_box = column if i == len(path) - 2 else waterway
        planes = [
            separating_half_plane(path[i : i + 2], poly, margin)
            for poly in _clutter_in(scenario, region_box)
        ]
        normals = np.array([n for n, _ in planes], dtype=float).reshape(-1, 2)
        offsets = np.array([b for _, b in planes], dtype=float)
        regions.append(Region(box=region_box, normals=normals, offsets=offsets))
    return Corridor(path=path, regions=tuple(regions))


def _intersect(a: Box, b: Box) -> Box:
    return (max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3]))


def hull_vertices_body(length: float, beam: float) -> np.ndarray:
    """Body-frame vertices (V, 2) of the footprint, taken from :func:`asv.harbour.hull_polygon`."""
    coords = np.asarray(hull_polygon(length, beam).exterior.coords)[:-1]
    return coords.copy()


def _rk4(model: VesselModel, x, tau, h, current, substeps: int):
    """``substeps`` RK4 steps of length h / substeps (``h`` a decision variable), no external
    force: the vessel model's own RK4 (:meth:`asv.vessel.VesselModel.rk4_expr`)."""
    return model.rk4_expr(x, tau, h / substeps, substeps, current, ca.DM.zeros(3))


@dataclass(frozen=True)
class _Transcription:
    solver: ca.Function
    phase_nodes: tuple[int, ...]  # shooting intervals per phase
    n_planes: int  # half-plane slots per node (unused ones are padded with 0 <= 1)


@functools.lru_cache(maxsize=16)
def _transcription(
    config: OracleConfig, vessel: VesselParams, phase_nodes: tuple[int, ...], n_planes: int
) -> _Transcription:
    """The NLP, built once per process, configuration and phase layout.

    Scenario data enter as bounds (start, goal, boxes) and parameters (current, half-planes).
    """
    model = VesselModel(vessel)
    n = sum(phase_nodes)
    phase_of = np.repeat(np.arange(len(phase_nodes)), phase_nodes)  # interval -> phase
    tau_max = ca.DM(model.tau_max)
    X = ca.SX.sym("X", 6, n + 1)
    U = ca.SX.sym("U", 3, n)  # force / tau_max
    T = ca.SX.sym("T", len(phase_nodes))
    current = ca.SX.sym("current", 2)
    planes = ca.SX.sym("planes", 3, n_planes * (n + 1))  # (nx, ny, b) per slot, node-major
    verts = hull_vertices_body(vessel.length, vessel.beam)
    dyn, geo, cut = [], [], []
    effort = 0
    for k in range(n):
        h = T[phase_of[k]] / phase_nodes[phase_of[k]]
        tau = U[:, k] * tau_max
        dyn.append(X[:, k + 1] - _rk4(model, X[:, k], tau, h, current, config.substeps))
        effort += h * ca.sumsqr(U[:, k])
    for k in range(n + 1):
        for px, py in body_points_expr(X[:, k], verts):  # the footprint's corners, as mpc's
            geo.append(ca.vertcat(px, py))
            for j in range(n_planes):
                a = planes[:, k * n_planes + j]
                cut.append(a[0] * px + a[1] * py - a[2])
    w = ca.vertcat(ca.vec(X), ca.vec(U), T)
    g = ca.vertcat(*dyn, *geo, *cut)
    objective = ca.sum1(T) + config.effort_weight * effort
    nlp = {"x": w, "p": ca.vertcat(current, ca.vec(planes)), "f": objective, "g": g}
    opts = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": config.max_iter,
        "ipopt.tol": config.tol,
        "print_time": False,
    }
    solver = ca.nlpsol("oracle", "ipopt", nlp, opts)
    return _Transcription(solver=solver, phase_nodes=phase_nodes, n_planes=n_planes)


def phase_nodes(path: np.ndarray, config: OracleConfig) -> tuple[int, ...]:
    """Shooting intervals per corridor segment: ``config.nodes[0]`` shared by the waterway
    segments in proportion to their lengths (at least :data:`MIN_PHASE_NODES` each), and
    ``config.nodes[1]`` for the final approach."""
    lengths = np.linalg.norm(np.diff(path[:-1], axis=0), axis=1)
    if len(lengths) == 1:
        return (config.nodes[0], config.nodes[1])
    share = config.nodes[0] * lengths / max(float(lengths.sum()), 1e-9)
    waterway = [max(MIN_PHASE_NODES, round(float(v))) for v in share]
    return (*waterway, config.nodes[1])


def _split_times(reference: Reference, route: Corridor, verts: np.ndarray) -> np.ndarray:
    """Times (S-1,) s at which the warm start passes from one corridor phase to the next.

    Between waterway segments: the sample nearest to the path vertex they share, searched in
    order along the reference. Into the bay column: the latest sample whose hull lies in both
    the last waterway region and the column region after which the hull stays in the column
    (when there is none, the first sample after which it stays there), as the oracle split
    before its corridor followed the shortest path, so that straight paths keep their optimum.
    """
    eta = reference.eta
    times, first = [], 0
    for vertex in route.path[1:-2]:
        k = first + int(np.argmin(np.linalg.norm(eta[first:, :2] - vertex, axis=1)))
        times.append(float(reference.t[k]))
        first = k
    c, s = np.cos(eta[:, 2])[:, None], np.sin(eta[:, 2])[:, None]
    vx = eta[:, 0:1] + c * verts[:, 0] - s * verts[:, 1]
    vy = eta[:, 1:2] + s * verts[:, 0] + c * verts[:, 1]
    pts = np.stack([vx, vy], axis=-1)  # (K, V, 2)

    def inside(region: Region) -> np.ndarray:
        return region.contains(pts.reshape(-1, 2)).reshape(pts.shape[:2]).all(axis=1)

    in_w, in_c = inside(route.regions[-2]), inside(route.regions[-1])
    in_w[:first], in_c[:first] = False, False
    outside_c = np.flatnonzero(~in_c)
    first_c = min(int(outside_c[-1]) + 1 if len(outside_c) else first, len(eta) - 1)
    both = np.flatnonzero(in_w & in_c)
    both = both[both >= first_c]
    k = int(both[-1]) if len(both) else first_c
    times.append(float(reference.t[k]))
    return np.asarray(times)


def solve_min_time(
    scenario: Scenario,
    warm_start: Reference,
    config: OracleConfig | None = None,
    current: tuple[float, float] = (0.0, 0.0),
    vessel: VesselParams = CYBERSHIP_II,
    route: Corridor | None = None,
) -> OcpSolution:
    """Solve the oracle OCP for ``scenario`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Spawn pose and velocity (the start), docking target (end at rest).
    warm_start : Reference
        A reference along the corridor's path (the oracle flies the shortest path with the
        expert's time parameterisation); interpolated onto the nodes as the initial guess, the
        phases split where it passes the path's vertices.
    config : OracleConfig, optional
    current : (2,) m/s
        Constant world-frame current the OCP knows about (the plant's, for a fair bound).
    vessel : VesselParams
    route : Corridor, optional
        Default: :func:`corridor` of ``scenario`` with ``config.margin``.

    Raises
    ------
    OracleFailure
        No corridor, or IPOPT did not reach an optimal (or acceptable) point.
    """
    config = config or OracleConfig()
    route = route or corridor(scenario, config.margin)
    nodes = phase_nodes(route.path, config)
    n_planes = 2 * max(len(r.offsets) for r in route.regions)
    tr = _transcription(config, vessel, nodes, n_planes)
    tau_max = VesselModel(vessel).tau_max
    verts = hull_vertices_body(vessel.length, vessel.beam)
    x0 = _initial_guess(warm_start, route, verts, nodes, tau_max, config)
    lbx, ubx = _variable_bounds(scenario, warm_start, nodes, config)
    lbg, ubg, planes = _corridor_rows(route, nodes, len(verts), n_planes)
    params = np.concatenate([np.asarray(current, dtype=float), planes])

    start_time = time.perf_counter()
    res = tr.solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=params)
    solve_seconds = time.perf_counter() - start_time
    stats = tr.solver.stats()
    status = str(stats.get("return_status", "unknown"))
    iterations = int(stats.get("iter_count", -1))
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise OracleFailure(
            f"seed {scenario.seed}: IPOPT {status} after {iterations} iterations "
            f"({solve_seconds:.1f} s)"
        )
    w = np.asarray(res["x"]).ravel()
    n = sum(nodes)
    n_state = 6 * (n + 1)
    # CasADi's vec() is column-major: X[:, k] is contiguous, so reshape (n+1, 6) row by node.
    x_sol = w[:n_state].reshape(n + 1, 6)
    u_sol = w[n_state : n_state + 3 * n].reshape(n, 3)
    durations = tuple(float(v) for v in w[-len(nodes) :])
    return OcpSolution(
        t=_node_times(np.concatenate([[0.0], np.cumsum(durations)]), nodes),
        x=x_sol,
        tau=u_sol * tau_max,
        phase_durations=durations,
        status=status,
        iterations=iterations,
        solve_seconds=solve_seconds,
        objective=float(res["f"]),
    )


def _node_times(edges: np.ndarray, nodes: tuple[int, ...]) -> np.ndarray:
    """Times (n+1,) of the nodes: each phase's ``nodes[i]`` intervals evenly over
    ``edges[i]..edges[i+1]``."""
    return np.concatenate(
        [[0.0]] + [np.linspace(edges[i], edges[i + 1], m + 1)[1:] for i, m in enumerate(nodes)]
    )


def _initial_guess(
    warm_start: Reference,
    route: Corridor,
    verts: np.ndarray,
    nodes: tuple[int, ...],
    tau_max: np.ndarray,
    config: OracleConfig,
) -> np.ndarray:
    """The decision vector's start: the reference interpolated onto the nodes, phase by
    phase (split where it passes the path's vertices), forces scaled by ``tau_max``."""
    t_ref = warm_start.t
    edges = np.concatenate([[0.0], _split_times(warm_start, route, verts), [t_ref[-1]]])
    durations0 = np.maximum(np.diff(edges), 1e-2)
    t_nodes = _node_times(edges, nodes)
    x_guess = np.stack(
        [np.interp(t_nodes, t_ref, warm_start.eta[:, i]) for i in range(3)]
        + [np.interp(t_nodes, t_ref, warm_start.nu[:, i]) for i in range(3)],
        axis=1,
    )
    t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
    u_guess = np.stack([np.interp(t_mid, t_ref, warm_start.tau_ff[:, i]) for i in range(3)], axis=1)
    u_guess = np.clip(u_guess / tau_max, -config.thrust_fraction, config.thrust_fraction)
    return np.concatenate([x_guess.ravel(), u_guess.ravel(), durations0])


def _variable_bounds(
    scenario: Scenario, warm_start: Reference, nodes: tuple[int, ...], config: OracleConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Boundary conditions (spawn, target at rest, the heading taken the way the reference
    turns) and bounds (speed, thrust fraction, phase durations), as variable bounds."""
    n, n_phases = sum(nodes), len(nodes)
    target = np.array(scenario.target, dtype=float)
    final_psi = angle_near(target[2], warm_start.eta[-1, 2])
    start = np.array([*scenario.spawn, *scenario.spawn_velocity])
    goal = np.array([target[0], target[1], final_psi, 0.0, 0.0, 0.0])
    big = 1e3
    speed = np.asarray(config.speed_bound)
    x_lb = np.tile(np.concatenate([[-big, -big, -big], -speed]), (n + 1, 1))
    x_ub = np.tile(np.concatenate([[big, big, big], speed]), (n + 1, 1))
    x_lb[0] = x_ub[0] = start
    x_lb[-1] = x_ub[-1] = goal
    u_lb = np.full((n, 3), -config.thrust_fraction)
    u_ub = np.full((n, 3), config.thrust_fraction)
    lbx = np.concatenate([x_lb.ravel(), u_lb.ravel(), np.zeros(n_phases)])
    ubx = np.concatenate([x_ub.ravel(), u_ub.ravel(), np.full(n_phases, config.max_duration)])
    return lbx, ubx


def _corridor_rows(
    route: Corridor, nodes: tuple[int, ...], n_verts: int, n_planes: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constraint bounds (dynamics, hull vertices in the node's box, half-plane cuts) and the
    half-plane parameters: node k belongs to the phases of the intervals on either side of
    it, so its hull lies inside both regions."""
    n = sum(nodes)
    phase_of = np.repeat(np.arange(len(nodes)), nodes)
    box_lb, box_ub, plane_rows = [], [], []
    for k in range(n + 1):
        phases = sorted({int(phase_of[max(k - 1, 0)]), int(phase_of[min(k, n - 1)])})
        node_box = functools.reduce(_intersect, [route.regions[i].box for i in phases])
        box_lb.append(np.tile(node_box[:2], n_verts))
        box_ub.append(np.tile(node_box[2:], n_verts))
        rows = [
            np.column_stack([route.regions[i].normals, route.regions[i].offsets]) for i in phases
        ]
        rows = np.concatenate(rows) if rows else np.zeros((0, 3))
        pad = np.tile([0.0, 0.0, 1.0], (n_planes - len(rows), 1))
        plane_rows.append(np.concatenate([rows, pad]))
    n_cut = (n + 1) * n_verts * n_planes
    lbg = np.concatenate([np.zeros(6 * n), *box_lb, np.full(n_cut, -np.inf)])
    ubg = np.concatenate([np.zeros(6 * n), *box_ub, np.zeros(n_cut)])
    return lbg, ubg, np.concatenate(plane_rows).ravel()


@functools.lru_cache(maxsize=4)
def _partial_step(vessel: VesselParams, substeps: int) -> ca.Function:
    """G(x, tau, h, current) -> x after h seconds: the OCP's integrator with a variable step."""
    model = VesselModel(vessel)
    x, tau, h, cur = ca.SX.sym("x", 6), ca.SX.sym("tau", 3), ca.SX.sym("h"), ca.SX.sym("c", 2)
    return ca.Function("G", [x, tau, h, cur], [_rk4(model, x, tau, h, cur, substeps)])


def solution_reference(
    solution: OcpSolution,
    config: OracleConfig | None = None,
    current: tuple[float, float] = (0.0, 0.0),
    vessel: VesselParams = CYBERSHIP_II,
) -> Reference:
    """Sample the OCP solution every ``config.reference_dt`` seconds as a tracking reference.

    Between nodes the state is integrated from the node with the interval's force (the OCP's
    own integrator), so the reference is consistent with the dynamics; the feedforward is the
    OCP's force, piecewise constant.
    """
    config = config or OracleConfig()
    model = VesselModel(vessel)
    times = np.append(np.arange(0.0, solution.duration, config.reference_dt), solution.duration)
    k = np.clip(np.searchsorted(solution.t, times, side="right") - 1, 0, len(solution.tau) - 1)
    dt_local = times - solution.t[k]
    step = _partial_step(vessel, config.substeps).map(len(times))
    cur = np.tile(np.asarray(current, dtype=float)[:, None], (1, len(times)))
    x = np.asarray(step(solution.x[k].T, solution.tau[k].T, dt_local[None, :], cur)).T
    tau = solution.tau[k]
    f = model.continuous_function().map(len(times))
    xdot = np.asarray(f(x.T, tau.T, cur, np.zeros((3, len(times))))).T
    psi = x[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    nu = x[:, 3:]
    eta_dot = np.stack([c * nu[:, 0] - s * nu[:, 1], s * nu[:, 0] + c * nu[:, 1], nu[:, 2]], axis=1)
    return Reference(
        t=times,
        eta=x[:, :3].copy(),
        eta_dot=eta_dot,
        nu=nu.copy(),
        nu_dot=xdot[:, 3:].copy(),
        tau_ff=tau.copy(),
        config=ReferenceConfig(),
    )


class OracleController:
    """Controller protocol around the oracle: OCP at ``reset``, PD tracking in ``act``.

    Parameters
    ----------
    config : OracleConfig, optional
    vessel : VesselParams
    current : (2,) m/s
        The constant current the OCP accounts for (the benchmark passes the plant's).
    planner : PlannerConfig, optional
        The planner whose configuration space (radius, approach distance) the corridor's
        shortest path lives in, and whose edge checker validates the warm start's corner arcs.
    """

    name = "oracle"

    def __init__(
        self,
        config: OracleConfig | None = None,
        vessel: VesselParams = CYBERSHIP_II,
        current: tuple[float, float] = (0.0, 0.0),
        planner: PlannerConfig | None = None,
    ) -> None:
        self.config = config or OracleConfig()
        self.vessel = vessel
        self.current = (float(current[0]), float(current[1]))
        self.planner_config = planner or PlannerConfig()
        self.model = VesselModel(vessel)
        self.tracker = PDTracker(self.model, design_pd_gains(self.model))
        self.corridor: Corridor | None = None
        self.solution: OcpSolution | None = None
        self.reference: Reference | None = None

    def reset(self, scenario: Scenario) -> None:
        """Build the corridor and the warm start along it, solve the OCP, sample the reference.

        Raises
        ------
        OracleFailure
            No corridor, or the OCP did not converge.
        """
        self.corridor = corridor(scenario, self.config.margin, self.planner_config)
        checker = make_edge_checker(scenario, self.planner_config)
        warm = build_reference(self.corridor.path, scenario.spawn[2], self.model, checker)
        self.solution = solve_min_time(
            scenario, warm, self.config, self.current, self.vessel, self.corridor
        )
        self.reference = solution_reference(self.solution, self.config, self.current, self.vessel)

    @property
    def planned_path(self) -> np.ndarray | None:
        return None if self.solution is None else self.solution.x[:, :2].copy()

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        if self.reference is None:
            raise RuntimeError("act() before reset()")
        return self.tracker.force(self.reference, t, state)


@register("oracle")
def _build_oracle(**options) -> OracleController:
    """Minimum-time optimal control with full knowledge of the harbour: the physical limit.

    The registry's ``oracle``: options go to :class:`OracleController`.

    With no options it works alone (calm water). The benchmark passes ``config`` (an
    :class:`OracleConfig`) and ``current`` (the plant's, m/s). ``model`` is accepted and
    ignored (the oracle needs no reward model). Its corridor and warm start follow the exact
    shortest path, not the expert's RRT* path, whose zig-zag may leave the corridor's regions.
    """
    options.pop("model", None)
    return OracleController(**options)
