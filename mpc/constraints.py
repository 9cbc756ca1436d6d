"""Constraints of the NMPC and the harbour geometry they use.

* **Thrust limits** are hard bounds on every ``u_k`` (always; applied by the controller from
  the vessel's ``tau_max``, so the plan never asks for more than the plant can give).
* :class:`RateLimits` (optional): ``|tau_k - tau_{k-1}| <= rate * dt`` per component, with
  ``tau_{-1}`` the previous command (linear constraints).
* :class:`SpeedLimits`: bounds on u, v, r of the predicted states. If the measured state
  already exceeds a limit (a gust, model mismatch), that component's bound is widened to the
  measured value for this solve, so the bounds never make the problem infeasible by
  themselves; the cost and the dynamics bring the speed back down.
* :class:`CollisionAvoidance`: the hull is covered by ``n`` discs along its centre line
  (:func:`hull_discs`), and every disc of every predicted state x_1..x_N stays on the free
  side of a *separating half-plane* for each of the ``n_boxes`` obstacle boxes nearest to the
  vessel's reference trajectory (:func:`separating_halfplanes`). ``mode="soft"`` adds one
  slack per predicted state (the largest violation at that stage, m) with an exact L1 plus a
  quadratic penalty; the slack is reported in the controller's diagnostics. ``mode="hard"``
  has no slack.

Why discs, boxes and half-planes: every obstacle of the harbour is an axis-aligned rectangle
(piers, walls) or a moored hull lying along a bay axis, whose bounding rectangle is a tight,
conservative box, or clutter at an angle, whose minimum rotated rectangle is
(:func:`obstacle_boxes`). Outside the solver, at each control step, the reference trajectory (the
previous plan shifted by one control period) gives each disc a position at each stage; the
half-plane through the box point nearest to it, normal to the box, contains the whole
(convex) box on its far side, so keeping the disc ``radius + margin`` on the near side is
sufficient for clearance. Inside the solver each constraint is then
``n . c_j(x_k) >= n . q + radius + margin`` with ``c_j`` the disc centre, which is linear in
position and needs only ``cos psi``/``sin psi``: a few operations instead of a smooth
distance (measured: the smooth disc-to-box distance made the Hessian 2-3 times dearer, see
docs/mpc.md). The planes move with the plan at every step, so the vessel slides round pier
corners over successive solves. A convex safe corridor (bay or waterway rectangle) would
need a region switch inside the horizon at the bay entrance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np
import shapely

from asv.errors import ConfigurationError
from mpc.problem import BuildContext, Param, StageSymbols, StepInputs

__all__ = [
    "body_points_expr",
    "CollisionAvoidance",
    "ConstraintTerm",
    "RateLimits",
    "SpeedLimits",
    "disc_centres_expr",
    "disc_centres_numpy",
    "halfplane_param",
    "halfplane_values",
    "halfplane_rows",
    "plane_rows",
    "hull_discs",
    "nearest_boxes",
    "obstacle_boxes",
    "separating_halfplanes",
]

#: A box that takes an unused slot: far away, so its constraint is inactive.
FAR_BOX = np.array([1.0e4, 1.0e4, 1.0, 1.0, 0.0])


# ------------------------------------------------------------------------------- geometry


def hull_discs(length: float, beam: float, n: int = 3) -> tuple[tuple[float, ...], float]:
    """Discs that cover a ``length x beam`` rectangle (and so the hull inside it).

    The rectangle is cut into ``n`` equal pieces along its length; each disc is centred on a
    piece and passes through its corners.

    Returns
    -------
    offsets : tuple of n floats
        Body-x positions of the disc centres, m (bow positive).
    radius : float
        Disc radius, m: ``sqrt((length / 2n)^2 + (beam / 2)^2)``.
    """
    if int(n) != n or n < 1:
        raise ConfigurationError(f"the hull needs an integer number of discs >= 1, got {n!r}")
    if not (length > 0 and beam > 0):
        raise ConfigurationError(f"hull length and beam must be > 0, got {length}, {beam}")
    half_piece = length / (2 * n)
    offsets = tuple(-length / 2 + half_piece * (2 * i + 1) for i in range(int(n)))
    return offsets, math.hypot(half_piece, beam / 2)


def body_points_expr(x: Any, points: Any) -> list[tuple[Any, Any]]:
    """World positions of body-frame points ``(bx, by)`` (m) for a state ``x`` (SX), as
    (px, py) pairs: the hull's disc centres here, the footprint's corners in the oracle."""
    c, s = ca.cos(x[2]), ca.sin(x[2])
    return [(x[0] + c * bx - s * by, x[1] + s * bx + c * by) for bx, by in points]


def disc_centres_expr(x: Any, offsets: tuple[float, ...]) -> list[tuple[Any, Any]]:
    """World positions of the disc centres (on the body x axis) for a state ``x`` (SX)."""
    return body_points_expr(x, [(a, 0.0) for a in offsets])


def obstacle_boxes(scenario: Any) -> np.ndarray:
    """Every obstacle of a scenario as an oriented box ``[cx, cy, hx, hy, theta]`` (M, 5).

    Centre and half extents in m, ``theta`` (rad) the direction of the box's first axis. Piers,
    walls and moored hulls along a bay axis are axis-aligned rectangles (theta 0, exact
    bounds); clutter lying at an angle (anchored boats, pontoons, a line of buoys) gets its
    minimum rotated rectangle (shapely's ``oriented_envelope``), whichever of the two has the
    smaller area. An axis-aligned box round a boat lying at 45 deg is twice its area and
    closes passages between such boats that the vessel, and the expert, use.
    """
    rows = []
    for obstacle in scenario.obstacles:
        x0, y0, x1, y1 = obstacle.polygon.bounds
        row = [(x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0]
        envelope = shapely.oriented_envelope(obstacle.polygon)
        if envelope.geom_type == "Polygon" and envelope.area < 0.98 * (x1 - x0) * (y1 - y0):
            corners = np.asarray(envelope.exterior.coords)[:4]
            a, b = corners[1] - corners[0], corners[2] - corners[1]
            centre = corners.mean(axis=0)
            theta = math.atan2(a[1], a[0])
            row = [centre[0], centre[1], np.hypot(*a) / 2, np.hypot(*b) / 2, theta]
        rows.append(row)
    return np.array(rows, dtype=float).reshape(-1, 5)


def _oriented(boxes: np.ndarray) -> np.ndarray:
    """Boxes as (K, 5) rows; a (K, 4) array of axis-aligned boxes gets theta 0."""
    boxes = np.asarray(boxes, float)
    if boxes.size == 0:
        return boxes.reshape(0, 5)
    if boxes.shape[-1] == 4:
        boxes = boxes.reshape(-1, 4)
        return np.concatenate([boxes, np.zeros((len(boxes), 1))], axis=1)
    return boxes.reshape(-1, 5)


def _to_box_frame(boxes: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 2) in each box's frame (..., K, 2), and each box's (cos, sin) (K, 2).

    ``boxes`` may also be (N, K, 5) with points (N, D, 2): each leading index's points in its
    own boxes' frames, (N, D, K, 2)."""
    if boxes.ndim == 3:
        boxes = boxes[:, None]  # (N, 1, K, 5) against points (N, D, 1, 2)
    cs = np.stack([np.cos(boxes[..., 4]), np.sin(boxes[..., 4])], -1)
    rel = np.asarray(points, float)[..., None, :] - boxes[..., :2]
    return _rotate(rel, cs, inverse=True), cs


def _rotate(v: np.ndarray, cs: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Vectors (..., 2) turned by the angles whose (cos, sin) are ``cs`` (broadcast), or
    back when ``inverse``."""
    c, s = cs[..., 0], cs[..., 1]
    s = -s if inverse else s
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def separating_halfplanes(boxes: np.ndarray, centres: np.ndarray, clearance: float) -> np.ndarray:
    """Half-planes that separate reference disc positions from obstacle boxes.

    For a disc centre ``c`` and a box, ``q`` is the box point nearest to ``c`` and
    ``n = (c - q) / |c - q|`` (if ``c`` lies inside the box: the normal of the box face it is
    nearest to, ``q`` on that face), both found in the box's own frame. Every point of the box
    satisfies ``n . z <= n . q``, so a disc of radius ``rho`` whose centre satisfies
    ``n . z >= n . q + rho`` misses the box.

    Parameters
    ----------
    boxes : (K, 5) or (K, 4) array, or (N, K, 5)
        ``[cx, cy, hx, hy, theta]`` rows (m, rad; :func:`obstacle_boxes`), or axis-aligned
        ``[cx, cy, hx, hy]``. (N, K, 5): boxes per stage (moving obstacles), each stage's
        against its own centres.
    centres : (..., 2) array, or (N, D, 2) with (N, K, 5) boxes
        Reference disc centres, m.
    clearance : float
        Required distance of a disc centre from the box, m (disc radius plus margin).

    Returns
    -------
    (..., K, 3) array
        ``[nx, ny, b]`` per box: the constraint is ``nx * cx + ny * cy >= b`` with
        ``b = n . q + clearance``. (N, D, K, 3) for boxes per stage.
    """
    per_stage = np.ndim(boxes) == 3
    boxes = np.asarray(boxes, float) if per_stage else _oriented(boxes)
    local, cs = _to_box_frame(boxes, centres)  # (..., K, 2)
    half = np.broadcast_to((boxes[:, None] if per_stage else boxes)[..., 2:4], local.shape)
    middle = (boxes[:, None] if per_stage else boxes)[..., :2]
    q = np.clip(local, -half, half)
    d = local - q
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    n = np.divide(d, dist, out=np.zeros_like(d), where=dist > 1e-9)
    inside = dist[..., 0] <= 1e-9
    if np.any(inside):
        # Penetration depth to each of the four faces; push out through the nearest one.
        depth = half - np.abs(local)  # (..., K, 2) >= 0 inside
        axis = np.argmin(depth, axis=-1)  # 0: x face, 1: y face
        sign = np.where(np.take_along_axis(local, axis[..., None], -1)[..., 0] >= 0, 1.0, -1.0)
        n_in = np.zeros_like(d)
        np.put_along_axis(n_in, axis[..., None], sign[..., None], -1)
        q_in = np.where(n_in != 0, n_in * half, local)
        n = np.where(inside[..., None], n_in, n)
        q = np.where(inside[..., None], q_in, q)
    n_world = _rotate(n, cs)
    q_world = _rotate(q, cs) + middle
    b = np.sum(n_world * q_world, axis=-1) + clearance
    return np.concatenate([n_world, b[..., None]], axis=-1)


def disc_centres_numpy(xs: np.ndarray, offsets: tuple[float, ...]) -> np.ndarray:
    """Disc centres (P, n_discs, 2) of poses ``xs`` (P, >=3), m."""
    xs = np.asarray(xs, float).reshape(-1, xs.shape[-1])
    a = np.asarray(offsets, float)[None, :]
    cx = xs[:, :1] + a * np.cos(xs[:, 2:3])
    cy = xs[:, 1:2] + a * np.sin(xs[:, 2:3])
    return np.stack([cx, cy], axis=-1)


def halfplane_rows(params: Any, k: int, context: BuildContext, n_boxes: int | None = None) -> Any:
    """The (n_discs * n_boxes, 3) SX block of a half-plane parameter for stage k >= 1.

    The parameter (``halfplanes``, or the traffic's ``traffic_planes`` with its own
    ``n_boxes``: :mod:`mpc.traffic`) holds ``[nx, ny, b]`` for stages 1..N, discs and boxes,
    row-major (stage, disc, box, component) as :func:`separating_halfplanes` lays it out.
    """
    n_boxes = context.n_boxes if n_boxes is None else n_boxes
    per_stage = len(context.disc_offsets) * n_boxes * 3
    block = params[(k - 1) * per_stage : k * per_stage]
    return ca.reshape(block, 3, per_stage // 3).T  # column-major reshape of row-major triples


def plane_rows(planes: Any, x: Any, offsets: tuple[float, ...], n_boxes: int, slack: Any) -> Any:
    """Constraint rows ``n . c_j(x) - b (+ slack) >= 0`` for every disc j and box of one
    stage: ``planes`` is the stage's (n_discs * n_boxes, 3) block (:func:`halfplane_rows`)."""
    rows = []
    for j, (cx, cy) in enumerate(disc_centres_expr(x, offsets)):
        for b in range(n_boxes):
            r = j * n_boxes + b
            g = planes[r, 0] * cx + planes[r, 1] * cy - planes[r, 2]
            rows.append(g + slack[0] if slack is not None else g)
    return ca.vertcat(*rows)


def nearest_boxes(boxes: np.ndarray, points: np.ndarray, n: int) -> np.ndarray:
    """The ``n`` boxes nearest to a set of points (e.g. the previous plan), padded far away.

    Parameters
    ----------
    boxes : (M, 5) or (M, 4) array
        As :func:`separating_halfplanes` takes them.
    points : (P, 2) array, m
    n : int

    Returns
    -------
    (n, 5) array, ordered by distance; unused rows are :data:`FAR_BOX`.
    """
    boxes = _oriented(boxes)
    points = np.asarray(points, float).reshape(-1, 2)
    out = np.tile(FAR_BOX, (n, 1))
    if len(boxes) == 0 or n == 0:
        return out
    # Exact distance from each point to each box (in the box's frame).
    local, _ = _to_box_frame(boxes, points)  # (P, M, 2)
    gap = np.maximum(np.abs(local) - boxes[:, 2:4], 0.0)
    dist = np.hypot(gap[..., 0], gap[..., 1]).min(axis=0)
    order = np.argsort(dist, kind="stable")[:n]
    out[: len(order)] = boxes[order]
    return out


# ---------------------------------------------------------------------------- constraints


class ConstraintTerm:
    """Base of constraints: expressions per stage, numeric bounds per solve.

    ``stage(s, slack)`` is called once per stage k = 0..N while the NLP is built (``s.u`` is
    None at k = N; ``slack`` is None at k = 0 and when ``n_slack`` is 0) and returns a column
    of expressions or None; ``bounds(k, n)`` gives the lower and upper bounds of the ``n``
    rows of stage k (fixed once the NLP is built). ``variable_bounds`` may tighten the state
    bounds of one solve in place.
    """

    name: ClassVar[str] = ""

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return ()

    def n_slack(self, context: BuildContext) -> int:
        """Slack variables this constraint adds per predicted state x_1..x_N."""
        return 0

    def stage(self, s: StageSymbols, slack: Any) -> Any:
        return None

    def bounds(self, k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(n), np.full(n, np.inf)

    def slack_cost(self, slack: Any) -> Any:
        return 0

    def variable_bounds(self, inputs: StepInputs, lbx: np.ndarray, ubx: np.ndarray) -> None:
        """Adjust the state bounds (N+1, 6) in place (index 0 is the fixed initial state)."""

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return {}


@dataclass
class RateLimits(ConstraintTerm):
    """``|tau_k - tau_{k-1}|_i <= rate_i * dt`` for k = 0..N-1, ``tau_{-1}`` = previous command.

    Parameters
    ----------
    rate : (3,) floats
        N/s, N/s, N m/s.
    """

    rate: tuple[float, float, float]
    name: ClassVar[str] = "rate_limits"

    def __post_init__(self) -> None:
        if len(self.rate) != 3 or not all(math.isfinite(r) and r > 0 for r in self.rate):
            raise ConfigurationError(f"tau_rate_max must be 3 positive numbers, got {self.rate}")

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("tau_prev", 3),)

    def stage(self, s: StageSymbols, slack: Any) -> Any:
        if s.u is None:
            return None
        # Scaled by dt here, so the bounds are the rates themselves.
        return (s.u - s.u_prev) / s.context.dt

    def bounds(self, k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        hi = np.asarray(self.rate, dtype=float)
        return -hi, hi


@dataclass
class SpeedLimits(ConstraintTerm):
    """Bounds on the predicted body velocities: |u| <= u_max (backwards: u_back_max),
    |v| <= v_max, |r| <= r_max; widened to the measured value where that exceeds them."""

    u_max: float = 0.4  # m/s ahead
    u_back_max: float = 0.2  # m/s astern
    v_max: float = 0.2  # m/s sideways
    r_max: float = 0.15  # rad/s
    name: ClassVar[str] = "speed_limits"

    def __post_init__(self) -> None:
        for key in ("u_max", "u_back_max", "v_max", "r_max"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigurationError(f"speed limit {key} must be > 0, got {value!r}")

    def variable_bounds(self, inputs: StepInputs, lbx: np.ndarray, ubx: np.ndarray) -> None:
        u, v, r = (float(a) for a in inputs.state[3:6])
        hi = np.array([max(self.u_max, u), max(self.v_max, v), max(self.r_max, r)])
        lo = np.array([min(-self.u_back_max, u), min(-self.v_max, v), min(-self.r_max, r)])
        lbx[1:, 3:6] = np.maximum(lbx[1:, 3:6], lo)
        ubx[1:, 3:6] = np.minimum(ubx[1:, 3:6], hi)


@dataclass
class CollisionAvoidance(ConstraintTerm):
    """Hull discs stay on the free side of separating half-planes at x_1..x_N.

    The half-planes (parameter ``halfplanes``, see :func:`separating_halfplanes`) already
    include the disc radius and the margin; the controller computes them every step from the
    reference trajectory and the ``n_boxes`` nearest obstacle boxes.

    Parameters
    ----------
    mode : "soft" or "hard"
    slack_l1, slack_l2 : float
        Penalty on the slack (m): ``slack_l1 * s + slack_l2 * s^2`` per stage. An L1 weight
        above the largest multiplier makes the soft form exact whenever the hard one is
        feasible; with ``slack_l1 = 0`` the controller leaves the slack unbounded (see
        :class:`mpc.config.ConstraintConfig`).
    """

    mode: str = "soft"
    slack_l1: float = 0.0
    slack_l2: float = 1.0e4
    name: ClassVar[str] = "collision"

    def __post_init__(self) -> None:
        if self.mode not in ("soft", "hard"):
            raise ConfigurationError(
                f"{self.name} mode must be 'soft' or 'hard', got {self.mode!r}"
            )
        for key in ("slack_l1", "slack_l2"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigurationError(f"{self.name} {key} must be >= 0, got {value!r}")

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (halfplane_param(context),)

    def n_slack(self, context: BuildContext) -> int:
        return 1 if self.mode == "soft" else 0

    def stage(self, s: StageSymbols, slack: Any) -> Any:
        if s.k == 0:
            return None  # x_0 is measured, not decided
        ctx = s.context
        planes = halfplane_rows(s.params["halfplanes"], s.k, ctx)
        return plane_rows(planes, s.x, ctx.disc_offsets, ctx.n_boxes, slack)

    def slack_cost(self, slack: Any) -> Any:
        return self.slack_l1 * slack[0] + self.slack_l2 * slack[0] ** 2

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return halfplane_values(inputs)


def halfplane_values(inputs: StepInputs) -> dict[str, np.ndarray]:
    """The ``halfplanes`` parameter of this step: separating half-planes between the hull's
    discs at the reference states x_1..x_N and the nearest obstacle boxes (clearance: the
    discs' radius plus the context's margin). Computed once a step, whichever owner asks
    first (the collision constraint, the clearance term)."""
    planes = inputs.memo.get("halfplanes")
    if planes is None:
        ctx, ref = inputs.context, inputs.reference
        boxes = nearest_boxes(inputs.boxes, ref[:, :2], ctx.n_boxes)
        centres = disc_centres_numpy(ref[1:], ctx.disc_offsets)  # (N, discs, 2)
        clearance = ctx.disc_radius + ctx.margin
        planes = separating_halfplanes(boxes, centres, clearance).reshape(-1)  # (N, discs, K, 3)
        inputs.memo["halfplanes"] = planes
    return {"halfplanes": planes}


def halfplane_param(context: BuildContext) -> Param:
    """The ``halfplanes`` parameter: [nx, ny, b] per stage 1..N, disc and box."""
    return Param("halfplanes", 3 * context.horizon * len(context.disc_offsets) * context.n_boxes)
