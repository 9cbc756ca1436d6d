"""Configuration of an NMPC controller: frozen dataclasses, and loading them from files.

Problem, transcription and solver are kept apart (as in rockit): the *terms* say what is
optimised (:class:`TermSpec`, see :mod:`mpc.costs`), :class:`MpcConfig` how it is discretised
(horizon, step, integrator) and constrained (:class:`ConstraintConfig`), and
:class:`SolverConfig` which solver runs it. A :class:`ControllerSpec` bundles them under a
name; the registered variants (``mpc-learned``, ``mpc-handcrafted``, ...) are specs, and a
user can write a new one in a TOML (or, with PyYAML installed, YAML) file:

.. code-block:: toml

    name = "my-variant"
    description = "learned reward, no soft value"
    reward_model = "default"          # "default" (shipped checkpoint), "handcrafted",
                                      # "random" (untrained, for plumbing) or a .pt path

    [mpc]
    horizon = 20                      # intervals
    dt = 0.2                          # s

    [solver]
    name = "ipopt"
    max_iter = 30

    [constraints]
    collision = "soft"                # "soft", "hard" or "off"
    speed_limits = [0.4, 0.2, 0.2, 0.15]   # u ahead, u astern, v (m/s), r (rad/s)

    [observer]
    enabled = true                    # predict with the estimated current and force bias
    bias_time_constant = 5.0          # s

    [[terms]]
    name = "learned_reward"
    weight = 1.0

    [[terms]]
    name = "goal_pose"
    weight = 4.0
    active_within = 1.5               # any other key is an option of the term
    heading_weight = 1.0

Unknown tables, keys, term names or term options, and weights that are negative, not finite
or not numbers, raise :class:`~asv.errors.ConfigurationError` naming the file and the entry.

A variant file is untrusted input: every size and magnitude has a limit (the ``MAX_*`` and
``MIN_*`` constants below), compiler flags and solver options are allow-listed
(:data:`JIT_FLAGS`, :data:`SOLVER_OPTIONS`), and all of it is checked by the dataclasses
themselves, so files, dicts and Python code meet the same checks (docs/mpc.md, "Limits and
allowed options"). :func:`apply_overrides` changes a spec by ``dotted.key=VALUE``
assignments; :func:`spec_warnings` says when a valid spec will not dock.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asv.errors import ConfigurationError
from asv.untrusted import MAX_DEPTH, MAX_STRING_CHARS, check_shape, parse_toml, read_text

__all__ = [
    "JIT_FLAGS",
    "SOLVER_OPTIONS",
    "ConstraintConfig",
    "ControllerSpec",
    "MpcConfig",
    "ObserverConfig",
    "SolverConfig",
    "TermSpec",
    "apply_overrides",
    "check_jit_flags",
    "load_spec",
    "resolve_overlay",
    "spec_from_dict",
    "spec_to_dict",
    "spec_to_toml",
    "spec_warnings",
]

SOLVERS = ("ipopt", "fatrop", "sqpmethod", "rti", "mppi")
QP_SOLVERS = ("hpipm",)

# ---------------------------------------------------------------------------------- limits
# A variant file is untrusted input (a download, a colleague's file). Every size, count and
# magnitude it can ask for is bounded here and checked in the dataclasses' __post_init__,
# before anything is allocated or built: horizon = 100000 would build an NLP with millions of
# variables, n_boxes = 100000 a constraint row per box and disc and stage. The bounds are
# generous, several times the shipped variants' values (docs/mpc.md, "Limits and allowed
# options").

#: Control intervals N (shipped: 20).
MAX_HORIZON = 200
#: Shortest prediction step and control period, s (shipped: 0.2 s and 0.1 s).
MIN_DT = 1e-3
#: Longest prediction step, s.
MAX_DT = 5.0
#: Longest prediction horizon ``horizon * dt``, s (shipped: 4 s).
MAX_PREDICTION_TIME = 60.0
#: RK4 sub-steps per prediction step, and the observer's per control period (shipped: 1, 2).
MAX_SUBSTEPS = 20
#: B-spline coefficients per side of the reward and value fields (shipped: 12 and 20).
MAX_FIELD_SIDE = 80
#: Moves to go of the soft value map (the shipped reward models use at most 60).
MAX_VALUE_HORIZON = 1000
#: Control steps between two field refreshes (shipped: 3).
MAX_MAP_EVERY = 100
#: Failed solves in a row that the fallback bridges (shipped: 50).
MAX_CONSECUTIVE_FAILURES = 10_000
#: Iterations per solve (shipped: 50). Iterations cost time, not memory, and a test lets IPOPT
#: run until it is interrupted; ``ipopt.max_cpu_time`` bounds the time of a solve.
MAX_SOLVER_ITER = 1_000_000
#: Nearest obstacle boxes passed to the solver per step (shipped: 6 and 3).
MAX_BOXES = 32
#: Most traffic vessels one NLP keeps apart from (mpc.traffic.MAX_SLOTS).
MAX_TRAFFIC_SLOTS = 8
#: Values of constraints.traffic: "same" takes the collision's mode.
TRAFFIC_MODES = ("same", "soft", "hard", "off")
#: Discs covering the hull (shipped: 3).
MAX_DISCS = 16
#: Largest magnitude of a weight, gain, penalty, tolerance, limit, noise level or term option:
#: a finite but huge value (1e308) overflows once squared in the objective or the filter.
MAX_MAGNITUDE = 1e6
#: Largest collision-slack penalty (shipped ``slack_l2``: 1e4).
MAX_SLACK_PENALTY = 1e9
#: Smallest non-zero magnitude of a term option, of ``spread_floor`` and of the observer's
#: noise levels and time constants: its square must stay a normal double (terms divide by
#: ``delta^2`` or ``distance^2``, the filter inverts variances).
MIN_MAGNITUDE = 1e-9
#: Finest lattice of the ``cost_to_go`` route, m (shipped: 0.1 m; cells grow as 1/resolution^2).
MIN_ROUTE_RESOLUTION = 0.05
#: Cost terms of one controller (shipped: at most 9).
MAX_TERMS = 32
#: Longest description (characters); ``reward_model`` (a path) and option strings may have
#: :data:`asv.untrusted.MAX_STRING_CHARS`.
MAX_DESCRIPTION_CHARS = 1000
#: Longest variant name (characters): it becomes part of figure and result file names.
MAX_NAME_CHARS = 100
#: Compiler flags for ``solver.jit``, at most :data:`MAX_JIT_FLAGS` of them. Nothing else
#: reaches the compiler's command line: ``-wrapper /bin/sh,-c,...`` would run a command, ``-o``
#: or ``@file`` would write or read files.
JIT_FLAGS = ("-O0", "-O1", "-O2", "-O3", "-Os", "-march=native", "-mtune=native")
MAX_JIT_FLAGS = 8
#: Overlays above a variant file: ``extends`` chains at most this many files deep (shipped: 1).
MAX_EXTENDS = 4


def _show(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: an error line stays short."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(
    where: str,
    value: Any,
    minimum: float | None = None,
    strict: bool = False,
    maximum: float | None = None,
    strict_max: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigurationError(f"{where} must be a number, got {_show(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the double range (TOML and Python allow them)
        raise ConfigurationError(f"{where} must be finite, got {_show(value)}") from None
    if not math.isfinite(value):
        raise ConfigurationError(f"{where} must be finite, got {value!r}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ConfigurationError(
            f"{where} must be {'>' if strict else '>='} {minimum}, got {value}"
        )
    if maximum is not None and (value > maximum or (strict_max and value == maximum)):
        raise ConfigurationError(
            f"{where} must be {'<' if strict_max else 'at most'} {maximum}, got {value}"
        )
    return value


def _integer(where: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ConfigurationError(f"{where} must be an integer {bounds}, got {_show(value)}")
    if maximum is not None and value > maximum:
        raise ConfigurationError(f"{where} must be at most {maximum}, got {_show(value)}")
    return int(value)


def _numbers(
    where: str,
    value: Any,
    n: int,
    minimum: float | None = 0.0,
    strict=True,
    maximum: float = MAX_MAGNITUDE,
) -> tuple:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ConfigurationError(f"{where} must be a list of {n} numbers, got {_show(value)}")
    return tuple(_number(f"{where}[{i}]", v, minimum, strict, maximum) for i, v in enumerate(value))


def _text(where: str, value: Any, limit: int = MAX_STRING_CHARS, empty: bool = False) -> str:
    """A one-line string of at most ``limit`` characters (it ends up in tables and messages)."""
    if not isinstance(value, str) or (not value and not empty):
        raise ConfigurationError(f"{where} must be a non-empty string, got {_show(value)}")
    if len(value) > limit:
        raise ConfigurationError(f"{where} has {len(value)} characters (at most {limit})")
    if not value.isprintable():
        raise ConfigurationError(f"{where} must be one line of printable text, got {_show(value)}")
    return value


# ------------------------------------------------------------------------- solver options


@dataclass(frozen=True)
class _Option:
    """What one solver option may be: a type and a range, or a set of choices."""

    kind: type
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()

    def check(self, where: str, value: Any) -> Any:
        if self.choices:
            if not isinstance(value, str) or value not in self.choices:
                raise ConfigurationError(
                    f"{where} must be one of {list(self.choices)}, got {_show(value)}"
                )
            return value
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ConfigurationError(f"{where} must be true or false, got {_show(value)}")
            return value
        if self.kind is int:
            return _integer(where, value, int(self.low), int(self.high))
        return _number(where, value, self.low, self.open_low, self.high, self.open_high)

    def describe(self) -> str:
        """The allowed values in words, for docs/mpc.md and messages."""
        if self.choices:
            return " | ".join(f'"{c}"' for c in self.choices)
        if self.kind is bool:
            return "true | false"
        if self.kind is int:
            return f"integer {int(self.low)}..{int(self.high)}"
        lo, hi = "(" if self.open_low else "[", ")" if self.open_high else "]"
        return f"number in {lo}{self.low:g}, {self.high:g}{hi}"


_POSITIVE = _Option(float, 0.0, MAX_MAGNITUDE, open_low=True)
_FRACTION = _Option(float, 0.0, 1.0, open_low=True)
_ITERATIONS = _Option(int, 0, MAX_SOLVER_ITER)
_YES_NO = _Option(str, choices=("yes", "no"))
_FLAG = _Option(bool)
_HESSIAN = _Option(str, choices=("exact", "limited-memory"))

#: CasADi's own options of every ``nlpsol`` plugin.
_COMMON_OPTIONS = {"print_time": _FLAG}
#: IPOPT options (``ipopt.`` prefix). No option names a file or a library (``output_file``,
#: ``option_file_name``, ``hsllib``): a variant may not write, read or load anything, and the
#: only linear solver is the one shipped with CasADi.
_IPOPT_OPTIONS = {
    "ipopt." + key: rule
    for key, rule in {
        "max_iter": _ITERATIONS,
        "max_cpu_time": _POSITIVE,
        "max_wall_time": _POSITIVE,
        "tol": _POSITIVE,
        "acceptable_tol": _POSITIVE,
        "acceptable_iter": _ITERATIONS,
        "acceptable_constr_viol_tol": _POSITIVE,
        "acceptable_dual_inf_tol": _POSITIVE,
        "acceptable_compl_inf_tol": _POSITIVE,
        "acceptable_obj_change_tol": _Option(float, 0.0, MAX_MAGNITUDE),
        "constr_viol_tol": _POSITIVE,
        "dual_inf_tol": _POSITIVE,
        "compl_inf_tol": _POSITIVE,
        "print_level": _Option(int, 0, 12),
        "sb": _YES_NO,
        "mu_strategy": _Option(str, choices=("monotone", "adaptive")),
        "mu_oracle": _Option(str, choices=("quality-function", "probing", "loqo")),
        "mu_init": _POSITIVE,
        "mu_min": _POSITIVE,
        "mu_linear_decrease_factor": _Option(float, 0.0, 1.0, open_low=True, open_high=True),
        "mu_superlinear_decrease_power": _Option(float, 1.0, 2.0, True, True),
        "barrier_tol_factor": _POSITIVE,
        "linear_solver": _Option(str, choices=("mumps",)),
        "hessian_approximation": _HESSIAN,
        "limited_memory_max_history": _Option(int, 0, 100),
        "nlp_scaling_method": _Option(str, choices=("gradient-based", "none")),
        "max_soc": _Option(int, 0, 100),
        "bound_push": _FRACTION,
        "bound_frac": _Option(float, 0.0, 0.5, open_low=True),
        "warm_start_init_point": _YES_NO,
        "warm_start_bound_push": _FRACTION,
        "warm_start_bound_frac": _Option(float, 0.0, 0.5, open_low=True),
        "warm_start_slack_bound_push": _FRACTION,
        "warm_start_slack_bound_frac": _Option(float, 0.0, 0.5, open_low=True),
        "warm_start_mult_bound_push": _FRACTION,
    }.items()
}
_FATROP_OPTIONS = {
    "fatrop." + key: rule
    for key, rule in {
        "max_iter": _ITERATIONS,
        "tol": _POSITIVE,
        "acceptable_iter": _ITERATIONS,
        "print_level": _Option(int, 0, 12),
        "mu_init": _POSITIVE,
        "bound_push": _FRACTION,
    }.items()
}
#: sqpmethod's options (no prefix). ``qpsol`` is not among them: it names a plugin to load.
_SQP_OPTIONS = {
    "max_iter": _ITERATIONS,
    "max_iter_ls": _Option(int, 0, 100),
    "tol_du": _POSITIVE,
    "tol_pr": _POSITIVE,
    "min_step_size": _POSITIVE,
    "hessian_approximation": _HESSIAN,
    "lbfgs_memory": _Option(int, 1, 100),
    "print_header": _FLAG,
    "print_iteration": _FLAG,
    "print_status": _FLAG,
}
#: MPPI's options (:mod:`mpc.mppi`, defaults in :data:`mpc.mppi.MPPI_DEFAULTS`). The sample
#: count bounds the memory of one step: samples x horizon states and forces, and one column
#: of the NLP's rows per sample.
_MPPI_OPTIONS = {
    "mppi." + key: rule
    for key, rule in {
        "samples": _Option(int, 2, 4096),
        "lambda": _POSITIVE,
        "noise": _FRACTION,
        "iterations": _Option(int, 1, 20),
        "seed": _Option(int, 0, 2**31 - 1),
        "violation_weight": _POSITIVE,
        "support_points": _Option(int, 0, 200),
    }.items()
}
#: The ``solver.options`` a variant may set, by ``solver.name``, each typed and bounded
#: (``"rti"``: its IPOPT, which makes the first solve of an episode and the fallback).
SOLVER_OPTIONS: dict[str, dict[str, _Option]] = {
    "ipopt": {**_COMMON_OPTIONS, **_IPOPT_OPTIONS},
    "rti": {**_COMMON_OPTIONS, **_IPOPT_OPTIONS},
    "fatrop": {**_COMMON_OPTIONS, **_FATROP_OPTIONS},
    "sqpmethod": {**_COMMON_OPTIONS, **_SQP_OPTIONS},
    "mppi": _MPPI_OPTIONS,
}


def check_jit_flags(flags: Any) -> tuple[str, ...]:
    """``flags`` as a tuple, if each is one of :data:`JIT_FLAGS` (at most :data:`MAX_JIT_FLAGS`).

    Raises
    ------
    ConfigurationError
        One line naming the first flag that is not allowed.
    """
    if isinstance(flags, str) or not isinstance(flags, list | tuple):
        raise ConfigurationError(f"solver.jit_flags must be a list of strings, got {_show(flags)}")
    if len(flags) > MAX_JIT_FLAGS:
        raise ConfigurationError(
            f"solver.jit_flags has {len(flags)} flags (at most {MAX_JIT_FLAGS})"
        )
    for flag in flags:
        if not isinstance(flag, str) or flag not in JIT_FLAGS:
            raise ConfigurationError(
                f"solver.jit_flags: {_show(flag)} is not an allowed compiler flag "
                f"(allowed: {', '.join(JIT_FLAGS)})"
            )
    return tuple(flags)


def _flatten_options(options: Any) -> list[tuple[Any, Any]]:
    """Option pairs from a table or pairs; a nested table is a prefix (``[solver.options.ipopt]``
    ``tol = 1e-6``, or the dotted TOML key ``ipopt.tol = 1e-6``, is ``"ipopt.tol"``)."""
    if isinstance(options, Mapping):
        pairs = list(options.items())
    elif isinstance(options, list | tuple) and all(
        isinstance(p, list | tuple) and len(p) == 2 for p in options
    ):
        pairs = [tuple(p) for p in options]
    else:
        raise ConfigurationError(
            f"solver.options must be a table of option names, got {_show(options)}"
        )
    out = []
    for key, value in pairs:
        if isinstance(value, Mapping):
            out += [(f"{key}.{k}", v) for k, v in _flatten_options(value)]
        else:
            out.append((key, value))
    return out


def check_solver_options(solver: str, options: Any) -> tuple[tuple[str, Any], ...]:
    """Validated ``solver.options`` for the solver ``solver`` (see :data:`SOLVER_OPTIONS`).

    Raises
    ------
    ConfigurationError
        One line naming the first option that is not allowed or has a bad value.
    """
    allowed = SOLVER_OPTIONS[solver]
    out: dict[str, Any] = {}
    for key, value in _flatten_options(options):
        if not isinstance(key, str) or key not in allowed:
            raise ConfigurationError(
                f"solver.options: {_show(key)} is not an allowed option for solver "
                f"{solver!r} (allowed: {', '.join(sorted(allowed))})"
            )
        if key in out:
            raise ConfigurationError(f"solver.options: {key!r} is given twice")
        out[key] = allowed[key].check(f"solver.options {key!r}", value)
    return tuple(out.items())


@dataclass(frozen=True)
class SolverConfig:
    """Which NLP solver runs the problem, and its options.

    Attributes
    ----------
    name : str
        ``"ipopt"`` (interior point, default), ``"fatrop"`` (structure-exploiting interior
        point; needs ``collision != "soft"`` for its stage structure), ``"sqpmethod"`` (SQP
        with the ``qrqp`` QP solver), ``"rti"`` (below) or ``"mppi"`` (sampling, below).
    max_iter : int
        Iteration limit per solve.
    warm_max_iter : int or None
        Iteration limit of warm-started solves (None: ``max_iter``). The first solve of an
        episode starts from a zero-thrust rollout and keeps ``max_iter``; with a small value
        here (and ``accept_max_iter``) the NMPC behaves like a real-time iteration scheme.
    tol : float
        Convergence tolerance (IPOPT ``tol``; sqpmethod ``tol_du`` and ``tol_pr``).
    hessian : str
        ``"exact"`` or ``"limited-memory"`` (IPOPT quasi-Newton).
    warm_start : bool
        Start IPOPT from the shifted previous primal and dual solution
        (``warm_start_init_point`` with a small ``mu_init``).
    mu_init : float
        Barrier parameter of a warm-started IPOPT solve.
    accept_max_iter : bool
        Use an iterate that hit ``max_iter`` if it is primal feasible to ``feasibility_tol``
        (counted as ``max_iter`` in the diagnostics, not as a failure).
    feasibility_tol : float
        Largest constraint violation (m, m/s, rad, N) of an accepted iterate.
    jit : bool
        Compile the NLP's derivative functions to C with the system compiler (``CC``,
        default gcc) and cache the library on disk (``ASV_DOCKING_CACHE``, default
        ``~/.cache/asv-docking/nmpc``): minutes for the first build of a problem structure,
        instant afterwards (see docs/mpc.md).
    jit_flags : tuple of str
        Compiler flags for ``jit``, each one of :data:`JIT_FLAGS` (optimisation levels and
        ``-march``/``-mtune=native``; nothing that runs a program or names a file).
    options : tuple of (key, value)
        Extra plugin options, e.g. ``(("ipopt.mu_strategy", "monotone"),)``: only those in
        :data:`SOLVER_OPTIONS` for this ``name``, with values of their type and range (no
        option names a file or a library). A table (``[solver.options]``) is read as pairs,
        nested tables as dotted names.
    qp_solver : str or None
        ``"rti"`` only: the QP solver of the real-time iteration (``"hpipm"``, the default).
    hessian_floor : float or None
        ``"rti"`` only: smallest eigenvalue kept in each stage's Hessian block (default 1e-4).

    With ``name = "mppi"`` (:mod:`mpc.mppi`) the same NLP is minimised by sampling (MPPI,
    ``pytorch-mppi``): its ``mppi.*`` options only; the other fields here are not used.

    With ``name = "rti"`` (:mod:`mpc.rti`, :class:`mpc.strategy.RealTimeIteration`) the
    problem is the stage-wise OCP (:class:`mpc.transcription.StageWise`), one SQP iteration
    per control step, with IPOPT (the other options above) as the first solve of an episode
    and the fallback; ``feasibility_tol`` is then the largest constraint violation of an
    accepted RTI iterate. The solver strategy is the only difference: one controller
    (:class:`mpc.controller.NmpcController`) serves every ``name``.
    """

    name: str = "ipopt"
    max_iter: int = 50
    warm_max_iter: int | None = None
    tol: float = 1e-4
    hessian: str = "exact"
    warm_start: bool = True
    mu_init: float = 1e-4
    accept_max_iter: bool = True
    feasibility_tol: float = 1e-4
    jit: bool = False
    jit_flags: tuple[str, ...] = ("-O1",)
    options: tuple[tuple[str, Any], ...] = ()
    qp_solver: str | None = None
    hessian_floor: float | None = None

    def __post_init__(self) -> None:
        if self.qp_solver is not None and self.qp_solver not in QP_SOLVERS:
            raise ConfigurationError(
                f"solver.qp_solver {_show(self.qp_solver)} unknown; known: {QP_SOLVERS}"
            )
        if not isinstance(self.name, str) or self.name not in SOLVERS:
            raise ConfigurationError(f"solver.name {_show(self.name)} unknown; known: {SOLVERS}")
        _integer("solver.max_iter", self.max_iter, 0, MAX_SOLVER_ITER)
        if self.warm_max_iter is not None:
            _integer("solver.warm_max_iter", self.warm_max_iter, 1, MAX_SOLVER_ITER)
        for key in ("tol", "mu_init", "feasibility_tol"):
            _number(f"solver.{key}", getattr(self, key), 0.0, True, MAX_MAGNITUDE)
        if self.hessian_floor is not None:
            _number("solver.hessian_floor", self.hessian_floor, 0.0, True, MAX_MAGNITUDE)
        for key in ("warm_start", "accept_max_iter", "jit"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigurationError(
                    f"solver.{key} must be true or false, got {_show(getattr(self, key))}"
                )
        if not isinstance(self.hessian, str) or self.hessian not in ("exact", "limited-memory"):
            raise ConfigurationError(
                f"solver.hessian must be 'exact' or 'limited-memory', got {_show(self.hessian)}"
            )
        # Allow-lists, not pass-through: a flag reaches the compiler's command line and an
        # option the solver (ipopt.output_file would empty any file the user can write).
        object.__setattr__(self, "jit_flags", check_jit_flags(self.jit_flags))
        object.__setattr__(self, "options", check_solver_options(self.name, self.options))


@dataclass(frozen=True)
class ConstraintConfig:
    """Constraints besides the thrust limits (which are always hard bounds).

    Attributes
    ----------
    collision : str
        ``"soft"`` (slack, reported), ``"hard"`` or ``"off"``.
    margin : float
        Clearance kept between the hull's covering discs and the obstacle boxes, m.
    n_boxes : int
        Nearest obstacle boxes passed to the solver each step.
    n_discs : int
        Discs covering the hull.
    slack_l1, slack_l2 : float
        Penalty on the collision slack (per m and per m^2). With ``slack_l1 = 0`` (default)
        the slack is a free variable with a quadratic penalty only: a negative slack would
        only tighten its constraint, so no bound is needed, and a violation of ``s`` metres
        costs ``slack_l2 s^2`` (about ``multiplier / (2 slack_l2)``, well under a
        millimetre here). ``slack_l1 > 0`` adds an exact L1 penalty and the bound
        ``s >= 0`` (measured: twice the IPOPT iterations).
    speed_limits : (4,) floats or None
        u ahead, u astern, |v| (m/s) and |r| (rad/s) limits of the predicted states (None or
        an empty list: no speed limits).
    tau_rate_max : (3,) floats or None
        Thrust rate limits, N/s, N/s, N m/s (None or an empty list: no rate limit).
    traffic : str
        The moving-obstacle rows of scenarios with traffic (:mod:`mpc.traffic`): ``"same"``
        (the collision's mode, default), ``"soft"``, ``"hard"`` or ``"off"``. A scenario
        without traffic gets an NLP without them.
    traffic_margin : float
        Clearance kept between the hull's discs and a traffic vessel's box, m.
    traffic_growth : float
        Growth of that margin along the horizon, m per s of lead time.
    traffic_slots : int
        Traffic vessels the NLP keeps apart from (the nearest ones).
    """

    collision: str = "soft"
    margin: float = 0.05
    n_boxes: int = 6
    n_discs: int = 3
    slack_l1: float = 0.0
    slack_l2: float = 1.0e4
    speed_limits: tuple[float, float, float, float] | None = (0.4, 0.2, 0.2, 0.15)
    tau_rate_max: tuple[float, float, float] | None = None
    traffic: str = "same"
    traffic_margin: float = 0.3
    traffic_growth: float = 0.05
    traffic_slots: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.collision, str) or self.collision not in ("soft", "hard", "off"):
            raise ConfigurationError(
                "constraints.collision must be 'soft', 'hard' or 'off', got "
                f"{_show(self.collision)}"
            )
        if not isinstance(self.traffic, str) or self.traffic not in TRAFFIC_MODES:
            raise ConfigurationError(
                f"constraints.traffic must be one of {', '.join(TRAFFIC_MODES)}, got "
                f"{_show(self.traffic)}"
            )
        _number("constraints.traffic_margin", self.traffic_margin, 0.0, maximum=MAX_MAGNITUDE)
        _number("constraints.traffic_growth", self.traffic_growth, 0.0, maximum=MAX_MAGNITUDE)
        _integer("constraints.traffic_slots", self.traffic_slots, 1, MAX_TRAFFIC_SLOTS)
        _number("constraints.margin", self.margin, 0.0, maximum=MAX_MAGNITUDE)
        _integer("constraints.n_boxes", self.n_boxes, 1, MAX_BOXES)
        _integer("constraints.n_discs", self.n_discs, 1, MAX_DISCS)
        _number("constraints.slack_l1", self.slack_l1, 0.0, maximum=MAX_SLACK_PENALTY)
        _number("constraints.slack_l2", self.slack_l2, 0.0, maximum=MAX_SLACK_PENALTY)
        # An empty list (TOML has no null) switches an optional limit off.
        for key in ("speed_limits", "tau_rate_max"):
            if getattr(self, key) in ((), []):
                object.__setattr__(self, key, None)
        if self.speed_limits is not None:
            object.__setattr__(
                self, "speed_limits", _numbers("constraints.speed_limits", self.speed_limits, 4)
            )
        if self.tau_rate_max is not None:
            object.__setattr__(
                self, "tau_rate_max", _numbers("constraints.tau_rate_max", self.tau_rate_max, 3)
            )

    @property
    def traffic_mode(self) -> str:
        """The traffic rows' mode: ``traffic``, or the collision's for ``"same"``."""
        return self.collision if self.traffic == "same" else self.traffic


@dataclass(frozen=True)
class ObserverConfig:
    """The ``[observer]`` section: the disturbance observer that makes the NMPC offset-free.

    With ``enabled`` the controller runs :class:`mpc.observer.DisturbanceObserver` (an EKF on
    the vessel model) every control step on the measured state and the force it commanded
    last, and its prediction model uses the estimated world current and body force bias (the
    NLP parameter ``disturbance``). The noise levels and time constants are the filter's design
    (see :mod:`mpc.observer`); the plant's lag and saturation are unknown to it, the force bias
    absorbs them.

    Attributes
    ----------
    enabled : bool
        Run the observer and predict with its estimate (false: calm water is predicted).
    bias_time_constant, current_time_constant : float
        Designed time constants T_b and T_c of the estimates, s.
    position_std, heading_std, velocity_std, yaw_rate_std : float
        Measurement noise the filter assumes: m, rad, m/s, rad/s.
    eta_process_std, nu_process_std : float
        Model error of the pose (m or rad) and velocity (m/s or rad/s) per step.
    initial_current_std : float
        Prior standard deviation of the current, m/s.
    initial_bias_std : (3,) floats
        Prior standard deviation of the force bias, N, N, N m.
    max_current : float
        The largest current speed the prediction is given, m/s: the estimate is scaled down to
        it (and the bias clipped to the thrust limits) so that an outlier measurement cannot
        hand the NLP a disturbance no vessel state explains.
    substeps : int
        RK4 sub-steps of the filter's prediction per control period.
    """

    enabled: bool = True
    bias_time_constant: float = 5.0
    current_time_constant: float = 10.0
    position_std: float = 0.02
    heading_std: float = math.radians(1.0)
    velocity_std: float = 0.01
    yaw_rate_std: float = 0.01
    eta_process_std: float = 1e-4
    nu_process_std: float = 1e-4
    initial_current_std: float = 0.2
    initial_bias_std: tuple[float, float, float] = (1.0, 1.0, 0.5)
    max_current: float = 0.5
    substeps: int = 2

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigurationError(
                f"observer.enabled must be true or false, got {self.enabled!r}"
            )
        object.__setattr__(
            self,
            "initial_bias_std",
            _numbers("observer.initial_bias_std", self.initial_bias_std, 3, MIN_MAGNITUDE, False),
        )
        for f in dataclasses.fields(self):
            if f.name in ("enabled", "initial_bias_std", "substeps"):
                continue
            value = _number(f"observer.{f.name}", getattr(self, f.name), 0.0, True, MAX_MAGNITUDE)
            if value < MIN_MAGNITUDE:  # its square (a variance) must stay a normal double
                raise ConfigurationError(
                    f"observer.{f.name} must be at least {MIN_MAGNITUDE}, got {value}"
                )
            object.__setattr__(self, f.name, value)
        _integer("observer.substeps", self.substeps, 1, MAX_SUBSTEPS)


@dataclass(frozen=True)
class MpcConfig:
    """Discretisation, constraints, solver and reward-map handling of one NMPC.

    Attributes
    ----------
    horizon : int
        Control intervals N.
    dt : float
        Prediction step, s. May exceed ``control_period``: the problem is re-solved every
        control period and warm-started from the previous plan shifted by
        ``control_period / dt`` of a step.
    substeps : int
        RK4 sub-steps per prediction step.
    control_period : float
        Period of ``act`` calls, s (the plant's dt).
    reward_field, value_field : (n_x, n_y)
        B-spline coefficients of the reward and soft-value fields over the 4 m map.
    value_horizon : int or None
        Moves to go K of the soft value map; None takes the reward model's horizon.
    spread_floor : float
        Smallest spread used to normalise a map (reward units), so a flat map stays flat.
    braking_gain : (3,) floats
        Fallback braking force per unit of velocity, N s/m, N s/m, N m s/rad (saturated).
    map_every : int or None
        Recompute the reward and value fields every this many control steps, the work
        spread over the first steps of each period (:class:`mpc.map_schedule.
        StagedFieldSource`); None (default): every step.
    max_consecutive_failures : int
        Failed solves in a row that the fallback (the previous plan, then braking) bridges;
        the next one makes ``act`` raise :class:`asv.errors.SolverFailure` (the simulator's
        outcome ``solver_failure``). Default 50: 5 s at the 0.1 s control period, the 4 s
        plan used up and 1 s of braking. 0: no fallback, the first failure raises.
    solver : SolverConfig
    constraints : ConstraintConfig
    observer : ObserverConfig
    """

    horizon: int = 20
    dt: float = 0.2
    substeps: int = 1
    control_period: float = 0.1
    reward_field: tuple[int, int] = (20, 20)
    value_field: tuple[int, int] = (20, 20)
    value_horizon: int | None = None
    spread_floor: float = 1e-6
    braking_gain: tuple[float, float, float] = (20.0, 30.0, 10.0)
    max_consecutive_failures: int = 50
    map_every: int | None = None
    solver: SolverConfig = field(default_factory=SolverConfig)
    constraints: ConstraintConfig = field(default_factory=ConstraintConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)

    def __post_init__(self) -> None:
        _integer("mpc.horizon", self.horizon, 1, MAX_HORIZON)
        _number("mpc.dt", self.dt, MIN_DT, maximum=MAX_DT)
        _integer("mpc.substeps", self.substeps, 1, MAX_SUBSTEPS)
        _number("mpc.control_period", self.control_period, MIN_DT, maximum=MAX_DT)
        if self.control_period > self.dt + 1e-12:
            raise ConfigurationError(
                f"mpc.control_period ({self.control_period} s) must not exceed mpc.dt ({self.dt} s)"
            )
        if self.horizon * self.dt > MAX_PREDICTION_TIME:
            raise ConfigurationError(
                f"mpc.horizon * mpc.dt ({self.horizon} x {self.dt} s) must be at most "
                f"{MAX_PREDICTION_TIME} s"
            )
        for key in ("reward_field", "value_field"):
            value = getattr(self, key)
            if not isinstance(value, list | tuple) or len(value) != 2:
                raise ConfigurationError(f"mpc.{key} must be [n_x, n_y], got {_show(value)}")
            sides = tuple(
                _integer(f"mpc.{key}[{i}]", v, 4, MAX_FIELD_SIDE) for i, v in enumerate(value)
            )
            object.__setattr__(self, key, sides)
        if self.value_horizon is not None:
            _integer("mpc.value_horizon", self.value_horizon, 1, MAX_VALUE_HORIZON)
        _number("mpc.spread_floor", self.spread_floor, MIN_MAGNITUDE, maximum=MAX_MAGNITUDE)
        object.__setattr__(
            self, "braking_gain", _numbers("mpc.braking_gain", self.braking_gain, 3, 0.0, False)
        )
        _integer(
            "mpc.max_consecutive_failures", self.max_consecutive_failures, 0,
            MAX_CONSECUTIVE_FAILURES,
        )  # fmt: skip
        if self.map_every is not None:
            _integer("mpc.map_every", self.map_every, 1, MAX_MAP_EVERY)
        if not isinstance(self.solver, SolverConfig):
            raise ConfigurationError(f"mpc.solver must be a SolverConfig, got {self.solver!r}")
        if not isinstance(self.constraints, ConstraintConfig):
            raise ConfigurationError("mpc.constraints must be a ConstraintConfig")
        if not isinstance(self.observer, ObserverConfig):
            raise ConfigurationError(
                f"mpc.observer must be an ObserverConfig, got {self.observer!r}"
            )
        if self.map_every is not None and self.solver.name != "rti":
            raise ConfigurationError(
                f"mpc.map_every ({self.map_every}) needs solver.name 'rti', got "
                f"{self.solver.name!r}"
            )
        if self.solver.name == "fatrop" and self.constraints.collision == "soft":
            raise ConfigurationError(
                "solver 'fatrop' needs constraints.collision 'hard' or 'off' (the soft "
                "collision slack breaks fatrop's stage structure)"
            )
        if self.solver.name == "fatrop" and self.constraints.traffic_mode == "soft":
            raise ConfigurationError(
                "solver 'fatrop' needs constraints.traffic 'hard' or 'off' (the soft traffic "
                "slack breaks fatrop's stage structure)"
            )


def _check_term_options(name: str, options: tuple[tuple[str, Any], ...]) -> None:
    """Type and magnitude of each option of term ``name``, from its class's field types.

    The terms check their own ranges (:mod:`mpc.costs`); this adds what a file must not get
    past them: booleans that are booleans, lists of the default's length, and numbers that are
    0 or between :data:`MIN_MAGNITUDE` and :data:`MAX_MAGNITUDE` in magnitude (a huge or
    tiny finite value overflows once squared). ``cost_to_go.resolution`` is a lattice size:
    at least :data:`MIN_ROUTE_RESOLUTION`. Unknown names and options are left to
    :func:`mpc.costs.build_term`, which lists the known ones.
    """
    from mpc.costs import TERMS  # noqa: PLC0415

    if name not in TERMS:
        return
    fields = {f.name: f for f in dataclasses.fields(TERMS[name])}
    for key, value in options:
        f = fields.get(key)
        if f is None:
            continue
        where, kind = f"{name}.{key}", str(f.type)
        if kind == "bool":
            if not isinstance(value, bool):
                raise ConfigurationError(f"{where} must be true or false, got {_show(value)}")
        elif kind.startswith("tuple"):
            _numbers(where, value, len(f.default), None, False)
            for i, v in enumerate(value):
                _magnitude(f"{where}[{i}]", v)
        elif "float" in kind and not (value is None and "None" in kind):
            _magnitude(where, _number(where, value, maximum=MAX_MAGNITUDE))
    resolution = dict(options).get("resolution") if name == "cost_to_go" else None
    if resolution is not None and resolution < MIN_ROUTE_RESOLUTION:
        raise ConfigurationError(
            f"cost_to_go.resolution must be at least {MIN_ROUTE_RESOLUTION} m, got {resolution}"
        )


def _magnitude(where: str, value: float) -> None:
    if value != 0 and not MIN_MAGNITUDE <= abs(value) <= MAX_MAGNITUDE:
        raise ConfigurationError(
            f"{where} must be 0 or between {MIN_MAGNITUDE} and {MAX_MAGNITUDE} in magnitude, "
            f"got {value}"
        )


@dataclass(frozen=True)
class TermSpec:
    """One cost term of a controller: registry name, weight and options.

    Attributes
    ----------
    name : str
        Name in :data:`mpc.costs.TERMS`.
    weight : float
        Non-negative weight (a solver parameter: changing it does not rebuild).
    options : tuple of (key, value)
        Keyword options of the term's class (structural: changing one rebuilds).
    label : str or None
        Unique label within the controller (defaults to ``name``); lets one term appear twice.
    """

    name: str
    weight: float
    options: tuple[tuple[str, Any], ...] = ()
    label: str | None = None

    def __post_init__(self) -> None:
        from mpc.costs import build_term  # noqa: PLC0415 - costs imports casadi; keep config light

        if not isinstance(self.name, str):
            raise ConfigurationError(f"term name must be a string, got {_show(self.name)}")
        if self.label is not None and (
            not isinstance(self.label, str)
            or len(self.label) > MAX_STRING_CHARS
            or not re.fullmatch(r"[A-Za-z0-9_-]+", self.label)
        ):
            # A label is how an override addresses the term: terms.<label>.weight.
            raise ConfigurationError(
                f"term label must be a word of letters, digits, '_' and '-', got "
                f"{_show(self.label)}"
            )
        where = f"term {self.key!r}"
        _number(f"{where} weight", self.weight, 0.0, maximum=MAX_MAGNITUDE)
        object.__setattr__(self, "weight", float(self.weight))
        opts = self.options.items() if isinstance(self.options, Mapping) else self.options
        if not isinstance(opts, Iterable) or isinstance(opts, str):
            raise ConfigurationError(f"{where} options must be a table, got {_show(self.options)}")
        opts = tuple(opts)
        if not all(isinstance(p, list | tuple) and len(p) == 2 for p in opts):
            raise ConfigurationError(f"{where} options must be a table, got {_show(self.options)}")
        opts = tuple((str(k), tuple(v) if isinstance(v, list) else v) for k, v in opts)
        _check_term_options(self.name, opts)
        object.__setattr__(self, "options", opts)
        build_term(self.name, dict(opts))  # validates name and options now, with a clear error

    @property
    def key(self) -> str:
        return self.label or self.name

    def build(self):
        """The :class:`mpc.costs.CostTerm` this spec describes."""
        from mpc.costs import build_term  # noqa: PLC0415

        return build_term(self.name, dict(self.options))


@dataclass(frozen=True)
class ControllerSpec:
    """A named NMPC controller: its cost terms, configuration and default reward model.

    Attributes
    ----------
    name : str
    terms : tuple of TermSpec
        At least one; labels must be unique.
    mpc : MpcConfig
    reward_model : str
        Where the reward maps come from when a term needs them and no ``model=`` is given:
        ``"default"`` (the shipped checkpoint), ``"handcrafted"``, ``"random"`` or a path.
    description : str
    """

    name: str
    terms: tuple[TermSpec, ...]
    mpc: MpcConfig = field(default_factory=MpcConfig)
    reward_model: str = "default"
    description: str = ""

    def __post_init__(self) -> None:
        _text("name", self.name, MAX_NAME_CHARS)
        _text("description", self.description, MAX_DESCRIPTION_CHARS, empty=True)
        terms = tuple(self.terms)
        if not terms:
            raise ConfigurationError(f"controller {self.name!r} needs at least one cost term")
        if len(terms) > MAX_TERMS:
            raise ConfigurationError(
                f"controller {self.name!r} has {len(terms)} cost terms (at most {MAX_TERMS})"
            )
        if not all(isinstance(t, TermSpec) for t in terms):
            raise ConfigurationError(f"controller {self.name!r}: terms must be TermSpecs")
        if not isinstance(self.mpc, MpcConfig):
            raise ConfigurationError(f"controller {self.name!r}: mpc must be an MpcConfig")
        keys = [t.key for t in terms]
        dupes = sorted({k for k in keys if keys.count(k) > 1})
        if dupes:
            raise ConfigurationError(
                f"controller {self.name!r}: term labels must be unique, repeated: {dupes} "
                "(give a 'label' to use a term twice)"
            )
        object.__setattr__(self, "terms", terms)
        _text("reward_model", self.reward_model)

    def weights(self) -> dict[str, float]:
        return {t.key: t.weight for t in self.terms}


# ---------------------------------------------------------------------------------- files

_TOP_KEYS = {
    "name",
    "description",
    "reward_model",
    "mpc",
    "solver",
    "constraints",
    "observer",
    "terms",
}
#: Keys of an overlay (a file with ``extends``), resolved before the spec is built.
OVERLAY_KEYS = ("extends", "remove_terms", "replace_terms")
VARIANT_SUFFIXES = (".toml", ".yaml", ".yml")


def _section(data: Mapping[str, Any], cls: type, where: str, exclude=()) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigurationError(f"{where} must be a table, got {_show(data)}")
    known = {f.name for f in dataclasses.fields(cls)} - set(exclude)
    unknown = sorted(set(data) - known, key=str)
    if unknown:
        raise ConfigurationError(
            f"{where}: unknown key(s) {_show(unknown)}; known: {sorted(known)}"
        )
    out = {}
    for key, value in data.items():
        out[key] = tuple(value) if isinstance(value, list) and key != "options" else value
    return out


def spec_from_dict(
    data: Mapping[str, Any], source: str = "<dict>", *, chain: tuple[str, ...] = ()
) -> ControllerSpec:
    """Build a :class:`ControllerSpec` from plain data (a parsed TOML/YAML file).

    Data with ``extends`` is an overlay on another variant, resolved first (see
    :func:`resolve_overlay`); a relative ``extends`` path is taken from ``source``'s folder.
    ``chain`` is for :func:`load_spec`: the files being resolved above this one.

    Raises
    ------
    ConfigurationError
        Unknown keys, term names, term options, or invalid values; the message starts with
        ``source``.
    """
    try:
        if not isinstance(data, Mapping):
            raise ConfigurationError(f"the top level must be a table, got {type(data).__name__}")
        data = resolve_overlay(data, source, chain)
        unknown = sorted(set(data) - _TOP_KEYS, key=str)
        if unknown:
            known = sorted(_TOP_KEYS | set(OVERLAY_KEYS))
            raise ConfigurationError(f"unknown key(s) {_show(unknown)}; known: {known}")
        solver = SolverConfig(**_section(data.get("solver", {}), SolverConfig, "[solver]"))
        constraints = ConstraintConfig(
            **_section(data.get("constraints", {}), ConstraintConfig, "[constraints]")
        )
        observer = ObserverConfig(
            **_section(data.get("observer", {}), ObserverConfig, "[observer]")
        )
        mpc_kwargs = _section(
            data.get("mpc", {}), MpcConfig, "[mpc]", ("solver", "constraints", "observer")
        )
        mpc = MpcConfig(solver=solver, constraints=constraints, observer=observer, **mpc_kwargs)
        raw_terms = data.get("terms")
        if not isinstance(raw_terms, list) or not raw_terms:
            raise ConfigurationError("needs at least one [[terms]] entry (name and weight)")
        if len(raw_terms) > MAX_TERMS:
            raise ConfigurationError(f"{len(raw_terms)} [[terms]] entries (at most {MAX_TERMS})")
        terms = []
        for i, entry in enumerate(raw_terms):
            if not isinstance(entry, Mapping):
                raise ConfigurationError(f"terms[{i}] must be a table, got {_show(entry)}")
            entry = dict(entry)
            if "name" not in entry or "weight" not in entry:
                raise ConfigurationError(
                    f"terms[{i}] needs 'name' and 'weight', got {_show(entry)}"
                )
            name, weight, label = entry.pop("name"), entry.pop("weight"), entry.pop("label", None)
            try:
                terms.append(TermSpec(name, weight, tuple(entry.items()), label))
            except (TypeError, ConfigurationError) as exc:
                raise ConfigurationError(f"terms[{i}] ({_show(name)}): {exc}") from exc
        return ControllerSpec(
            name=data.get("name", Path(source).stem),
            terms=tuple(terms),
            mpc=mpc,
            reward_model=data.get("reward_model", "default"),
            description=data.get("description", ""),
        )
    except ConfigurationError as exc:
        raise ConfigurationError(f"{source}: {exc}") from exc
    except TypeError as exc:  # a value of the wrong type deep inside a dataclass
        raise ConfigurationError(f"{source}: {exc}") from exc


# ------------------------------------------------------------------------------- overlays
# A variant file may say ``extends = "mpc-learned"`` (a shipped variant) or ``extends =
# "base.toml"`` (a file beside it) and give only what differs: python-control's layered
# defaults, for variant files (STYLE.md, point 18). The base is resolved to a whole spec
# first (its own ``extends`` included), then the overlay is laid on its plain data
# (:func:`spec_to_dict`'s layout) and the result is checked as any file is.


def _base_spec(extends: Any, source: str, chain: tuple[str, ...]) -> ControllerSpec:
    """The spec ``extends`` names: a shipped variant, or a variant file in ``source``'s folder.

    A path must stay inside the extending file's folder (relative, no ``..``, no link out of
    it): an overlay reads only variant files beside or below the one the user passed.
    """
    from importlib import resources  # noqa: PLC0415 - only overlays need it

    where = f"extends {_show(extends)}"
    _text("extends", extends)
    if extends.lower().endswith(VARIANT_SUFFIXES):
        relative = Path(extends)
        folder = Path(source).parent
        inside = not relative.is_absolute() and ".." not in relative.parts
        if not inside or not (folder / relative).resolve().is_relative_to(folder.resolve()):
            raise ConfigurationError(
                f"{where}: a variant file must be a path inside the extending file's folder"
            )
        return load_spec(folder / relative, chain=chain)
    shipped = resources.files("mpc").joinpath("variants")
    entry = shipped.joinpath(f"{extends}.toml")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", extends) or not entry.is_file():
        names = sorted(e.name.removesuffix(".toml") for e in shipped.iterdir() if e.is_file())
        raise ConfigurationError(
            f"{where}: not a shipped variant (known: {', '.join(names)}) nor a "
            f"{'/'.join(VARIANT_SUFFIXES)} file"
        )
    with resources.as_file(entry) as path:
        return load_spec(path, chain=chain)


def _labels(data: Mapping[str, Any], key: str, known: list[str]) -> list[str]:
    """``data[key]``: a list of distinct labels of the base's terms."""
    labels = data.get(key, [])
    if not isinstance(labels, list) or not all(isinstance(x, str) for x in labels):
        raise ConfigurationError(f"{key} must be a list of term labels, got {_show(labels)}")
    stray = [x for x in labels if x not in known]
    if stray or len(set(labels)) != len(labels):
        raise ConfigurationError(
            f"{key} {_show(labels)} must name distinct terms of the base; its terms are {known}"
        )
    return labels


def _term_key(entry: Mapping[str, Any]) -> Any:
    return entry.get("label", entry.get("name"))


def _overlay_terms(base: list[dict[str, Any]], data: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The base's terms with the overlay's ``remove_terms``, ``replace_terms`` and ``terms``.

    Terms are matched by label (their name unless they have one). An overlay entry whose label
    is a base term's changes that term in place, key by key (a weight, an option), or, when
    the label is in ``replace_terms``, stands for it whole (options it leaves out are gone);
    any other entry is a new term, appended in the overlay's order.
    """
    keys = [_term_key(t) for t in base]
    remove = _labels(data, "remove_terms", keys)
    replace = _labels(data, "replace_terms", keys)
    if set(remove) & set(replace):
        raise ConfigurationError(f"a term cannot be both removed and replaced: {remove}")
    terms = {k: dict(t) for k, t in zip(keys, base, strict=True) if k not in remove}
    entries = data.get("terms", [])
    if not isinstance(entries, list) or len(entries) > MAX_TERMS:
        raise ConfigurationError(f"terms must be a list of at most {MAX_TERMS} tables")
    added, seen = [], set()
    for i, entry in enumerate(entries):
        key = _term_key(entry) if isinstance(entry, Mapping) else None
        if not isinstance(key, str) or key in seen:
            raise ConfigurationError(
                f"terms[{i}] must be a table with a name (or the label of a base term), its "
                f"label given once; got {_show(entry)}"
            )
        seen.add(key)
        if key in replace:
            terms[key] = dict(entry)
        elif key in terms:
            if entry.get("name", terms[key]["name"]) != terms[key]["name"]:
                raise ConfigurationError(
                    f"terms[{i}]: term {key!r} is a {terms[key]['name']!r}; an overlay cannot "
                    "change its name (remove_terms it and add a term with another label)"
                )
            labelled = "label" in terms[key]
            terms[key].update(entry)
            if not labelled and terms[key].get("label") == terms[key]["name"]:
                del terms[key]["label"]  # the label it already had, unwritten
        else:
            added.append(dict(entry))
    missing = [k for k in replace if k not in seen]
    if missing:
        raise ConfigurationError(f"replace_terms {missing}: no [[terms]] entry gives them")
    return [*terms.values(), *added]


def resolve_overlay(
    data: Mapping[str, Any], source: str = "<dict>", chain: tuple[str, ...] = ()
) -> Mapping[str, Any]:
    """``data`` laid over the spec it ``extends`` (``data`` itself when it extends nothing).

    Rules (docs/mpc.md, "Overlays"): ``name`` is the overlay's own (its file name when it
    gives none); ``description`` and ``reward_model`` replace the base's when given; each key
    of ``[mpc]``, ``[solver]``, ``[constraints]`` and ``[observer]`` replaces the base's
    (``solver.options`` option by option; a list is replaced whole); terms as
    :func:`_overlay_terms` says. ``extends`` names a shipped variant or a variant file inside
    ``source``'s folder, itself possibly an overlay, at most :data:`MAX_EXTENDS` deep.

    Raises
    ------
    ConfigurationError
        A base that does not load or does not exist, a path outside the folder, a cycle, too
        deep a chain, overlay keys without ``extends``, or terms that do not match the base.
    """
    if "extends" not in data:
        stray = [k for k in OVERLAY_KEYS if k in data]
        if stray:
            raise ConfigurationError(f"{', '.join(stray)} needs extends = a variant to change")
        return data
    base = spec_to_dict(_base_spec(data["extends"], source, chain))
    out: dict[str, Any] = {**base, "name": data.get("name", Path(source).stem)}
    for key, value in data.items():
        if key in base and isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise ConfigurationError(f"[{key}] must be a table, got {_show(value)}")
            table = out[key] = dict(base[key])
            for k, v in value.items():
                both = isinstance(v, Mapping) and isinstance(table.get(k), dict)
                table[k] = {**table[k], **v} if both else v  # solver.options, one by one
        elif key not in (*OVERLAY_KEYS, "terms"):
            out[key] = value  # name, description, reward_model; unknown keys are refused later
    out["terms"] = _overlay_terms(base["terms"], data)
    return out


def _yaml_problem(yaml: Any, text: str) -> str:
    """What makes YAML text unsafe to load, from its event stream (which is not recursive).

    An alias repeats a node without copying it: ten nested aliases of ten make a structure of
    10^10 nodes from a few hundred bytes, and a config has no use for them. Nesting deeper
    than :data:`~asv.untrusted.MAX_DEPTH` is refused here, before the loader (which recurses
    once per level, slowly) sees it.
    """
    depth = 0
    for event in yaml.parse(text, yaml.SafeLoader):
        if isinstance(event, yaml.AliasEvent):
            return "YAML aliases (*name) are not allowed here"
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                return f"nested deeper than {MAX_DEPTH} levels"
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
    return ""


def _parse_yaml(text: str, where: str) -> Any:
    try:
        import yaml  # noqa: PLC0415 - optional dependency
    except ModuleNotFoundError:
        raise ConfigurationError(
            f"{where}: reading YAML needs PyYAML (pip install pyyaml); or use TOML"
        ) from None
    try:
        problem = _yaml_problem(yaml, text)
        data = None if problem else yaml.safe_load(text)
    except yaml.YAMLError as exc:
        message = " ".join(str(exc).split())  # PyYAML's messages span several lines
        raise ConfigurationError(f"{where}: not valid YAML ({message})") from None
    except RecursionError:  # the composer recurses once per level of nesting
        raise ConfigurationError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:  # a timestamp such as 2001-13-45
        raise ConfigurationError(f"{where}: not valid YAML ({exc})") from None
    if problem:
        raise ConfigurationError(f"{where}: {problem}")
    check_shape(data, where)
    return data


def load_spec(path: str | Path, *, chain: tuple[str, ...] = ()) -> ControllerSpec:
    """Read a controller spec from a ``.toml`` file (or ``.yaml``/``.yml`` with PyYAML).

    The file is untrusted input: it is read within :data:`asv.untrusted.MAX_FILE_BYTES`, its
    nesting and strings are bounded, and every value is checked by the dataclasses (their
    limits and allow-lists) before anything is built. A file with ``extends`` is an overlay
    (:func:`resolve_overlay`); ``chain`` holds the files that extend this one (resolved
    paths), which bounds the chain and refuses a cycle.

    Raises
    ------
    ConfigurationError
        One line naming the file and the problem.
    """
    path = Path(path)
    here = str(path.resolve())
    if here in chain:
        cycle = " -> ".join(Path(p).name for p in (*chain, here))
        raise ConfigurationError(f"{path}: extends goes round in a circle ({cycle})")
    if len(chain) > MAX_EXTENDS:
        raise ConfigurationError(
            f"{path}: extends chains more than {MAX_EXTENDS} files deep ({len(chain)} above)"
        )
    text = read_text(path, "controller config file")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        data = parse_toml(text, str(path))
    elif suffix in (".yaml", ".yml"):
        data = _parse_yaml(text, str(path))
    else:
        raise ConfigurationError(f"{path}: controller configs are .toml or .yaml files")
    return spec_from_dict(data, str(path), chain=(*chain, here))


def spec_to_dict(spec: ControllerSpec) -> dict[str, Any]:
    """Plain, JSON/TOML-ready data of a spec; ``spec_from_dict`` reads it back."""

    def plain(obj: Any, exclude=()) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(obj):
            if f.name in exclude:
                continue
            value = getattr(obj, f.name)
            if value is None:
                # TOML has no null: omit what defaults to None, write "off" as an empty list.
                if f.default is not None:
                    out[f.name] = []
                continue
            if f.name == "options":
                value = dict(value)
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    terms = []
    for t in spec.terms:
        entry: dict[str, Any] = {"name": t.name, "weight": t.weight}
        if t.label:
            entry["label"] = t.label
        entry.update(
            {k: list(v) if isinstance(v, tuple) else v for k, v in t.options if v is not None}
        )
        terms.append(entry)
    return {
        "name": spec.name,
        "description": spec.description,
        "reward_model": spec.reward_model,
        "mpc": plain(spec.mpc, exclude=("solver", "constraints", "observer")),
        "solver": plain(spec.mpc.solver),
        "constraints": plain(spec.mpc.constraints),
        "observer": plain(spec.mpc.observer),
        "terms": terms,
    }


def _toml_string(text: str) -> str:
    """A TOML basic string: quote, backslash and control characters escaped."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    """A bare key if it is one, else quoted (``"ipopt.tol"`` is one key, not a dotted one)."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def spec_to_toml(spec: ControllerSpec) -> str:
    """The spec as a TOML file that :func:`load_spec` reads back (the shipped variants in
    ``mpc/variants/`` are written with it)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return _toml_string(v)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{ " + ", ".join(f"{_toml_key(k)} = {value(x)}" for k, x in v.items()) + " }"
        raise ConfigurationError(f"cannot write {_show(v)} to TOML")

    data = spec_to_dict(spec)
    lines = [f"# NMPC controller {spec.name!r} (see docs/mpc.md; mpc.config.load_spec reads it)"]
    for key in ("name", "description", "reward_model"):
        lines.append(f"{key} = {value(data[key])}")
    for table in ("mpc", "solver", "constraints", "observer"):
        lines += ["", f"[{table}]"]
        lines += [f"{k} = {value(v)}" for k, v in data[table].items() if v != {}]
    for term in data["terms"]:
        lines += ["", "[[terms]]"] + [f"{k} = {value(v)}" for k, v in term.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ overrides

_TABLES = {
    "mpc": MpcConfig,
    "solver": SolverConfig,
    "constraints": ConstraintConfig,
    "observer": ObserverConfig,
}
_NESTED = ("solver", "constraints", "observer")


def _parse_assignment(assignment: Any) -> tuple[list[str], Any]:
    """``dotted.key=VALUE`` as the key's parts and VALUE parsed as a TOML value."""
    where = f"override {_show(assignment)}"
    if not isinstance(assignment, str) or "=" not in assignment:
        raise ConfigurationError(f"{where}: expected dotted.key=VALUE")
    key, raw = (part.strip() for part in assignment.split("=", 1))
    parts = key.split(".")
    if not all(parts):
        raise ConfigurationError(f"{where}: {key!r} is not a dotted key")
    if "\n" in raw or "\r" in raw:
        raise ConfigurationError(f"{where}: the value must be one line")
    try:
        parsed = parse_toml(f"value = {raw}", where)
    except ConfigurationError:
        parsed = {}
    if set(parsed) != {"value"}:  # not a value, or "1\nother = 2" smuggling a second key
        raise ConfigurationError(
            f"{where}: {raw!r} is not a TOML value (numbers 1.5, booleans true, strings in "
            'quotes "mumps", lists [1, 2])'
        )
    return parts, parsed["value"]


def _assign(data: dict[str, Any], parts: list[str], value: Any, where: str) -> None:
    """Set ``parts`` in ``data`` (the layout of :func:`spec_to_dict`) to ``value``."""
    head = parts[0]
    if head in ("name", "description", "reward_model") and len(parts) == 1:
        data[head] = value
    elif head in _TABLES and len(parts) >= 2:
        table = data[head]
        if head == "solver" and parts[1] == "options" and len(parts) >= 3:
            # An option's name has dots of its own: solver.options.ipopt.tol is "ipopt.tol".
            table.setdefault("options", {})[".".join(parts[2:])] = value
            return
        known = {f.name for f in dataclasses.fields(_TABLES[head])} - set(
            _NESTED if head == "mpc" else ()
        )
        if len(parts) != 2 or parts[1] not in known:
            raise ConfigurationError(
                f"{where}: [{head}] has no key {'.'.join(parts[1:])!r}; known: {sorted(known)}"
            )
        if isinstance(table.get(parts[1]), dict):
            raise ConfigurationError(f"{where}: {head}.{parts[1]} is a table; set its keys")
        table[parts[1]] = value
    elif head == "terms" and len(parts) == 3:
        labels = {t.get("label", t["name"]): t for t in data["terms"]}
        term = labels.get(parts[1])
        if term is None:
            raise ConfigurationError(
                f"{where}: no term {parts[1]!r}; the terms are {sorted(labels)}"
            )
        if parts[2] in ("name", "label"):
            raise ConfigurationError(
                f"{where}: a term's name and label cannot be overridden (write a variant file)"
            )
        term[parts[2]] = value
    else:
        raise ConfigurationError(
            f"{where}: unknown key {'.'.join(parts)!r}; expected name, description, "
            "reward_model, mpc.<key>, solver.<key>, solver.options.<option>, "
            "constraints.<key>, observer.<key> or terms.<label>.<weight or option>"
        )


def apply_overrides(spec: ControllerSpec, assignments: Iterable[str]) -> ControllerSpec:
    """``spec`` with ``dotted.key=VALUE`` assignments applied (the CLI's ``--set``).

    Keys follow :func:`spec_to_dict`: ``mpc.horizon``, ``solver.max_iter``,
    ``solver.options.ipopt.mu_strategy`` (the rest of the key is the option's name),
    ``constraints.n_boxes``, ``observer.enabled``, ``name``, ``reward_model``, and a term by
    its label (its name unless it has one): ``terms.heading_alignment.weight``,
    ``terms.goal_pose.active_within``. VALUE is a TOML value: ``0``, ``1.5``, ``true``,
    ``"mumps"``, ``[1, 2]``. The result is validated as a file would be (limits, allow-lists).

    Examples
    --------
    >>> from mpc.controller import VARIANTS
    >>> spec = apply_overrides(VARIANTS["mpc-learned"], ["terms.heading_alignment.weight=0"])
    >>> spec.weights()["heading_alignment"]
    0.0

    Raises
    ------
    ConfigurationError
        One line naming the assignment: no ``=``, a value that is not TOML, a key that is not
        in the spec, or a result that does not validate (then the assignment after which the
        spec stopped being valid, and why).
    """
    data = spec_to_dict(spec)
    assignments = list(assignments)
    # Validate after each assignment: the result must be valid only at the end (solver.name
    # "rti" then constraints.collision "hard" is fine), and when it is not, the culprit is the
    # assignment after which it stayed invalid.
    culprit = None
    for assignment in assignments:
        parts, value = _parse_assignment(assignment)
        _assign(data, parts, value, f"override {_show(assignment)}")
        try:
            spec_from_dict(data, spec.name)
            culprit = None
        except ConfigurationError:
            culprit = assignment if culprit is None else culprit
    if culprit is None:
        return spec_from_dict(data, spec.name)
    return spec_from_dict(data, f"{spec.name} with override {_show(culprit)}")


#: Terms that pull the vessel toward the docking target: the goal pose, the route's distance
#: to go, and the learned maps (taught by demonstrations that end in the bay; the soft value
#: carries the goal beyond the horizon). Heading alignment turns the bow, velocity, effort,
#: smoothness and clearance only damp or repel.
PULLING_TERMS = ("goal_pose", "cost_to_go", "learned_reward", "soft_value")


def spec_warnings(spec: ControllerSpec) -> list[str]:
    """Warnings about a spec that is valid but will not dock (empty list: none).

    The rule: a term *pulls* toward the target if its name is in :data:`PULLING_TERMS` and
    its weight is > 0. Warned about: every term has weight 0 (the NMPC optimises nothing);
    no term pulls (the vessel is never asked to move); every pulling term has
    ``active_within`` (nothing pulls farther away than the largest of them); the only pulling
    terms are learned maps and ``reward_model`` is ``"random"`` (an untrained network).
    """
    if all(t.weight == 0 for t in spec.terms):
        return [f"{spec.name}: every cost term has weight 0: the NMPC optimises nothing"]
    pulling = [t for t in spec.terms if t.name in PULLING_TERMS and t.weight > 0]
    if not pulling:
        return [
            f"{spec.name}: no term pulls toward the target (none of {', '.join(PULLING_TERMS)} "
            "has a weight > 0): the vessel is never asked to reach the bay"
        ]
    warnings = []
    reach = [dict(t.options).get("active_within") for t in pulling]
    if all(r is not None for r in reach):
        warnings.append(
            f"{spec.name}: every term that pulls toward the target has active_within: "
            f"nothing pulls from farther than {max(reach):g} m"
        )
    if spec.reward_model == "random" and all(
        t.name in ("learned_reward", "soft_value") for t in pulling
    ):
        warnings.append(
            f"{spec.name}: only the learned maps pull toward the target and reward_model is "
            '"random" (an untrained network)'
        )
    return warnings
