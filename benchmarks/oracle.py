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

    minimise    T_1 + T_2 + w  sum_k h_k |tau_k / tau_max|^2
    subject to  x_{k+1} = RK4(x_k, tau_k, h_k)            (multiple shooting, ``substeps`` RK4
                                                            steps per interval, current known)
                x_0 = [spawn, spawn_velocity],  x_N = [target, 0, 0, 0]  (at rest at the end)
                |tau_k| <= thrust_fraction * tau_max      (elementwise)
                every hull vertex at node k inside the corridor box of node k, ``margin`` inside
                T_1, T_2 >= 0

Time is free in two phases, each of ``nodes[i]`` intervals of h = T_i / nodes[i]:

* phase 1, in the **waterway**: the rectangle between the quay faces and the end walls (free of
  obstacles by construction: piers, walls and moored vessels all lie outside it);
* phase 2, in the **bay column**: the goal bay's x range, from the far side of the waterway to
  the quay wall at the back of the bay (the goal bay is free, so this box is free too).

Both boxes are convex and their union is exactly the water a vessel needs to reach the goal bay
(it may not nose into other free bays, a small restriction); the node between the phases lies in
their intersection, so the vessel passes from one box to the other through water both allow. The
hull is the convex footprint of :func:`asv.harbour.hull_polygon`, so its vertices inside a box
put the whole hull inside. The heading's final value is the target's, with the winding (multiple
of 2 pi) the expert's reference ends with.

The OCP is non-convex: IPOPT finds a local optimum near its warm start, the expert's own
reference (RRT* path, time-parameterised) interpolated onto the nodes with T_i the expert's
phase durations. The oracle is therefore the best time in the expert's homotopy class and
corridor, not a proven global bound; a controller can in principle beat it (ratio below 1).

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

from asv.controllers import register
from asv.errors import ConfigurationError, OracleFailure
from asv.expert import PDTracker, design_pd_gains
from asv.harbour import Scenario, hull_polygon
from asv.planner import PlannerConfig, make_edge_checker, plan_path
from asv.reference import Reference, ReferenceConfig, build_reference
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams

Box = tuple[float, float, float, float]  # (xmin, ymin, xmax, ymax), m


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
    phase_durations: tuple[float, float]  # s, waterway phase and bay-column phase
    status: str  # IPOPT's return status
    iterations: int
    solve_seconds: float  # wall time of the IPOPT call
    objective: float = math.nan  # IPOPT objective value

    @property
    def duration(self) -> float:
        """Time from the spawn to the docking pose, s."""
        return float(self.t[-1])


def corridor(scenario: Scenario, margin: float = 0.0) -> tuple[Box, Box]:
    """The waterway box and the goal bay's column box, each shrunk by ``margin`` (m).

    Returns
    -------
    waterway, column : (xmin, ymin, xmax, ymax)
        Waterway: between the end walls in x and the quay faces in y. Column: the goal bay's x
        range, from the far quay face of the waterway to the back wall of the goal bay.
    """
    cfg = scenario.config
    x_lo, _, x_hi, _ = cfg.bounds
    half = cfg.waterway_width / 2
    waterway = (x_lo + cfg.wall_thickness, -half, x_hi - cfg.wall_thickness, half)
    bx0, by0, bx1, by1 = scenario.goal_polygon.bounds
    column = (bx0, min(by0, -half), bx1, max(by1, half))
    shrink = lambda b: (b[0] + margin, b[1] + margin, b[2] - margin, b[3] - margin)  # noqa: E731
    return shrink(waterway), shrink(column)


def _intersect(a: Box, b: Box) -> Box:
    return (max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3]))


def hull_vertices_body(length: float, beam: float) -> np.ndarray:
    """Body-frame vertices (V, 2) of the footprint, taken from :func:`asv.harbour.hull_polygon`."""
    coords = np.asarray(hull_polygon(length, beam).exterior.coords)[:-1]
    return coords.copy()


def _rk4(f: ca.Function, x, tau, h, current, substeps: int):
    """``substeps`` RK4 steps of length h / substeps of ``f(x, tau, current, 0)``."""
    ext = ca.DM.zeros(3)
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(x, tau, current, ext)
        k2 = f(x + 0.5 * dt * k1, tau, current, ext)
        k3 = f(x + 0.5 * dt * k2, tau, current, ext)
        k4 = f(x + dt * k3, tau, current, ext)
        x = x + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@dataclass(frozen=True)
class _Transcription:
    solver: ca.Function
    n_x: int  # number of decision variables
    n_nodes: int  # N + 1
    n1: int
    n2: int


@functools.lru_cache(maxsize=4)
def _transcription(config: OracleConfig, vessel: VesselParams) -> _Transcription:
    """The NLP, built once per process and configuration; scenario data enter as bounds."""
    model = VesselModel(vessel)
    f = model.continuous_function()
    n1, n2 = config.nodes
    n = n1 + n2
    tau_max = ca.DM(model.tau_max)
    X = ca.SX.sym("X", 6, n + 1)
    U = ca.SX.sym("U", 3, n)  # force / tau_max
    T = ca.SX.sym("T", 2)
    current = ca.SX.sym("current", 2)
    verts = hull_vertices_body(vessel.length, vessel.beam)
    dyn, geo = [], []
    effort = 0
    for k in range(n):
        h = T[0] / n1 if k < n1 else T[1] / n2
        tau = U[:, k] * tau_max
        dyn.append(X[:, k + 1] - _rk4(f, X[:, k], tau, h, current, config.substeps))
        effort += h * ca.sumsqr(U[:, k])
    for k in range(n + 1):
        x, y, psi = X[0, k], X[1, k], X[2, k]
        c, s = ca.cos(psi), ca.sin(psi)
        for bx, by in verts:
            geo.append(ca.vertcat(x + c * bx - s * by, y + s * bx + c * by))
    w = ca.vertcat(ca.vec(X), ca.vec(U), T)
    g = ca.vertcat(*dyn, *geo)
    nlp = {"x": w, "p": current, "f": T[0] + T[1] + config.effort_weight * effort, "g": g}
    opts = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": config.max_iter,
        "ipopt.tol": config.tol,
        "print_time": False,
    }
    solver = ca.nlpsol("oracle", "ipopt", nlp, opts)
    return _Transcription(solver=solver, n_x=int(w.numel()), n_nodes=n + 1, n1=n1, n2=n2)


def _phase_split(reference: Reference, scenario: Scenario, margin: float, verts: np.ndarray):
    """Index into ``reference`` where the warm start passes from the waterway to the column.

    The latest sample whose hull lies in both boxes after which the hull stays in the column;
    when there is none, the first sample after which the hull stays in the column.
    """
    waterway, column = corridor(scenario, margin)
    eta = reference.eta
    c, s = np.cos(eta[:, 2])[:, None], np.sin(eta[:, 2])[:, None]
    vx = eta[:, 0:1] + c * verts[:, 0] - s * verts[:, 1]
    vy = eta[:, 1:2] + s * verts[:, 0] + c * verts[:, 1]

    def inside(b: Box) -> np.ndarray:
        return np.all((vx >= b[0]) & (vx <= b[2]) & (vy >= b[1]) & (vy <= b[3]), axis=1)

    in_w, in_c = inside(waterway), inside(column)
    outside_c = np.flatnonzero(~in_c)
    first_c = int(outside_c[-1]) + 1 if len(outside_c) else 0
    first_c = min(first_c, len(eta) - 1)
    both = np.flatnonzero(in_w & in_c)
    both = both[both >= first_c]
    return int(both[-1]) if len(both) else first_c


def solve_min_time(
    scenario: Scenario,
    warm_start: Reference,
    config: OracleConfig | None = None,
    current: tuple[float, float] = (0.0, 0.0),
    vessel: VesselParams = CYBERSHIP_II,
) -> OcpSolution:
    """Solve the oracle OCP for ``scenario`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Spawn pose and velocity (the start), docking target (end at rest), corridor boxes.
    warm_start : Reference
        The expert's reference trajectory; interpolated onto the nodes as the initial guess.
    config : OracleConfig, optional
    current : (2,) m/s
        Constant world-frame current the OCP knows about (the plant's, for a fair bound).
    vessel : VesselParams

    Raises
    ------
    OracleFailure
        IPOPT did not reach an optimal (or acceptable) point.
    """
    config = config or OracleConfig()
    tr = _transcription(config, vessel)
    n1, n2, n = tr.n1, tr.n2, tr.n1 + tr.n2
    model = VesselModel(vessel)
    tau_max = model.tau_max
    verts = hull_vertices_body(vessel.length, vessel.beam)

    # Warm start: the expert's reference, phase by phase.
    split = _phase_split(warm_start, scenario, config.margin, verts)
    t_ref = warm_start.t
    t_split = float(t_ref[split])
    t1 = max(t_split, 1e-2)
    t2 = max(float(t_ref[-1]) - t_split, 1e-2)
    t_nodes = np.concatenate(
        [np.linspace(0.0, t_split, n1 + 1), np.linspace(t_split, t_ref[-1], n2 + 1)[1:]]
    )
    x_guess = np.stack(
        [np.interp(t_nodes, t_ref, warm_start.eta[:, i]) for i in range(3)]
        + [np.interp(t_nodes, t_ref, warm_start.nu[:, i]) for i in range(3)],
        axis=1,
    )
    t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
    u_guess = np.stack([np.interp(t_mid, t_ref, warm_start.tau_ff[:, i]) for i in range(3)], axis=1)
    u_guess = np.clip(u_guess / tau_max, -config.thrust_fraction, config.thrust_fraction)

    # Boundary conditions and bounds, as variable bounds (the NLP has no scenario parameters).
    target = np.array(scenario.target, dtype=float)
    final_psi = target[2] + 2 * math.pi * round((warm_start.eta[-1, 2] - target[2]) / (2 * math.pi))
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
    lbx = np.concatenate([x_lb.ravel(), u_lb.ravel(), [0.0, 0.0]])
    ubx = np.concatenate([x_ub.ravel(), u_ub.ravel(), [config.max_duration] * 2])
    x0 = np.concatenate([x_guess.ravel(), u_guess.ravel(), [t1, t2]])

    waterway, column = corridor(scenario, config.margin)
    both = _intersect(waterway, column)
    n_verts = len(verts)
    g_lb = [np.zeros(6 * n)]
    g_ub = [np.zeros(6 * n)]
    for k in range(n + 1):
        box = waterway if k < n1 else (both if k == n1 else column)
        g_lb.append(np.tile([box[0], box[1]], n_verts))
        g_ub.append(np.tile([box[2], box[3]], n_verts))

    start_time = time.perf_counter()
    res = tr.solver(
        x0=x0,
        lbx=lbx,
        ubx=ubx,
        lbg=np.concatenate(g_lb),
        ubg=np.concatenate(g_ub),
        p=np.asarray(current, dtype=float),
    )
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
    n_state = 6 * (n + 1)
    # CasADi's vec() is column-major: X[:, k] is contiguous, so reshape (n+1, 6) row by node.
    x_sol = w[:n_state].reshape(n + 1, 6)
    u_sol = w[n_state : n_state + 3 * n].reshape(n, 3)
    durations = (float(w[-2]), float(w[-1]))
    t_sol = np.concatenate(
        [
            np.linspace(0.0, durations[0], n1 + 1),
            durations[0] + np.linspace(0, durations[1], n2 + 1)[1:],
        ]
    )
    return OcpSolution(
        t=t_sol,
        x=x_sol,
        tau=u_sol * tau_max,
        phase_durations=durations,
        status=status,
        iterations=iterations,
        solve_seconds=solve_seconds,
        objective=float(res["f"]),
    )


@functools.lru_cache(maxsize=4)
def _partial_step(vessel: VesselParams, substeps: int) -> ca.Function:
    """G(x, tau, h, current) -> x after h seconds: the OCP's integrator with a variable step."""
    f = VesselModel(vessel).continuous_function()
    x, tau, h, cur = ca.SX.sym("x", 6), ca.SX.sym("tau", 3), ca.SX.sym("h"), ca.SX.sym("c", 2)
    return ca.Function("G", [x, tau, h, cur], [_rk4(f, x, tau, h, cur, substeps)])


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
    warm_path : (P, 2) array, optional
        The expert's planned path for this scenario; without it ``reset`` plans one with the
        expert's planner (seeded by the scenario, so the same path).
    planner : PlannerConfig, optional
        Only used when ``warm_path`` is None.
    """

    name = "oracle"

    def __init__(
        self,
        config: OracleConfig | None = None,
        vessel: VesselParams = CYBERSHIP_II,
        current: tuple[float, float] = (0.0, 0.0),
        warm_path: np.ndarray | None = None,
        planner: PlannerConfig | None = None,
    ) -> None:
        self.config = config or OracleConfig()
        self.vessel = vessel
        self.current = (float(current[0]), float(current[1]))
        self.warm_path = None if warm_path is None else np.asarray(warm_path, dtype=float)
        self.planner_config = planner or PlannerConfig()
        self.model = VesselModel(vessel)
        self.tracker = PDTracker(self.model, design_pd_gains(self.model))
        self.solution: OcpSolution | None = None
        self.reference: Reference | None = None

    def reset(self, scenario: Scenario) -> None:
        """Build the warm start, solve the OCP, sample the tracking reference.

        Raises
        ------
        OracleFailure
            The OCP did not converge.
        """
        checker = make_edge_checker(scenario, self.planner_config)
        points = self.warm_path
        if points is None:
            points = plan_path(scenario, self.planner_config, checker).points
        warm = build_reference(points, scenario.spawn[2], self.model, checker)
        self.solution = solve_min_time(scenario, warm, self.config, self.current, self.vessel)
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
    """The registry's ``oracle``: options go to :class:`OracleController`.

    With no options it works alone (calm water, plans its own warm start with the expert's
    planner, seeded by the scenario). The benchmark passes ``config`` (an
    :class:`OracleConfig`), ``current`` (the plant's, m/s) and ``warm_path`` (the expert's
    planned path, (P, 2) m). ``model`` is accepted and ignored: the oracle needs no reward model.
    """
    options.pop("model", None)
    return OracleController(**options)
