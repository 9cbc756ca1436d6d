"""Cost terms of the NMPC: each an object that contributes stage and terminal expressions.

A term (rockit's ``add_objective``, do-mpc's stage/terminal terms) declares the run-time
parameters it needs (:class:`mpc.problem.Param`), returns an *unweighted* stage expression
``l(x_k, u_k, u_{k-1})`` and/or a terminal expression ``V_f(x_N)``, and never sees the solver.
The NMPC (:mod:`mpc.controller`) multiplies each term by its own weight, which is a solver
parameter, and sums:

    J = sum_terms w_i g_i(t) [ sum_{k=0}^{N-1} dt l_i(x_k, u_k, u_{k-1}) + V_f,i(x_N) ]

so weights are "per second" for stage terms and changing one never rebuilds the solver.
``g_i(t)`` is an optional activation (gate) in [0, 1] computed outside the solver from the
vessel's current distance to the docking target (``active_within``): a term that matters only
for the final approach (goal pose, terminal velocity) is off in the waterway and ramps in
smoothly as the vessel comes near; the gate is constant over one solve, so the NLP stays smooth.

Terms are registered by name in :data:`TERMS`; :func:`build_term` makes one from a name and
options (unknown names or options raise :class:`~asv.errors.ConfigurationError`).

Names (see each class): ``learned_reward``, ``soft_value``, ``goal_pose``, ``cost_to_go``,
``effort``, ``smoothness``, ``clearance``, ``heading_alignment``, ``velocity``, ``slow_zone``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from shapely.geometry import Point

from asv.errors import ConfigurationError
from mpc.constraints import disc_centres_expr, halfplane_param, halfplane_rows, halfplane_values
from mpc.field import field_expr, outside_penalty_expr
from mpc.problem import BuildContext, FieldUse, Param, StageSymbols, StepInputs

__all__ = [
    "TERMS",
    "Clearance",
    "CostTerm",
    "CostToGo",
    "Effort",
    "GoalPose",
    "HeadingAlignment",
    "LearnedReward",
    "SlowZone",
    "Smoothness",
    "SoftValueTerminal",
    "Velocity",
    "build_term",
    "gate_value",
    "term_names",
]


def gate_value(distance: float, active_within: float | None, ramp: float) -> float:
    """Activation in [0, 1] of a term for the vessel's current distance to the target.

    1 within ``active_within - ramp`` metres, 0 beyond ``active_within``, a smoothstep
    (C1) between; always 1 when ``active_within`` is None.
    """
    if active_within is None:
        return 1.0
    inner = active_within - ramp
    if distance <= inner:
        return 1.0
    if distance >= active_within:
        return 0.0
    s = (active_within - distance) / ramp
    return float(s * s * (3.0 - 2.0 * s))


def _finite(name: str, value: Any, minimum: float | None = 0.0, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigurationError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigurationError(f"{name} must be finite, got {value}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        rel = ">" if strict else ">="
        raise ConfigurationError(f"{name} must be {rel} {minimum}, got {value}")
    return value


@dataclass(frozen=True)
class CostTerm:
    """Base of all cost terms: options are the dataclass fields, validated on construction.

    Parameters
    ----------
    active_within : float or None
        If set, the term is active only near the docking target: its weight is multiplied by
        :func:`gate_value` of the vessel's current distance to the target (m), 1 inside
        ``active_within - ramp``, 0 beyond ``active_within``.
    ramp : float
        Width of the activation ramp, m (> 0).
    """

    name: ClassVar[str] = ""
    #: Which maps the term reads ("reward", "value"): the controller runs the reward model
    #: only when some term needs one.
    maps: ClassVar[tuple[str, ...]] = ()
    active_within: float | None = None
    ramp: float = 0.5

    def __post_init__(self) -> None:
        if self.active_within is not None:
            _finite(f"{self.name}.active_within", self.active_within, 0.0, strict=True)
        _finite(f"{self.name}.ramp", self.ramp, 0.0, strict=True)
        if self.active_within is not None and self.ramp > self.active_within:
            raise ConfigurationError(
                f"{self.name}.ramp ({self.ramp} m) must not exceed active_within "
                f"({self.active_within} m)"
            )

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        """Run-time parameters this term needs (see :class:`mpc.problem.StepInputs`)."""
        return ()

    def stage(self, s: StageSymbols) -> Any:
        """Unweighted stage cost at stage ``s.k`` (0..N-1), or None."""
        return None

    def terminal(self, s: StageSymbols) -> Any:
        """Unweighted terminal cost at x_N, or None."""
        return None

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        """Values of the parameters this term declares (see :class:`mpc.problem.StepInputs`:
        the prediction model's and the maps' come from the controller); none by default."""
        return {}

    def field_uses(self, context: BuildContext) -> tuple[FieldUse, ...]:
        """Where this term's cost is ``-R`` of a learned field (:class:`mpc.problem.FieldUse`;
        its ``weight`` is set by :func:`mpc.problem.build_nlp`); none by default."""
        return ()

    def gate(self, inputs: StepInputs) -> float:
        """Weight multiplier for this step (see ``active_within``)."""
        if self.active_within is None:
            return 1.0
        tx, ty, _ = inputs.scenario.target
        d = math.hypot(float(inputs.state[0]) - tx, float(inputs.state[1]) - ty)
        return gate_value(d, self.active_within, self.ramp)

    def options(self) -> dict[str, Any]:
        """The term's options as a plain dict (for summaries and config round trips)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


# --------------------------------------------------------------------------- learned terms


def _field_params(grid: Any, kind: str) -> tuple[Param, ...]:
    if grid is None:
        raise ConfigurationError(f"the {kind} field needs a field grid in the build context")
    return (Param(f"{kind}_coeffs", grid.n_x * grid.n_y), Param(f"{kind}_centre", 2))


def _field_cost(s: StageSymbols, grid: Any, coeffs: str, centre: str, outside: float) -> Any:
    if grid is None:
        raise ConfigurationError(f"{coeffs}: the build context has no field grid")
    c_vec = s.params[coeffs]
    c_mat = ca.reshape(c_vec, grid.n_y, grid.n_x)
    ctr = s.params[centre]
    px, py = s.x[0] - ctr[0], s.x[1] - ctr[1]
    return -field_expr(px, py, c_mat, grid) + outside_penalty_expr(px, py, grid, outside)


@dataclass(frozen=True)
class LearnedReward(CostTerm):
    """Stage cost ``-R~(x, y) + outside penalty``: the learned reward map as a smooth field.

    ``R~`` is the C2 cubic B-spline (:mod:`mpc.field`) fitted at every control step to the
    *normalised* reward map ``(R - R(vessel cell)) / spread(R)``, where ``spread`` is the
    5-95 % inter-percentile range of the map (floored), so ``R~`` is 0 at the vessel and of
    order 1 across the map whatever the network's scale. Outside the 4 m map window the field
    continues linearly (C1) and ``outside_weight * distance_outside^2`` pulls back in.

    Parameters: ``reward_coeffs``, ``reward_centre``.
    """

    name: ClassVar[str] = "learned_reward"
    maps: ClassVar[tuple[str, ...]] = ("reward",)
    outside_weight: float = 5.0  # per m^2, penalty beyond the spline window

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("learned_reward.outside_weight", self.outside_weight)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return _field_params(context.reward_grid, "reward")

    def stage(self, s: StageSymbols) -> Any:
        grid = s.context.reward_grid
        return _field_cost(s, grid, "reward_coeffs", "reward_centre", self.outside_weight)

    def field_uses(self, context: BuildContext) -> tuple[FieldUse, ...]:
        stages = tuple(range(context.horizon))
        return (FieldUse("reward", stages, context.dt, context.reward_grid),)


@dataclass(frozen=True)
class SoftValueTerminal(CostTerm):
    """Terminal cost ``-V~(x_N, y_N) + outside penalty`` from the soft value map.

    The MaxEnt soft value ``V_K`` (K moves to go) carries the goal beyond the horizon. It is
    a log-partition value with large magnitudes, so the field is fitted to
    ``(V - V(vessel cell)) / spread(V)`` (same normalisation as :class:`LearnedReward`).

    Parameters: ``value_coeffs``, ``value_centre``.
    """

    name: ClassVar[str] = "soft_value"
    maps: ClassVar[tuple[str, ...]] = ("value",)
    outside_weight: float = 5.0  # per m^2

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("soft_value.outside_weight", self.outside_weight)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return _field_params(context.value_grid, "value")

    def terminal(self, s: StageSymbols) -> Any:
        grid = s.context.value_grid
        return _field_cost(s, grid, "value_coeffs", "value_centre", self.outside_weight)

    def field_uses(self, context: BuildContext) -> tuple[FieldUse, ...]:
        return (FieldUse("value", (context.horizon,), 1.0, context.value_grid),)


# ------------------------------------------------------------------------- geometric terms


def _target_values(inputs: StepInputs) -> dict[str, np.ndarray]:
    """The ``target`` parameter: the scenario's docking pose x, y m, psi rad."""
    return {"target": np.asarray(inputs.scenario.target, dtype=float)}


def _pseudo_huber(d2: Any, delta: float) -> Any:
    """``delta^2 (sqrt(1 + d^2 / delta^2) - 1)``: ``d^2 / 2`` near 0, ``delta |d|`` far away."""
    return delta * delta * (ca.sqrt(1.0 + d2 / (delta * delta)) - 1.0)


@dataclass(frozen=True)
class GoalPose(CostTerm):
    """Position and heading error to the docking target.

    ``l = pseudo_huber(|p - p_t|; delta) + heading_weight (1 - cos(psi - psi_t))``

    The pseudo-Huber position cost is ``d^2 / 2`` within ``delta`` of the target and grows
    like ``delta d`` beyond, so a distant goal pulls with a bounded force instead of
    saturating every thruster. Stage and terminal (times ``terminal_factor``) by default.

    Parameters: ``target``.
    """

    name: ClassVar[str] = "goal_pose"
    delta: float = 0.5  # m
    heading_weight: float = 0.5  # per (1 - cos) unit, relative to the position cost
    terminal_factor: float = 5.0  # terminal cost = terminal_factor * stage cost at x_N
    stage_cost: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("goal_pose.delta", self.delta, 0.0, strict=True)
        _finite("goal_pose.heading_weight", self.heading_weight)
        _finite("goal_pose.terminal_factor", self.terminal_factor)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("target", 3),)

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return _target_values(inputs)

    def _cost(self, s: StageSymbols) -> Any:
        tgt = s.params["target"]
        d2 = (s.x[0] - tgt[0]) ** 2 + (s.x[1] - tgt[1]) ** 2
        return _pseudo_huber(d2, self.delta) + self.heading_weight * (1 - ca.cos(s.x[2] - tgt[2]))

    def stage(self, s: StageSymbols) -> Any:
        return self._cost(s) if self.stage_cost else None

    def terminal(self, s: StageSymbols) -> Any:
        return self.terminal_factor * self._cost(s) if self.terminal_factor else None


@dataclass(frozen=True)
class CostToGo(CostTerm):
    """Pull along the shortest free-water path to the target, everywhere (no local minimum).

    ``l = pseudo_huber(|p - w|; delta)``, ``w`` a waypoint on the shortest path from the
    vessel's current position to the target (:meth:`mpc.cost_to_go.GeodesicMap.waypoint`:
    at most ``lookahead`` m of path ahead, its chord from the vessel in free water; the
    target itself at the end), fixed over one solve. Plus the path length from ``w`` on, a
    constant of the solve, this is the distance to go, whose only stationary point is the
    target: at rest anywhere else the waypoint lies in a direction the vessel can move, so
    the cost always pulls (``goal_pose``'s straight distance pulls into the pier from the
    bay beside the goal). Stage and terminal (times ``terminal_factor``).

    Parameters: ``waypoint`` (2), computed in :meth:`values` from the measured position; the
    distance map is built once per scenario (lattice ``resolution``, cells with at least
    ``inflate`` m clearance where it can, cells down to ``min_clearance`` at ten times the
    length: :class:`mpc.cost_to_go.GeodesicMap`). ``inflate`` None (the default) is the radius
    of the circle that holds the scenario's hull: the route keeps to water where the vessel can
    turn at any heading, the free space the expert plans in less its safety margin, and uses
    narrower water only to get out of a tight spot. A route through any water with 0.3 m
    clearance took gaps the expert never uses (between a pontoon and the quay in a varied
    scenario, where the learned reward, taught by the expert, pulled the other way and the
    vessel stalled for 270 s).

    ``rules = true`` routes by the harbour rules (:mod:`asv.rules`, the defaults), written
    down by hand: a metre in the wrong half of the waterway where the lane applies costs
    ``1 + lane_weight`` metres (the lane cost of the rules expert,
    :class:`asv.expert_rules.LaneCost`), and water less than the rules' vessel clearance
    beyond ``inflate`` from a moored, alongside or anchored hull costs ten times its length.

    ``learned_route`` (a shipped route name, ``"route-rules"`` or ``"route-expert"``, or a
    route model file: :mod:`irl.route`) routes by a cost learned from demonstrations over the
    whole basin instead: a metre costs the learned cost per metre there over its least value
    in the basin. It excludes ``rules``.
    """

    name: ClassVar[str] = "cost_to_go"
    delta: float = 0.5  # m
    lookahead: float = 1.5  # m of path
    terminal_factor: float = 2.0
    resolution: float = 0.1  # m
    inflate: float | None = None  # m; None: the hull's circumscribed radius
    min_clearance: float = 0.3  # m, the narrowest water the route may use to get out
    rules: bool = False  # route by the harbour rules' lane and vessel clearance
    lane_weight: float = 5.0  # with rules: extra cost per m in the wrong half
    learned_route: str = ""  # a route model (irl.route): its learned cost instead of length

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.rules, bool):
            raise ConfigurationError(f"cost_to_go.rules must be true or false, got {self.rules!r}")
        if not isinstance(self.learned_route, str):
            raise ConfigurationError(
                f"cost_to_go.learned_route must be a route name or file, got {self.learned_route!r}"
            )
        if self.learned_route:
            if self.rules:
                raise ConfigurationError(
                    "cost_to_go: learned_route and rules = true exclude each other (one route)"
                )
            _route_model(self.learned_route)  # a bad file fails here, when the variant is read
        _finite("cost_to_go.lane_weight", self.lane_weight)
        if self.lane_weight > 100:
            raise ConfigurationError(
                f"cost_to_go.lane_weight must be <= 100, got {self.lane_weight}"
            )
        _finite("cost_to_go.delta", self.delta, 0.0, strict=True)
        _finite("cost_to_go.lookahead", self.lookahead, 0.0, strict=True)
        _finite("cost_to_go.terminal_factor", self.terminal_factor)
        _finite("cost_to_go.resolution", self.resolution, 0.0, strict=True)
        if self.inflate is not None:
            _finite("cost_to_go.inflate", self.inflate, 0.0, strict=True)
        _finite("cost_to_go.min_clearance", self.min_clearance, 0.0, strict=True)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("waypoint", 2),)

    def _cost(self, s: StageSymbols) -> Any:
        w = s.params["waypoint"]
        return _pseudo_huber((s.x[0] - w[0]) ** 2 + (s.x[1] - w[1]) ** 2, self.delta)

    def stage(self, s: StageSymbols) -> Any:
        return self._cost(s)

    def terminal(self, s: StageSymbols) -> Any:
        return self.terminal_factor * self._cost(s) if self.terminal_factor else None

    def geodesic_map(self, scenario: Any) -> Any:
        """The distance map of ``scenario`` (built on first use, one scenario kept)."""
        from asv.planner import footprint_radius  # noqa: PLC0415
        from mpc.cost_to_go import GeodesicMap  # noqa: PLC0415 - scipy and the planner

        cached = _GEODESIC_CACHE.get(self)
        if cached is None or cached.scenario is not scenario:
            inflate = self.inflate
            if inflate is None:
                inflate = footprint_radius(scenario.vessel_length, scenario.vessel_beam)
            factor = None
            if self.rules:
                factor = self._rules_factor(scenario, inflate)
            elif self.learned_route:
                factor = self._learned_factor(scenario)
            # Narrow water (less than the hull's radius) is what the vessel can hardly fly;
            # the rules are preferences. It stays ten times dearer than the dearest
            # rule-weighted water, or a short gap between buoys would beat a long stretch near
            # a vessel (a route the NMPC could not follow: it stalled by the buoys).
            tight = 10.0 if factor is None else 10.0 * float(np.max(factor))
            cached = GeodesicMap(
                scenario,
                self.resolution,
                inflate,
                min(self.min_clearance, inflate),
                tight_cost=tight,
                cell_factor=factor,
            )
            _GEODESIC_CACHE[self] = cached
        return cached

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        x, y = float(inputs.state[0]), float(inputs.state[1])
        return {"waypoint": self.geodesic_map(inputs.scenario).waypoint(x, y, self.lookahead)}

    def _learned_factor(self, scenario: Any) -> np.ndarray:
        """Per-cell length factor of the learned route: its cost per metre over the least."""
        from asv.planner import ClearanceField  # noqa: PLC0415
        from irl.route import route_features  # noqa: PLC0415

        xx, yy = ClearanceField(scenario, self.resolution).lattice_points()
        cost = _route_model(self.learned_route).cost(route_features(scenario, xx, yy))
        return cost / float(np.min(cost))

    def _rules_factor(self, scenario: Any, inflate: float) -> np.ndarray:
        """Per-cell length factor of the rules' route on the clearance field's lattice."""
        import shapely  # noqa: PLC0415

        from asv.expert_rules import LaneCost, RulesPlanning  # noqa: PLC0415 - OMPL
        from asv.planner import ClearanceField  # noqa: PLC0415
        from asv.rules import DEFAULT_RULES, vessel_polygons  # noqa: PLC0415

        xx, yy = ClearanceField(scenario, self.resolution).lattice_points()
        planning = RulesPlanning(lane_weight=self.lane_weight, resolution_m=self.resolution)
        factor = 1.0 + self.lane_weight * LaneCost(scenario, DEFAULT_RULES, planning).density(
            xx, yy
        )
        vessels = vessel_polygons(scenario)
        if vessels and DEFAULT_RULES.clearance.enabled:
            near = shapely.distance(shapely.union_all(vessels), shapely.points(xx, yy))
            keep = inflate + DEFAULT_RULES.clearance.vessels_m
            factor = np.where(near < keep, 10.0 * factor, factor)
        return factor


#: The distance map of the scenario each cost_to_go term last saw (a frozen term cannot hold it).
_GEODESIC_CACHE: dict[CostToGo, Any] = {}


@dataclass(frozen=True)
class HeadingAlignment(CostTerm):
    """Bow towards the goal while travelling, along the bay axis on the final approach.

    ``l = 1 - (cos psi, sin psi) . a / |a|`` with the reference direction
    ``a = (p_t - p) + blend_length (cos psi_t, sin psi_t)``: far from the target ``a`` points
    at it (the fully actuated hull should travel bow first: sway is ~30 times more damped
    than surge), within about ``blend_length`` it turns into the bay axis (the docking
    heading). ``|a|`` is smoothed by ``1e-6`` m^2 so the term stays finite everywhere.

    Parameters: ``target``.
    """

    name: ClassVar[str] = "heading_alignment"
    blend_length: float = 1.0  # m
    terminal_factor: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("heading_alignment.blend_length", self.blend_length)
        _finite("heading_alignment.terminal_factor", self.terminal_factor)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("target", 3),)

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return _target_values(inputs)

    def _cost(self, s: StageSymbols) -> Any:
        tgt = s.params["target"]
        ax = tgt[0] - s.x[0] + self.blend_length * ca.cos(tgt[2])
        ay = tgt[1] - s.x[1] + self.blend_length * ca.sin(tgt[2])
        norm = ca.sqrt(ax * ax + ay * ay + 1e-6)
        return 1.0 - (ca.cos(s.x[2]) * ax + ca.sin(s.x[2]) * ay) / norm

    def stage(self, s: StageSymbols) -> Any:
        return self._cost(s)

    def terminal(self, s: StageSymbols) -> Any:
        return self.terminal_factor * self._cost(s) if self.terminal_factor else None


@dataclass(frozen=True)
class Velocity(CostTerm):
    """Quadratic penalty on the body velocities, ``sum_i (nu_i / scale_i)^2``.

    With ``terminal_factor > 0`` and ``stage_cost = False`` it is a terminal velocity penalty
    (the vessel must come to rest in the bay: docking needs |(u, v)| < 0.05 m/s).
    ``scale`` = (u m/s, v m/s, r rad/s) sets what counts as "one unit" per component; a small
    sway scale discourages crabbing.
    """

    name: ClassVar[str] = "velocity"
    scale: tuple[float, float, float] = (0.1, 0.1, 0.1)
    stage_cost: bool = True
    terminal_factor: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        scale = tuple(self.scale) if isinstance(self.scale, list | tuple) else None
        if scale is None or len(scale) != 3:
            raise ConfigurationError(f"velocity.scale must be 3 numbers, got {self.scale!r}")
        for i, v in enumerate(scale):
            _finite(f"velocity.scale[{i}]", v, 0.0, strict=True)
        object.__setattr__(self, "scale", tuple(float(v) for v in scale))
        _finite("velocity.terminal_factor", self.terminal_factor)

    def _cost(self, s: StageSymbols) -> Any:
        return sum((s.x[3 + i] / self.scale[i]) ** 2 for i in range(3))

    def stage(self, s: StageSymbols) -> Any:
        return self._cost(s) if self.stage_cost else None

    def terminal(self, s: StageSymbols) -> Any:
        return self.terminal_factor * self._cost(s) if self.terminal_factor else None


@dataclass(frozen=True)
class Effort(CostTerm):
    """Control effort ``sum_i (tau_i / tau_max_i)^2`` (dimensionless; 3 at full thrust)."""

    name: ClassVar[str] = "effort"

    def stage(self, s: StageSymbols) -> Any:
        tm = s.context.tau_max
        return sum((s.u[i] / tm[i]) ** 2 for i in range(3))


@dataclass(frozen=True)
class Smoothness(CostTerm):
    """Change of the control between steps, ``sum_i ((tau_k - tau_{k-1})_i / tau_max_i)^2``.

    At stage 0 the previous control is the parameter ``tau_prev``, the force commanded at the
    last control step, so the plan cannot jump away from what the thrusters are doing.
    """

    name: ClassVar[str] = "smoothness"

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("tau_prev", 3),)

    def stage(self, s: StageSymbols) -> Any:
        tm = s.context.tau_max
        return sum(((s.u[i] - s.u_prev[i]) / tm[i]) ** 2 for i in range(3))


@dataclass(frozen=True)
class Clearance(CostTerm):
    """Smooth penalty on coming closer than ``distance`` to the known obstacles.

    ``l = sum_{discs, boxes} hinge(distance - d)^2 / distance^2``, with ``d`` the distance of
    a hull-covering disc (beyond the collision constraint's radius and margin) to the
    separating half-plane of an obstacle box (:func:`mpc.constraints.separating_halfplanes`,
    the same planes as the collision constraint) and ``hinge(z) = (z + sqrt(z^2 + eps^2)) / 2``
    a smooth ``max(z, 0)``. About 0 beyond ``distance``, 1 per disc and box at the constraint.
    Evaluated at x_1..x_N (x_0 is fixed).

    Parameters: ``halfplanes``.
    """

    name: ClassVar[str] = "clearance"
    distance: float = 0.3  # m beyond the collision constraint at which the penalty starts
    eps: float = 0.02  # m, smoothing of the hinge

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("clearance.distance", self.distance, 0.0, strict=True)
        _finite("clearance.eps", self.eps, 0.0, strict=True)

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (halfplane_param(context),)

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return halfplane_values(inputs)

    def _cost(self, s: StageSymbols) -> Any:
        ctx = s.context
        planes = halfplane_rows(s.params["halfplanes"], s.k, ctx)
        total = 0
        for j, (cx, cy) in enumerate(disc_centres_expr(s.x, ctx.disc_offsets)):
            for b in range(ctx.n_boxes):
                r = j * ctx.n_boxes + b
                d = planes[r, 0] * cx + planes[r, 1] * cy - planes[r, 2]
                z = self.distance - d
                hinge = 0.5 * (z + ca.sqrt(z * z + self.eps * self.eps))
                total = total + hinge * hinge
        return total / (self.distance * self.distance)

    def stage(self, s: StageSymbols) -> Any:
        # Stage k's cost at x_k is constant for k = 0; the planes exist for k = 1..N.
        return None if s.k == 0 else self._cost(s)

    def terminal(self, s: StageSymbols) -> Any:
        return self._cost(s)


@dataclass(frozen=True)
class SlowZone(CostTerm):
    """The harbour rules' speed limit in the slow zones (:func:`asv.rules.slow_zone`).

    ``l = (hinge(sqrt(u^2 + v^2 + eps^2) - v_lim) / v_lim)^2`` with ``v_lim`` the rules' limit
    times ``fraction`` where the vessel is within ``lookahead`` m of a slow zone at this
    step (fixed over one solve), else a limit no vessel reaches (the term is then about 0).
    ``hinge(z) = (z + sqrt(z^2 + eps^2)) / 2`` is a smooth ``max(z, 0)``.

    ``learned_pace`` (a route model with a pace, :mod:`irl.route`: ``"route-rules"``,
    ``"route-expert"`` or a file) takes the limit from the pace learned from demonstrations
    instead of the rules: ``fraction`` x the learned pace, the least of it at the vessel and
    ``lookahead`` m ahead along its velocity, wherever that is below ``below`` x the learned
    cruise (where the demonstrators slowed down); elsewhere no limit.

    Parameters: ``speed_limit`` (1), computed in :meth:`values` from the measured position.
    """

    name: ClassVar[str] = "slow_zone"
    fraction: float = 0.85  # of the rules' limit: room for the prediction's error
    lookahead: float = 0.5  # m: slow down this far before a zone
    eps: float = 0.01  # m/s, smoothing
    learned_pace: str = ""  # a route model whose learned pace replaces the rules' limit
    below: float = 0.8  # with learned_pace: a limit only where the pace is below this x cruise

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("slow_zone.fraction", self.fraction, 0.0, strict=True)
        _finite("slow_zone.lookahead", self.lookahead)
        _finite("slow_zone.eps", self.eps, 0.0, strict=True)
        _finite("slow_zone.below", self.below, 0.0, strict=True)
        if not isinstance(self.learned_pace, str):
            raise ConfigurationError(
                f"slow_zone.learned_pace must be a route name or file, got {self.learned_pace!r}"
            )
        if self.learned_pace:
            if _route_model(self.learned_pace).pace is None:
                raise ConfigurationError(
                    f"slow_zone.learned_pace: {self.learned_pace} has no learned pace"
                )

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        return (Param("speed_limit", 1),)

    def _cost(self, s: StageSymbols) -> Any:
        limit = s.params["speed_limit"][0]
        speed = ca.sqrt(s.x[3] ** 2 + s.x[4] ** 2 + self.eps**2)
        z = speed - limit
        hinge = 0.5 * (z + ca.sqrt(z * z + self.eps**2))
        return (hinge / limit) ** 2

    def stage(self, s: StageSymbols) -> Any:
        return self._cost(s)

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        from asv.rules import DEFAULT_RULES  # noqa: PLC0415

        if self.learned_pace:
            return {"speed_limit": np.array([self._learned_limit(inputs)])}
        zone = _slow_zone_of(inputs.scenario)
        x, y = float(inputs.state[0]), float(inputs.state[1])
        near = not zone.is_empty and zone.distance(Point(x, y)) <= self.lookahead
        limit = DEFAULT_RULES.slow_zone.speed_mps * self.fraction if near else 10.0
        return {"speed_limit": np.array([limit])}

    def _learned_limit(self, inputs: StepInputs) -> float:
        from irl.route import pace_features  # noqa: PLC0415

        model = _route_model(self.learned_pace)
        x, y, psi, u, v = (float(inputs.state[k]) for k in range(5))
        speed = math.hypot(u, v)
        # Ahead along the velocity (world frame), or along the bow when at rest.
        heading = psi + math.atan2(v, u) if speed > 1e-3 else psi
        xs = np.array([x, x + self.lookahead * math.cos(heading)])
        ys = np.array([y, y + self.lookahead * math.sin(heading)])
        pace = float(np.min(model.pace_limit(pace_features(inputs.scenario, xs, ys))))
        return self.fraction * pace if pace < self.below * model.cruise else 10.0


def _route_model(name: str) -> Any:
    """The route model ``name`` (:func:`irl.route.load_route`), read once per process: the
    learned route and pace terms are frozen and cannot hold it, and the pace asks every step."""
    model = _ROUTE_MODELS.get(name)
    if model is None:
        from irl.route import load_route  # noqa: PLC0415 - floor 2, only when asked for

        model = _ROUTE_MODELS[name] = load_route(name)
    return model


_ROUTE_MODELS: dict[str, Any] = {}


def _slow_zone_of(scenario: Any) -> Any:
    """The default rules' slow zones of ``scenario`` (the last scenario's kept)."""
    from asv.rules import DEFAULT_RULES, slow_zone  # noqa: PLC0415

    cached = _SLOW_ZONE_CACHE.get("zone")
    if cached is None or cached[0] is not scenario:
        cached = (scenario, slow_zone(scenario, DEFAULT_RULES.slow_zone))
        _SLOW_ZONE_CACHE["zone"] = cached
    return cached[1]


_SLOW_ZONE_CACHE: dict[str, Any] = {}


#: Registered cost terms by name.
TERMS: dict[str, type[CostTerm]] = {
    cls.name: cls
    for cls in (
        LearnedReward,
        SoftValueTerminal,
        GoalPose,
        CostToGo,
        HeadingAlignment,
        Velocity,
        Effort,
        Smoothness,
        Clearance,
        SlowZone,
    )
}


def term_names() -> list[str]:
    """Names of the registered cost terms, sorted."""
    return sorted(TERMS)


def build_term(name: str, options: Mapping[str, Any] | None = None) -> CostTerm:
    """A cost term by registry name with keyword options.

    Raises
    ------
    ConfigurationError
        Unknown term name (the message lists the known ones), unknown option (lists the
        term's options) or an invalid option value.
    """
    if name not in TERMS:
        raise ConfigurationError(f"unknown cost term {name!r}; known: {', '.join(term_names())}")
    cls = TERMS[name]
    options = dict(options or {})
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigurationError(
            f"cost term {name!r} has no option(s) {unknown}; its options: {sorted(known)}"
        )
    return cls(**options)
