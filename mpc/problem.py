"""The NMPC's problem: what cost terms and constraints declare and see, and the assembled NLP.

Cost terms (:mod:`mpc.costs`) and constraints (:mod:`mpc.constraints`) declare the run-time
parameters they need (:class:`Param`), write their expressions from the symbols of one stage
(:class:`StageSymbols`) and compute their parameter values from the numbers of one control
step (:class:`StepInputs`). :func:`build_nlp` sums the terms and stacks the constraints over a
transcription (:mod:`mpc.transcription`: multiple shooting or stage-wise), in one stage loop,
into an :class:`NlpProblem` that a solver strategy (:mod:`mpc.strategy`) solves.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError
from mpc.prediction import NDIST, NU, PredictionModel
from mpc.transcription import DecisionLayout, MultipleShooting, StageWise

__all__ = [
    "BuildContext",
    "FieldUse",
    "NlpProblem",
    "Param",
    "ParamLayout",
    "StageSymbols",
    "StepInputs",
    "build_nlp",
    "declare_parameters",
    "shift_rows",
    "weighted_term_costs",
]

# --------------------------------------------------------------------------------------------
# What cost terms and constraints see: parameters they declare, the symbols of one stage at
# build time, and the numbers of one control step at run time.


@dataclass(frozen=True)
class Param:
    """A run-time parameter of the NLP, declared by a cost term or a constraint.

    Terms that declare the same ``name`` share one parameter (their sizes must agree). The
    owner gives its value in ``values(inputs)`` (see :class:`StepInputs`), except the
    prediction model's and the map pipeline's, which the controller fills.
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
    margin : float
        Clearance kept beyond the discs' radius where the half-planes are drawn, m.
    """

    horizon: int
    dt: float
    tau_max: tuple[float, float, float]
    disc_offsets: tuple[float, ...]
    disc_radius: float
    n_boxes: int
    reward_grid: Any = None
    value_grid: Any = None
    margin: float = 0.0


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

    The parameter vector is a template that each owner fills for itself: every cost term and
    constraint gives the values of the parameters it declares in ``values(inputs)``, computed
    from these inputs (``target`` from the scenario, ``halfplanes`` from the reference and
    the obstacle boxes: :func:`mpc.constraints.halfplane_values`, computed once a step
    whoever asks). Two kinds come from the controller: the prediction model's own,
    ``tau_prev`` (3, the previous command, N, N, N m) and ``disturbance`` (5, the observer's
    world current m/s and body force bias N, N, N m; zeros without an observer), and the map
    pipeline's ``<kind>_coeffs`` (n_y n_x, column-major) and ``<kind>_centre`` (2, m) of
    each map kind the terms declare.

    Attributes
    ----------
    t : float
        Time, s.
    state : (6,) array
        Measured state [x, y, psi, u, v, r], psi made continuous with the previous plan.
    scenario : asv.harbour.Scenario
    reference : (N+1, 6) array or None
        The states the step's solve starts from (the shifted plan or a zero-force rollout):
        where the half-planes are drawn.
    boxes : obstacle boxes or None
        The scenario's (:func:`mpc.constraints.obstacle_boxes`).
    context : BuildContext or None
    memo : dict
        Values computed once a step and shared by several owners.
    traffic : asv.traffic_tracker.TrafficTracker or None
        The controller's tracks of the observed traffic (their constant-velocity
        predictions give the traffic constraint's half-planes: :mod:`mpc.traffic`).
    """

    t: float
    state: np.ndarray
    scenario: Any
    reference: np.ndarray | None = None
    boxes: Any = None
    context: BuildContext | None = None
    memo: dict = field(default_factory=dict)
    traffic: Any = None


@dataclass(frozen=True)
class FieldUse:
    """Where a cost term is ``-R`` of a learned field (:mod:`mpc.field`).

    The term's weighted cost is ``-weights[weight] * factor * R(x_k - c_x, y_k - c_y)``
    summed over ``stages``, with ``R`` the spline of the parameters ``<kind>_coeffs`` (the
    field's only appearance: the objective is linear in them) and ``c`` the parameter
    ``<kind>_centre``. The real-time step differentiates this part numerically
    (:mod:`mpc.qp_data`) instead of in the expression graph, where the dense basis costs a
    third of the data function.

    Attributes
    ----------
    kind : str
        ``"reward"`` or ``"value"``.
    stages : tuple of int
        Stages k (0..N) whose position x_k, y_k the field is taken at.
    factor : float
        ``dt`` (s) for a stage cost, 1 for a terminal one.
    grid : mpc.field.FieldGrid
    weight : int
        The term's entry in the ``weights`` parameter (set by :func:`build_nlp`).
    """

    kind: str
    stages: tuple[int, ...]
    factor: float
    grid: Any
    weight: int = -1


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
    """An NLP ready for ``casadi.nlpsol`` (either transcription).

    Attributes
    ----------
    w, p, f, g : casadi.SX
        Decision vector, parameter vector, objective and constraint column.
    lbg, ubg : ndarray
        Constraint bounds (fixed once built).
    layout : mpc.transcription.DecisionLayout
        :class:`~mpc.transcription.ShootingLayout` or
        :class:`~mpc.transcription.StageWiseLayout`.
    params : ParamLayout
        Includes ``weights`` (one per cost term, in ``term_keys`` order).
    term_keys : tuple of str
    g_blocks : tuple of (str, tuple of (k, start, stop))
        Constraint rows by kind and stage, used to shift the constraint multipliers.
    term_costs : casadi.Function
        ``(w, p) -> (n_terms,)`` weighted cost of each term (for diagnostics and tests).
    dynamics : casadi.Function or None
        The prediction model's ``F(x, u, d)`` that the gaps are made of.
    fields : tuple of FieldUse
        The terms' learned fields (:class:`FieldUse`).
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    layout: DecisionLayout
    params: ParamLayout
    term_keys: tuple[str, ...]
    g_blocks: tuple[tuple[str, tuple[tuple[int, int, int], ...]], ...]
    term_costs: ca.Function
    dynamics: ca.Function | None = None
    fields: tuple[FieldUse, ...] = ()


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
        **extra: Any,
    ) -> NlpProblem:
        """The :class:`NlpProblem` of decision vector ``w``, parameters ``p``, objective ``f``
        (with its per-term parts ``per_term``) and the rows collected here; ``extra``: its
        other fields."""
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
            **extra,
        )


def build_nlp(
    model: PredictionModel,
    context: BuildContext,
    terms: Mapping[str, Any],
    constraints: list[Any],
    transcription: MultipleShooting | StageWise | None = None,
) -> NlpProblem:
    """Sum cost terms and stack constraints over a transcription, stage by stage.

    Parameters
    ----------
    model : PredictionModel
    context : BuildContext
    terms : mapping label -> cost term (see :mod:`mpc.costs`)
        Each contributes ``weight * (sum_k dt * stage_k + terminal)``, its weight the entry
        of the ``weights`` parameter at its position in the mapping.
    constraints : list of constraint objects (see :mod:`mpc.constraints`)
    transcription : MultipleShooting (default) or StageWise
        Parameters and their layout (``weights`` first, then each declared name once) are
        the same for both, so one parameter vector serves either problem.

    Returns
    -------
    NlpProblem

    Raises
    ------
    ConfigurationError
        No term, or a constraint with slack variables on the stage-wise transcription.
    """
    transcription = MultipleShooting() if transcription is None else transcription
    if not terms:
        raise ConfigurationError("an NLP needs at least one cost term")
    n_slack = sum(c.n_slack(context) for c in constraints)
    if n_slack and not transcription.allows_slack:
        raise ConfigurationError(
            "the stage-wise OCP (solver 'rti') has hard constraints only: set "
            "constraints.collision to 'hard' or 'off'"
        )
    p, psyms, params = declare_parameters(context, terms, constraints)
    tr = transcription.transcribe(model, transcription.layout(context.horizon, n_slack), psyms)

    def stage_symbols(k: int) -> StageSymbols:
        terminal = k == context.horizon
        u, u_prev = (None, None) if terminal else (tr.us[k], tr.u_prev[k])
        return StageSymbols(k, tr.xs[k], u, u_prev, psyms, context)

    # Objective: weighted terms, then the slack penalties.
    per_term = weighted_term_costs(terms, psyms["weights"], stage_symbols, context)
    f = sum(per_term[1:], per_term[0])

    # Constraints, stage by stage. Row order per stage k: the gap k -> k+1 first, then the
    # path rows of stage k; this "A B I / C D" pattern is what fatrop's structure detection
    # and HPIPM's stages need (IPOPT is indifferent).
    rows = RowCollector()
    for k in range(context.horizon + 1):
        st = stage_symbols(k)
        if not st.terminal:
            gap = tr.gaps[k]
            rows.add("defect", k, gap, np.zeros(gap.shape[0]), np.zeros(gap.shape[0]))
        s_off = 0
        for c in constraints:
            ns = c.n_slack(context)
            slack = tr.ss[k - 1][s_off : s_off + ns] if (k >= 1 and ns) else None
            s_off += ns
            expr = c.stage(st, slack)
            if expr is not None and expr.shape[0]:
                lo, hi = c.bounds(k, expr.shape[0])
                rows.add(c.name, k, expr, lo, hi)
            if slack is not None:
                f = f + c.slack_cost(slack)

    fields = tuple(
        replace(use, weight=i)
        for i, term in enumerate(terms.values())
        for use in (term.field_uses(context) if hasattr(term, "field_uses") else ())
    )
    return rows.problem(
        tr.w, p, f, tr.layout, params, terms, per_term, dynamics=model.F, fields=fields
    )


def shift_rows(blocks, values: np.ndarray, fraction: float) -> np.ndarray:
    """Shift constraint multipliers by ``fraction`` of a stage, block by block.

    Rows of a kind at stage k take ``(1 - a) old[k + j] + a old[k + j + 1]`` (``j + a`` =
    ``fraction``, stages clamped to the last one of the kind) where those stages have as many
    rows; otherwise they keep their values.
    """
    out = np.array(values, dtype=float, copy=True)
    j = int(math.floor(fraction))
    a = fraction - j
    rows, first, second = _shifted_rows(blocks, j)
    out[rows] = (1 - a) * out[first] + a * out[second]
    return out


@functools.lru_cache(maxsize=32)
def _shifted_rows(blocks, j: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The rows :func:`shift_rows` moves by ``j`` whole stages and the two rows each takes
    (built once per problem and shift: it runs every control step)."""
    rows, first, second = [], [], []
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
            rows.append(np.arange(s0, s1))
            first.append(np.arange(a0, b0))
            second.append(np.arange(a1, b1))
    if not rows:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, empty
    return np.concatenate(rows), np.concatenate(first), np.concatenate(second)


def slack_groups(
    nlp: NlpProblem, slacks: tuple[tuple[str, int], ...], kinds: tuple[str, ...] | None = None
) -> list[tuple[NDArray[np.intp], int]]:
    """The rows each stage slack of a soft constraint relaxes.

    Parameters
    ----------
    nlp : NlpProblem
    slacks : tuple of (kind, n_slack)
        Each constraint's row kind (its ``g_blocks`` name) and its slack count per stage, in
        the order of the problem's constraints (their slacks' order in a stage's block).
    kinds : tuple of str, optional
        Only these kinds (default: every soft one).

    Returns
    -------
    list of (rows, slack)
        Per stage k >= 1 of each soft constraint: its row indices in ``nlp.g`` and the index
        of the one slack that relaxes them all in ``w``.

    Raises
    ------
    ConfigurationError
        A constraint with more than one slack per stage.
    """
    blocks = dict(nlp.g_blocks)
    out, position = [], 0
    for kind, count in slacks:
        if count > 1:
            raise ConfigurationError(
                f"constraint {kind!r} has {count} slacks per stage (at most 1)"
            )
        if count and (kinds is None or kind in kinds):
            for k, start, stop in blocks.get(kind, ()):
                if k >= 1:
                    out.append((np.arange(start, stop), int(nlp.layout.s_index(k)[position])))
        position += count
    return out


class FilledSlacks:
    """A full solver whose initial guess has some stage slacks filled as the NLP would fill
    them: each the least value that satisfies its rows (``max(0, max_r(lbg_r - g_r))``).

    The shifted plan's slacks fit the rows it was solved with. When a row's data jump between
    steps (a traffic vessel's keep-out water grows as its encounter's kind latches,
    :mod:`asv.rules_of_the_road`), the old slack leaves the new row violated, and IPOPT,
    started from that infeasible point, can fail for many steps in a row (seen with a tried
    variant of the rules on varied test 2: 20 steps, 10.1-12.0 s, on the fallback plan that
    knew nothing of the new water; docs/traffic.md). Filled, the soft rows are met from the
    start.

    Parameters
    ----------
    solver
        Anything with :meth:`mpc.solver.NlpSolver.solve`'s call; every other attribute is
        the solver's.
    nlp : NlpProblem
    groups : list of (rows, slack)
        :func:`slack_groups`, not empty (each group with rows).
    """

    def __init__(self, solver: Any, nlp: NlpProblem, groups: list) -> None:
        self.solver = solver
        rows = np.concatenate([r for r, _ in groups])
        self._g = ca.Function("filled_slack_rows", [nlp.w, nlp.p], [nlp.g[rows.tolist()]])
        self._lbg = np.asarray(nlp.lbg, dtype=float)[rows]
        self._starts = np.cumsum([0] + [len(r) for r, _ in groups[:-1]])  # each group's rows
        self._slacks = np.array([s for _, s in groups])

    def fill(self, w0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``w0`` (n_w,) with the slacks of the groups filled for parameters ``p``."""
        w = np.array(w0, dtype=float, copy=True)
        w[self._slacks] = 0.0
        g = np.asarray(self._g(w, p)).reshape(-1)
        w[self._slacks] = np.maximum(0.0, np.maximum.reduceat(self._lbg - g, self._starts))
        return w

    def solve(self, x0: np.ndarray, p: np.ndarray, *args: Any, **kwargs: Any) -> Any:
        """The solver's solve from ``x0`` with the slacks filled."""
        return self.solver.solve(self.fill(x0, p), p, *args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.solver, name)
