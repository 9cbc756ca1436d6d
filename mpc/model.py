"""The NMPC's prediction model and its multiple-shooting transcription.

The discrete-time model is :meth:`asv.vessel.VesselModel.rk4_step_function`, i.e. generated
from the one symbolic definition of the dynamics that the simulator also integrates; nothing
here restates an equation of motion. The MPC knows the vessel's parameters but not what the
plant adds on purpose (thruster lag, current, gusts). What it can know of them comes from the
disturbance observer (:mod:`mpc.observer`): the NLP parameter ``disturbance`` (5,) = [world
current Vx, Vy (m/s), body force bias X, Y (N), N (N m)], held constant over the horizon and
fed to the same model's ``current`` and ``tau_ext`` inputs (zero without an observer: calm
water). Unlike the simulator's step, the prediction never wraps psi, so a predicted heading is
continuous.

Transcription (multiple shooting). The decision vector holds, stage by stage::

    w = [x_0, u_0, s_1, x_1, u_1, s_2, x_2, ..., u_{N-1}, s_N, x_N]

with states ``x_k`` (6,), controls ``u_k = tau_k`` (3,) and ``n_slack`` slack variables
``s_k`` per predicted state (``k = 1..N``; soft constraints on ``x_k`` use ``s_k``). ``x_0`` is
a decision variable fixed by its bounds to the measured state, and the defects
``x_{k+1} - F(x_k, u_k) = 0`` close the gaps. :class:`ShootingLayout` owns the indexing (and
the shift used to warm-start the next solve); :func:`transcribe` builds the symbols.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams

__all__ = [
    "NDIST",
    "NU",
    "NX",
    "BuildContext",
    "Param",
    "PredictionModel",
    "ShootingLayout",
    "StageSymbols",
    "StepInputs",
    "NlpProblem",
    "ParamLayout",
    "Transcription",
    "build_nlp",
    "shift_rows",
    "transcribe",
]

NX = 6  # state [x m, y m, psi rad, u m/s, v m/s, r rad/s]
NU = 3  # control [X N, Y N, N N m]
NDIST = 5  # disturbance [Vx m/s, Vy m/s (world current), bX N, bY N, bN N m (body force bias)]


class PredictionModel:
    """RK4 discretisation of the vessel model for the MPC.

    Parameters
    ----------
    vessel : VesselParams
        Vessel parameters (CyberShip II by default); the same object the plant is built from.
    dt : float
        Prediction step, s (> 0); the control is held constant over it.
    substeps : int
        RK4 sub-steps per prediction step (>= 1).

    Attributes
    ----------
    F : casadi.Function
        ``F(x[6], tau[3], d[5]) -> x_next[6]`` (SX) under the disturbance
        ``d = [Vx, Vy, bX, bY, bN]`` (world current m/s, body force bias N, N, N m); zeros
        are calm water without an external force.
    tau_max : ndarray (3,)
        Force limits [X N, Y N, N N m].
    """

    def __init__(self, vessel: VesselParams = CYBERSHIP_II, dt: float = 0.2, substeps: int = 1):
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"prediction dt must be a positive number of s, got {dt!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ConfigurationError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.vessel = VesselModel(vessel)
        self.dt = float(dt)
        self.substeps = int(substeps)
        full = self.vessel.rk4_step_function(self.dt, self.substeps)
        x, tau, d = ca.SX.sym("x", NX), ca.SX.sym("tau", NU), ca.SX.sym("d", NDIST)
        # The current and the force bias go into the model's own current and external-force
        # inputs. Calling the SX Function on SX symbols inlines its graph, so the NLP stays one
        # flat SX expression.
        x_next = full(x, tau, d[:2], d[2:])
        self.F = ca.Function(
            "F_mpc", [x, tau, d], [x_next], ["x", "tau", "disturbance"], ["x_next"]
        )
        self.tau_max = self.vessel.tau_max

    def __repr__(self) -> str:
        return f"PredictionModel(dt={self.dt}, substeps={self.substeps})"

    def step(
        self, x: ArrayLike, tau: ArrayLike, disturbance: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """One prediction step, numerically: (6,) state after ``dt`` (psi not wrapped) under
        ``disturbance`` (5,) (default: none)."""
        d = np.zeros(NDIST) if disturbance is None else np.asarray(disturbance, float)
        return np.asarray(self.F(np.asarray(x, float), np.asarray(tau, float), d)).reshape(NX)

    def rollout(
        self, x0: ArrayLike, taus: ArrayLike, disturbance: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """States (K+1, 6) from ``x0`` under controls ``taus`` (K, 3) and a constant
        ``disturbance`` (5,) (default: none)."""
        taus = np.asarray(taus, dtype=float).reshape(-1, NU)
        out = [np.asarray(x0, dtype=float).reshape(NX)]
        for tau in taus:
            out.append(self.step(out[-1], tau, disturbance))
        return np.array(out)


@dataclass(frozen=True)
class ShootingLayout:
    """Index bookkeeping of the multiple-shooting decision vector (see the module docstring).

    Parameters
    ----------
    horizon : int
        Number of control intervals N (>= 1).
    n_slack : int
        Slack variables per predicted state x_1..x_N (>= 0).
    """

    horizon: int
    n_slack: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 1:
            raise ConfigurationError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        if int(self.n_slack) != self.n_slack or self.n_slack < 0:
            raise ConfigurationError(f"n_slack must be an integer >= 0, got {self.n_slack!r}")

    @property
    def block(self) -> int:
        """Variables per interval: u_k, s_{k+1}, x_{k+1}."""
        return NU + self.n_slack + NX

    @property
    def size(self) -> int:
        """Length of the decision vector."""
        return NX + self.horizon * self.block

    def x_index(self, k: int) -> NDArray[np.intp]:
        """Indices (6,) of x_k, k = 0..N."""
        start = 0 if k == 0 else NX + (k - 1) * self.block + NU + self.n_slack
        return np.arange(start, start + NX)

    def u_index(self, k: int) -> NDArray[np.intp]:
        """Indices (3,) of u_k, k = 0..N-1."""
        start = NX + k * self.block
        return np.arange(start, start + NU)

    def s_index(self, k: int) -> NDArray[np.intp]:
        """Indices (n_slack,) of s_k, k = 1..N."""
        start = NX + (k - 1) * self.block + NU
        return np.arange(start, start + self.n_slack)

    def unpack(self, w: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """States (N+1, 6), controls (N, 3) and slacks (N, n_slack) of a decision vector."""
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.size != self.size:
            raise ConfigurationError(f"decision vector has {w.size} entries, expected {self.size}")
        # After x_0, the vector is N blocks of [u_k, s_{k+1}, x_{k+1}].
        blocks = w[NX:].reshape(self.horizon, self.block)
        xs = np.vstack([w[None, :NX], blocks[:, NU + self.n_slack :]])
        return xs, blocks[:, :NU].copy(), blocks[:, NU : NU + self.n_slack].copy()

    def pack(self, xs: ArrayLike, us: ArrayLike, ss: ArrayLike | None = None) -> NDArray:
        """Inverse of :meth:`unpack`; slacks default to zero."""
        xs = np.asarray(xs, dtype=float).reshape(self.horizon + 1, NX)
        us = np.asarray(us, dtype=float).reshape(self.horizon, NU)
        w = np.zeros(self.size)
        for k in range(self.horizon + 1):
            w[self.x_index(k)] = xs[k]
        for k in range(self.horizon):
            w[self.u_index(k)] = us[k]
        if ss is not None and self.n_slack:
            ss = np.asarray(ss, dtype=float).reshape(self.horizon, self.n_slack)
            for k in range(1, self.horizon + 1):
                w[self.s_index(k)] = ss[k - 1]
        return w

    def shift_matrix(self, fraction: float) -> NDArray[np.float64]:
        """Linear map that advances a decision vector by ``fraction`` of a prediction step.

        Every trajectory (states, controls, slacks) is resampled at ``t + fraction * dt`` by
        linear interpolation between neighbouring nodes, and held at its last node beyond
        the end. The MPC's step (0.2 s) may be longer than the control period (0.1 s), so the
        warm start of the next solve shifts by ``control_period / dt`` of a step, not by a
        whole one (and by more after a failed solve). The same map shifts the bound
        multipliers, which live on the same variables.

        Parameters
        ----------
        fraction : float
            Shift in prediction steps, >= 0.

        Returns
        -------
        ndarray (size, size)
        """
        if not (math.isfinite(fraction) and fraction >= 0.0):
            raise ConfigurationError(f"shift must be a number of steps >= 0, got {fraction}")
        n = self.horizon
        j, a = int(math.floor(fraction)), fraction - math.floor(fraction)
        S = np.zeros((self.size, self.size))

        def add(index_of, first: int, last: int) -> None:
            for node in range(first, last + 1):
                n0, n1 = min(node + j, last), min(node + j + 1, last)
                for r, c0, c1 in zip(index_of(node), index_of(n0), index_of(n1), strict=True):
                    S[r, c0] += 1.0 - a
                    S[r, c1] += a

        add(self.x_index, 0, n)
        add(self.u_index, 0, n - 1)
        if self.n_slack:
            add(self.s_index, 1, n)
        return S


@dataclass(frozen=True)
class Transcription:
    """Symbols of one multiple-shooting transcription (SX).

    Attributes
    ----------
    w : SX (size, 1)
        Decision vector.
    xs : list of SX (6, 1)
        x_0..x_N.
    us : list of SX (3, 1)
        u_0..u_{N-1}.
    ss : list of SX (n_slack, 1)
        s_1..s_N (empty SX when n_slack == 0).
    defects : SX (6 N, 1)
        Stacked ``x_{k+1} - F(x_k, u_k, d)`` (this sign and order let fatrop detect the
        stages), ``d`` the disturbance parameter.
    layout : ShootingLayout
    """

    w: ca.SX
    xs: list
    us: list
    ss: list
    defects: ca.SX
    layout: ShootingLayout


def transcribe(
    model: PredictionModel, layout: ShootingLayout, disturbance: Any = None
) -> Transcription:
    """Decision symbols and shooting defects for ``layout`` with ``model``'s step under the
    ``disturbance`` (an SX (5, 1) parameter; None: no disturbance)."""
    d = ca.DM.zeros(NDIST) if disturbance is None else disturbance
    w = ca.SX.sym("w", layout.size)
    xs = [w[layout.x_index(k).tolist()] for k in range(layout.horizon + 1)]
    us = [w[layout.u_index(k).tolist()] for k in range(layout.horizon)]
    ss = [w[layout.s_index(k).tolist()] for k in range(1, layout.horizon + 1)]
    defects = ca.vertcat(*[xs[k + 1] - model.F(xs[k], us[k], d) for k in range(layout.horizon)])
    return Transcription(w=w, xs=xs, us=us, ss=ss, defects=defects, layout=layout)


# --------------------------------------------------------------------------------------------
# What cost terms and constraints see: parameters they declare, the symbols of one stage at
# build time, and the numbers of one control step at run time.


@dataclass(frozen=True)
class Param:
    """A run-time parameter of the NLP, declared by a cost term or a constraint.

    Terms that declare the same ``name`` share one parameter (their sizes must agree). The
    controller provides the values of the standard names (see :class:`StepInputs`); a term
    that declares another name gives its value in ``values(inputs)``.
    """

    name: str
    size: int

    def __post_init__(self) -> None:
        if not self.name or int(self.size) != self.size or self.size < 1:
            raise ConfigurationError(f"parameter needs a name and a size >= 1, got {self!r}")


@dataclass(frozen=True)
class BuildContext:
    """What is fixed while an NLP is built (changing any of it rebuilds the solver).

    Attributes
    ----------
    horizon : int
        Control intervals N.
    dt : float
        Prediction step, s; stage costs are multiplied by it (weights are per second).
    tau_max : tuple of 3 floats
        Force limits [X N, Y N, N N m].
    disc_offsets : tuple of floats
        Body-x positions (m) of the discs that cover the hull, bow positive.
    disc_radius : float
        Radius of those discs, m.
    n_boxes : int
        Obstacle boxes (the nearest ones) given a separating half-plane per disc and stage.
    reward_grid, value_grid : mpc.field.FieldGrid or None
        Spline windows of the reward and value fields.
    """

    horizon: int
    dt: float
    tau_max: tuple[float, float, float]
    disc_offsets: tuple[float, ...]
    disc_radius: float
    n_boxes: int
    reward_grid: Any = None
    value_grid: Any = None


@dataclass(frozen=True)
class StageSymbols:
    """The symbols of one stage as a cost term or constraint sees them (SX).

    ``u`` and ``u_prev`` are None at the terminal stage (k = N). ``u_prev`` of stage 0 is the
    parameter ``tau_prev`` (the force commanded at the previous control step).
    """

    k: int
    x: ca.SX
    u: ca.SX | None
    u_prev: ca.SX | None
    params: Mapping[str, ca.SX]
    context: BuildContext

    @property
    def terminal(self) -> bool:
        return self.u is None


@dataclass
class StepInputs:
    """The numbers of one control step, from which parameter values and gates are computed.

    The controller provides the values of the standard parameter names itself: ``tau_prev``
    (3) the previous command, N, N, N m; ``disturbance`` (5) the observer's estimate of the
    world current (m/s) and body force bias (N, N, N m) that the prediction model uses (zeros
    without an observer); ``target`` (3) the docking pose x, y m, psi rad;
    ``reward_coeffs`` / ``value_coeffs`` (n_y n_x) the fitted field coefficients,
    column-major; ``reward_centre`` / ``value_centre`` (2) the world position of the maps'
    grid centre, m; ``halfplanes`` (3 N n_discs n_boxes) the separating half-planes of the
    collision constraint (:func:`mpc.constraints.separating_halfplanes`). A term that declares
    another name computes its value from these inputs in ``values(inputs)``.

    Attributes
    ----------
    t : float
        Time, s.
    state : (6,) array
        Measured state [x, y, psi, u, v, r], psi made continuous with the previous plan.
    scenario : asv.harbour.Scenario
    """

    t: float
    state: np.ndarray
    scenario: Any


# --------------------------------------------------------------------------------------------
# The assembled NLP


@dataclass(frozen=True)
class ParamLayout:
    """Where each named parameter lives in the NLP's parameter vector."""

    slices: Mapping[str, slice]
    size: int

    def pack(self, values: Mapping[str, np.ndarray]) -> NDArray[np.float64]:
        """The parameter vector from values by name; a missing name raises."""
        p = np.empty(self.size)
        for name, sl in self.slices.items():
            if name not in values:
                raise ConfigurationError(f"no value for NLP parameter {name!r}")
            v = np.asarray(values[name], dtype=float).reshape(-1)
            if v.size != sl.stop - sl.start:
                raise ConfigurationError(
                    f"parameter {name!r} needs {sl.stop - sl.start} values, got {v.size}"
                )
            p[sl] = v
        return p


@dataclass(frozen=True)
class NlpProblem:
    """A multiple-shooting NLP ready for ``casadi.nlpsol``.

    Attributes
    ----------
    w, p, f, g : casadi.SX
        Decision vector, parameter vector, objective and constraint column.
    lbg, ubg : ndarray
        Constraint bounds (fixed once built).
    layout : ShootingLayout
    params : ParamLayout
        Includes ``weights`` (one per cost term, in ``term_keys`` order).
    term_keys : tuple of str
    g_blocks : tuple of (str, tuple of (k, start, stop))
        Constraint rows by kind and stage, used to shift the constraint multipliers.
    term_costs : casadi.Function
        ``(w, p) -> (n_terms,)`` weighted cost of each term (for diagnostics and tests).
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    layout: ShootingLayout
    params: ParamLayout
    term_keys: tuple[str, ...]
    g_blocks: tuple[tuple[str, tuple[tuple[int, int, int], ...]], ...]
    term_costs: ca.Function


def declare_parameters(
    context: BuildContext, terms: Mapping[str, Any], constraints: list[Any]
) -> tuple[Any, dict[str, Any], ParamLayout]:
    """The NLP parameter vector: ``weights`` (one per term) first, then each declared name once.

    Returns the symbol ``p``, its named slices as symbols, and the layout to pack values.

    Raises
    ------
    ConfigurationError
        Two owners declare the same name with different sizes.
    """
    declared: dict[str, int] = {}
    for owner in [*terms.values(), *constraints]:
        for par in owner.parameters(context):
            if declared.setdefault(par.name, par.size) != par.size:
                raise ConfigurationError(
                    f"parameter {par.name!r} declared with sizes {declared[par.name]} and "
                    f"{par.size}"
                )
    declared.setdefault("tau_prev", NU)  # stage 0's previous control, always available
    declared.setdefault("disturbance", NDIST)  # the prediction model's, always available
    slices, offset = {}, 0
    for name, size in [("weights", len(terms)), *declared.items()]:
        slices[name] = slice(offset, offset + size)
        offset += size
    p = ca.SX.sym("p", offset)
    return p, {name: p[sl] for name, sl in slices.items()}, ParamLayout(slices, offset)


def weighted_term_costs(
    terms: Mapping[str, Any], weights: Any, stage_symbols: Any, context: BuildContext
) -> list[Any]:
    """``weight_i * (sum_k dt * stage_i(k) + terminal_i(N))`` for every term, in order.

    ``stage_symbols(k)`` gives the :class:`StageSymbols` of stage k = 0..N of a transcription.
    """
    per_term = []
    for i, term in enumerate(terms.values()):
        total = 0
        for k in range(context.horizon + 1):
            st = stage_symbols(k)
            expr = term.terminal(st) if st.terminal else term.stage(st)
            if expr is not None:
                total = total + (expr if st.terminal else context.dt * expr)
        per_term.append(weights[i] * total)
    return per_term


class RowCollector:
    """Constraint rows in order, with their bounds and the (kind, stage, rows) blocks."""

    def __init__(self) -> None:
        self._g: list[Any] = []
        self._lo: list[np.ndarray] = []
        self._hi: list[np.ndarray] = []
        self.blocks: dict[str, list[tuple[int, int, int]]] = {}
        self.row = 0

    def add(self, kind: str, k: int, expr: Any, lo: ArrayLike, hi: ArrayLike) -> None:
        """Append ``lo <= expr <= hi`` (bounds broadcast to the rows) as stage k's ``kind``."""
        n = expr.shape[0]
        self._g.append(expr)
        self._lo.append(np.broadcast_to(lo, (n,)))
        self._hi.append(np.broadcast_to(hi, (n,)))
        self.blocks.setdefault(kind, []).append((k, self.row, self.row + n))
        self.row += n

    def problem(
        self,
        w: Any,
        p: Any,
        f: Any,
        layout: Any,
        params: ParamLayout,
        terms: Mapping[str, Any],
        per_term: list[Any],
    ) -> NlpProblem:
        """The :class:`NlpProblem` of decision vector ``w``, parameters ``p``, objective ``f``
        (with its per-term parts ``per_term``) and the rows collected here."""
        return NlpProblem(
            w=w,
            p=p,
            f=f,
            g=ca.vertcat(*self._g),
            lbg=np.concatenate(self._lo).astype(float),
            ubg=np.concatenate(self._hi).astype(float),
            layout=layout,
            params=params,
            term_keys=tuple(terms),
            g_blocks=tuple((kind, tuple(v)) for kind, v in self.blocks.items()),
            term_costs=ca.Function("term_costs", [w, p], [ca.vertcat(*per_term)]),
        )


def build_nlp(
    model: PredictionModel,
    context: BuildContext,
    terms: Mapping[str, Any],
    constraints: list[Any],
) -> NlpProblem:
    """Sum cost terms and stack constraints over a multiple-shooting transcription.

    Parameters
    ----------
    model : PredictionModel
    context : BuildContext
    terms : mapping label -> cost term (see :mod:`mpc.costs`)
        Each contributes ``weight * (sum_k dt * stage_k + terminal)``, its weight the entry
        of the ``weights`` parameter at its position in the mapping.
    constraints : list of constraint objects (see :mod:`mpc.constraints`)

    Returns
    -------
    NlpProblem
    """
    if not terms:
        raise ConfigurationError("an NLP needs at least one cost term")
    p, psyms, params = declare_parameters(context, terms, constraints)
    weights = psyms["weights"]

    n_slack = sum(c.n_slack(context) for c in constraints)
    layout = ShootingLayout(context.horizon, n_slack)
    tr = transcribe(model, layout, psyms["disturbance"])

    def stage_symbols(k: int) -> StageSymbols:
        u = tr.us[k] if k < context.horizon else None
        u_prev = None if u is None else (psyms["tau_prev"] if k == 0 else tr.us[k - 1])
        return StageSymbols(k, tr.xs[k], u, u_prev, psyms, context)

    # Objective: weighted terms, then the slack penalties.
    per_term = weighted_term_costs(terms, weights, stage_symbols, context)
    f = sum(per_term[1:], per_term[0])

    # Constraints, stage by stage. Row order per stage k: the defect k -> k+1 first, then the
    # path rows of stage k; this "A B I / C D" pattern is what fatrop's structure detection
    # needs (IPOPT is indifferent).
    rows = RowCollector()
    add = rows.add
    for k in range(context.horizon + 1):
        st = stage_symbols(k)
        if not st.terminal:
            add("defect", k, tr.defects[k * NX : (k + 1) * NX], np.zeros(NX), np.zeros(NX))
        s_off = 0
        for c in constraints:
            ns = c.n_slack(context)
            slack = tr.ss[k - 1][s_off : s_off + ns] if (k >= 1 and ns) else None
            s_off += ns
            expr = c.stage(st, slack)
            if expr is not None and expr.shape[0]:
                lo, hi = c.bounds(k, expr.shape[0])
                add(c.name, k, expr, lo, hi)
            if slack is not None:
                f = f + c.slack_cost(slack)

    return rows.problem(tr.w, p, f, layout, params, terms, per_term)


def shift_rows(blocks, values: np.ndarray, fraction: float) -> np.ndarray:
    """Shift constraint multipliers by ``fraction`` of a stage, block by block.

    Rows of a kind at stage k take ``(1 - a) old[k + j] + a old[k + j + 1]`` (``j + a`` =
    ``fraction``, stages clamped to the last one of the kind) where those stages have as many
    rows; otherwise they keep their values.
    """
    out = np.array(values, dtype=float, copy=True)
    j, a = int(math.floor(fraction)), fraction - math.floor(fraction)
    for _, stages in blocks:
        by_k = {k: (start, stop) for k, start, stop in stages}
        last = max(by_k)
        for k, (s0, s1) in by_k.items():
            k0, k1 = min(k + j, last), min(k + j + 1, last)
            if k0 not in by_k or k1 not in by_k:
                continue
            a0, b0 = by_k[k0]
            a1, b1 = by_k[k1]
            if b0 - a0 != s1 - s0 or b1 - a1 != s1 - s0:
                continue
            out[s0:s1] = (1 - a) * values[a0:b0] + a * values[a1:b1]
    return out
