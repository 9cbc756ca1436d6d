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
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asv.errors import ConfigurationError

__all__ = [
    "ConstraintConfig",
    "ControllerSpec",
    "MpcConfig",
    "ObserverConfig",
    "SolverConfig",
    "TermSpec",
    "load_spec",
    "spec_from_dict",
    "spec_to_dict",
    "spec_to_toml",
]

SOLVERS = ("ipopt", "fatrop", "sqpmethod", "rti")
QP_SOLVERS = ("hpipm",)


def _number(where: str, value: Any, minimum: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigurationError(f"{where} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigurationError(f"{where} must be finite, got {value!r}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ConfigurationError(
            f"{where} must be {'>' if strict else '>='} {minimum}, got {value}"
        )
    return value


def _integer(where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigurationError(f"{where} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _numbers(where: str, value: Any, n: int, minimum: float | None = 0.0, strict=True) -> tuple:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ConfigurationError(f"{where} must be a list of {n} numbers, got {value!r}")
    return tuple(_number(f"{where}[{i}]", v, minimum, strict) for i, v in enumerate(value))


@dataclass(frozen=True)
class SolverConfig:
    """Which NLP solver runs the problem, and its options.

    Attributes
    ----------
    name : str
        ``"ipopt"`` (interior point, default), ``"fatrop"`` (structure-exploiting interior
        point; needs ``collision != "soft"`` for its stage structure) or ``"sqpmethod"`` (SQP
        with the ``qrqp`` QP solver).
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
        Compiler flags for ``jit``.
    options : tuple of (key, value)
        Extra plugin options passed verbatim, e.g. ``(("ipopt.linear_solver", "mumps"),)``.
    qp_solver : str or None
        ``"rti"`` only: the QP solver of the real-time iteration (``"hpipm"``, the default).
    hessian_floor : float or None
        ``"rti"`` only: smallest eigenvalue kept in each stage's Hessian block (default 1e-4).

    With ``name = "rti"`` (:mod:`mpc.rti`) the problem is the stage-wise OCP of
    :mod:`mpc.ocp`, one SQP iteration per control step, with IPOPT (the other options above)
    as the first solve of an episode and the fallback; ``feasibility_tol`` is then the
    largest constraint violation of an accepted RTI iterate.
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
                f"solver.qp_solver {self.qp_solver!r} unknown; known: {QP_SOLVERS}"
            )
        if self.hessian_floor is not None:
            _number("solver.hessian_floor", self.hessian_floor, 0.0, strict=True)
        if self.name not in SOLVERS:
            raise ConfigurationError(f"solver.name {self.name!r} unknown; known: {SOLVERS}")
        _integer("solver.max_iter", self.max_iter, 0)
        if self.warm_max_iter is not None:
            _integer("solver.warm_max_iter", self.warm_max_iter, 1)
        _number("solver.tol", self.tol, 0.0, strict=True)
        _number("solver.mu_init", self.mu_init, 0.0, strict=True)
        _number("solver.feasibility_tol", self.feasibility_tol, 0.0, strict=True)
        if self.hessian not in ("exact", "limited-memory"):
            raise ConfigurationError(
                f"solver.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}"
            )
        if isinstance(self.jit_flags, str) or not all(isinstance(f, str) for f in self.jit_flags):
            raise ConfigurationError(
                f"solver.jit_flags must be a list of strings, got {self.jit_flags!r}"
            )
        object.__setattr__(self, "jit_flags", tuple(self.jit_flags))
        opts = self.options.items() if isinstance(self.options, Mapping) else self.options
        try:
            opts = tuple((str(k), v) for k, v in opts)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"solver.options must be a table of option names, got {self.options!r}"
            ) from exc
        object.__setattr__(self, "options", opts)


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
    """

    collision: str = "soft"
    margin: float = 0.05
    n_boxes: int = 6
    n_discs: int = 3
    slack_l1: float = 0.0
    slack_l2: float = 1.0e4
    speed_limits: tuple[float, float, float, float] | None = (0.4, 0.2, 0.2, 0.15)
    tau_rate_max: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.collision not in ("soft", "hard", "off"):
            raise ConfigurationError(
                f"constraints.collision must be 'soft', 'hard' or 'off', got {self.collision!r}"
            )
        _number("constraints.margin", self.margin, 0.0)
        _integer("constraints.n_boxes", self.n_boxes, 1)
        _integer("constraints.n_discs", self.n_discs, 1)
        _number("constraints.slack_l1", self.slack_l1, 0.0)
        _number("constraints.slack_l2", self.slack_l2, 0.0)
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
            _numbers("observer.initial_bias_std", self.initial_bias_std, 3, 0.0, strict=True),
        )
        for f in dataclasses.fields(self):
            if f.name in ("enabled", "initial_bias_std", "substeps"):
                continue
            object.__setattr__(
                self, f.name, _number(f"observer.{f.name}", getattr(self, f.name), 0.0, True)
            )
        _integer("observer.substeps", self.substeps, 1)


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
        _integer("mpc.horizon", self.horizon, 1)
        _number("mpc.dt", self.dt, 0.0, strict=True)
        _integer("mpc.substeps", self.substeps, 1)
        _number("mpc.control_period", self.control_period, 0.0, strict=True)
        if self.control_period > self.dt + 1e-12:
            raise ConfigurationError(
                f"mpc.control_period ({self.control_period} s) must not exceed mpc.dt ({self.dt} s)"
            )
        for key in ("reward_field", "value_field"):
            value = getattr(self, key)
            if not isinstance(value, list | tuple) or len(value) != 2:
                raise ConfigurationError(f"mpc.{key} must be [n_x, n_y], got {value!r}")
            object.__setattr__(
                self, key, tuple(_integer(f"mpc.{key}[{i}]", v, 4) for i, v in enumerate(value))
            )
        if self.value_horizon is not None:
            _integer("mpc.value_horizon", self.value_horizon, 1)
        _number("mpc.spread_floor", self.spread_floor, 0.0, strict=True)
        object.__setattr__(
            self, "braking_gain", _numbers("mpc.braking_gain", self.braking_gain, 3, 0.0, False)
        )
        _integer("mpc.max_consecutive_failures", self.max_consecutive_failures, 0)
        if self.map_every is not None:
            _integer("mpc.map_every", self.map_every, 1)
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
        if self.solver.name == "rti" and self.constraints.collision == "soft":
            raise ConfigurationError(
                "solver 'rti' needs constraints.collision 'hard' or 'off' (a slack per stage "
                "couples two stages of the OCP)"
            )
        if self.solver.name == "fatrop" and self.constraints.collision == "soft":
            raise ConfigurationError(
                "solver 'fatrop' needs constraints.collision 'hard' or 'off' (the soft "
                "collision slack breaks fatrop's stage structure)"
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
            raise ConfigurationError(f"term name must be a string, got {self.name!r}")
        where = f"term {self.label or self.name!r}"
        _number(f"{where} weight", self.weight, 0.0)
        object.__setattr__(self, "weight", float(self.weight))
        opts = self.options.items() if isinstance(self.options, Mapping) else self.options
        opts = tuple((str(k), tuple(v) if isinstance(v, list) else v) for k, v in opts)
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
        terms = tuple(self.terms)
        if not terms:
            raise ConfigurationError(f"controller {self.name!r} needs at least one cost term")
        keys = [t.key for t in terms]
        dupes = sorted({k for k in keys if keys.count(k) > 1})
        if dupes:
            raise ConfigurationError(
                f"controller {self.name!r}: term labels must be unique, repeated: {dupes} "
                "(give a 'label' to use a term twice)"
            )
        object.__setattr__(self, "terms", terms)
        if not isinstance(self.reward_model, str) or not self.reward_model:
            raise ConfigurationError(f"reward_model must be a string, got {self.reward_model!r}")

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


def _section(data: Mapping[str, Any], cls: type, where: str, exclude=()) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigurationError(f"{where} must be a table, got {data!r}")
    known = {f.name for f in dataclasses.fields(cls)} - set(exclude)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigurationError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    out = {}
    for key, value in data.items():
        out[key] = tuple(value) if isinstance(value, list) and key != "options" else value
    return out


def spec_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> ControllerSpec:
    """Build a :class:`ControllerSpec` from plain data (a parsed TOML/YAML file).

    Raises
    ------
    ConfigurationError
        Unknown keys, term names, term options, or invalid values; the message starts with
        ``source``.
    """
    try:
        if not isinstance(data, Mapping):
            raise ConfigurationError(f"the top level must be a table, got {type(data).__name__}")
        unknown = sorted(set(data) - _TOP_KEYS)
        if unknown:
            raise ConfigurationError(f"unknown key(s) {unknown}; known: {sorted(_TOP_KEYS)}")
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
        terms = []
        for i, entry in enumerate(raw_terms):
            if not isinstance(entry, Mapping):
                raise ConfigurationError(f"terms[{i}] must be a table, got {entry!r}")
            entry = dict(entry)
            if "name" not in entry or "weight" not in entry:
                raise ConfigurationError(f"terms[{i}] needs 'name' and 'weight', got {entry}")
            name, weight, label = entry.pop("name"), entry.pop("weight"), entry.pop("label", None)
            try:
                terms.append(TermSpec(name, weight, tuple(entry.items()), label))
            except (TypeError, ConfigurationError) as exc:
                raise ConfigurationError(f"terms[{i}] ({name!r}): {exc}") from exc
        return ControllerSpec(
            name=str(data.get("name", Path(source).stem)),
            terms=tuple(terms),
            mpc=mpc,
            reward_model=data.get("reward_model", "default"),
            description=str(data.get("description", "")),
        )
    except ConfigurationError as exc:
        raise ConfigurationError(f"{source}: {exc}") from exc
    except TypeError as exc:  # a value of the wrong type deep inside a dataclass
        raise ConfigurationError(f"{source}: {exc}") from exc


def load_spec(path: str | Path) -> ControllerSpec:
    """Read a controller spec from a ``.toml`` file (or ``.yaml``/``.yml`` with PyYAML)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"{path}: no such controller config file")
    suffix = path.suffix.lower()
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigurationError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); controller configs are "
            "TOML or YAML text"
        ) from exc
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigurationError(f"{path}: not valid TOML ({exc})") from exc
    elif suffix in (".yaml", ".yml"):
        try:
            import yaml  # noqa: PLC0415 - optional dependency
        except ModuleNotFoundError as exc:
            raise ConfigurationError(
                f"{path}: reading YAML needs PyYAML (pip install pyyaml); or use TOML"
            ) from exc
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigurationError(f"{path}: not valid YAML ({exc})") from exc
    else:
        raise ConfigurationError(f"{path}: controller configs are .toml or .yaml files")
    return spec_from_dict(data, str(path))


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


def spec_to_toml(spec: ControllerSpec) -> str:
    """The spec as a TOML file that :func:`load_spec` reads back (the shipped variants in
    ``mpc/variants/`` are written with it)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        raise ConfigurationError(f"cannot write {v!r} to TOML")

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
