"""The NMPC controller: reward maps -> smooth fields -> warm-started NLP -> first control.

Each control step (:meth:`NmpcController.act`):

1. features of the current state (and the last 5 s of positions) on the vessel-centred grid,
   the reward network's map ``R`` and the soft value map ``V_K`` (only when a cost term
   needs them: ``mpc-handcrafted`` never runs a network);
2. both maps normalised (``(M - M(vessel cell)) / spread(M)``) and fitted by cubic B-splines
   whose coefficients are NLP parameters (:mod:`mpc.field`);
3. the other parameters (previous command, target, nearest obstacle boxes, term weights times
   their activation) and the bounds (thrust, speed);
4. one solve of the NLP built once at construction (:func:`mpc.model.build_nlp`, plain
   ``nlpsol`` over SX), warm-started from the previous primal and dual solution shifted by one
   control period;
5. the first control of the plan. A failed solve (solver status, exception or non-finite
   result) never raises: the previous plan's control for this instant is used if the plan
   still covers it, else a saturated braking force against the current velocity; failures
   are counted and every step's status goes to :meth:`step_diagnostics`.

Variants are :class:`~mpc.config.ControllerSpec` objects registered by name in
:data:`VARIANTS` and in the controller registry (:mod:`asv.controllers`), see docs/mpc.md.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from asv.controllers import register
from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.vessel import CYBERSHIP_II, VesselParams
from mpc.config import (
    ConstraintConfig,
    ControllerSpec,
    MpcConfig,
    SolverConfig,
    TermSpec,
    load_spec,
)
from mpc.constraints import (
    CollisionAvoidance,
    RateLimits,
    SpeedLimits,
    disc_centres_numpy,
    hull_discs,
    nearest_boxes,
    obstacle_boxes,
    separating_halfplanes,
)
from mpc.field import FieldGrid, coeffs_to_vector, fit_coefficients, grid_centre
from mpc.model import NU, NX, BuildContext, PredictionModel, StepInputs, build_nlp, shift_rows

__all__ = [
    "VARIANTS",
    "FieldMaps",
    "NmpcController",
    "RewardFieldSource",
    "make_controller",
    "resolve_reward_model",
    "soft_value_last",
]

# Status codes in the diagnostics.
STATUS_OK, STATUS_MAX_ITER, STATUS_FAILED = 0, 1, 2
FALLBACK_NONE, FALLBACK_PLAN, FALLBACK_BRAKE = 0, 1, 2


# ------------------------------------------------------------------------ reward map fields


def soft_value_last(reward: np.ndarray, horizon: int, discount: float = 1.0) -> np.ndarray:
    """``V_K`` of :func:`irl.mdp.soft_value_iteration` alone, for one map, in float64.

    Same backup (``V_0 = r``, ``V_k = r + log sum_a exp(gamma V_{k-1}(s'(s, a)))`` over the
    stay move and the 8 neighbours that stay on the grid), computed in exp space without the
    policy tensor: with ``Z = exp(V - c)`` the sum over a 3 x 3 neighbourhood is the
    separable box sum ``T_H Z T_W`` (``T`` tridiagonal ones; a truncated band at the edges
    is exactly "off-grid moves are invalid"), so one backup is two small matrix products.
    ``Z`` is rescaled to a maximum of 1 every backup (the scale goes into ``c``), and floored
    at 1e-300: cells whose value is more than ~690 nats below the best cell of the map get
    that floor instead of their exact value (or -inf), which changes nothing the NMPC uses.
    About 8 times faster than the policy-producing iteration for K = 60 on 40 x 40.

    Parameters
    ----------
    reward : (H, W) array
    horizon : int
        K >= 0 moves to go.
    discount : float
        gamma in (0, 1].

    Returns
    -------
    (H, W) float64 array
    """
    r = np.asarray(reward, dtype=np.float64)
    if r.ndim != 2 or not np.all(np.isfinite(r)):
        raise ConfigurationError(f"reward must be a finite (H, W) map, got shape {r.shape}")
    h, w = r.shape
    t_h = np.eye(h) + np.eye(h, k=1) + np.eye(h, k=-1)
    t_w = np.eye(w) + np.eye(w, k=1) + np.eye(w, k=-1)
    r_max = float(r.max())
    e = np.exp(r - r_max)
    z, c = e.copy(), r_max  # V_0 = r = log(z) + c
    for _ in range(int(horizon)):
        if discount == 1.0:
            s, c_in = t_h @ z @ t_w, c
        else:
            s, c_in = t_h @ (z**discount) @ t_w, discount * c
        z = e * s
        m = float(z.max())
        z *= 1.0 / m
        np.maximum(z, 1e-300, out=z)
        c = r_max + c_in + math.log(m)
    return np.log(z) + c


@dataclass(frozen=True)
class FieldMaps:
    """The maps of one step and their fitted fields (values are normalised, see costs)."""

    reward: np.ndarray  # (H, W) raw reward map
    value: np.ndarray | None  # (H, W) raw soft value V_K, or None when not needed
    x_centres: np.ndarray  # (W,) m
    y_centres: np.ndarray  # (H,) m
    centre: tuple[float, float]  # grid centre (world, m): the fields' local origin
    reward_coeffs: np.ndarray  # (n_y n_x,) column-major
    value_coeffs: np.ndarray | None
    seconds: dict[str, float]  # features, network, value, fit


def _normalise(m: np.ndarray, cell: tuple[int, int], floor: float) -> np.ndarray:
    """``(m - m[cell]) / spread``, spread the 5-95 % inter-percentile range (>= floor)."""
    lo, hi = np.percentile(m, (5.0, 95.0))
    return (m - m[cell]) / max(float(hi - lo), floor)


class RewardFieldSource:
    """features -> reward network -> soft value -> normalised maps -> spline coefficients.

    Parameters
    ----------
    model : irl.model.RewardModel
        Gives ``grid``, ``horizon``, ``discount``, ``features(...)`` and ``reward_maps(...)``.
    config : MpcConfig
        Field sizes, value horizon, spread floor.
    """

    def __init__(self, model: Any, config: MpcConfig) -> None:
        self.model = model
        self.config = config
        off = model.grid.offsets()
        self.reward_grid = FieldGrid.covering(off, off, *config.reward_field)
        self.value_grid = FieldGrid.covering(off, off, *config.value_field)
        self.value_horizon = int(config.value_horizon or model.horizon)

    def compute(
        self, scenario: Scenario, state: np.ndarray, history: np.ndarray | None, value: bool
    ) -> FieldMaps:
        import torch  # noqa: PLC0415 - only controllers with a reward model need torch

        t0 = time.perf_counter()
        feats = self.model.features(scenario, state, history)
        t1 = time.perf_counter()
        with torch.no_grad():
            reward = self.model.reward_maps(feats[None])[0].to(torch.float64).numpy()
        t2 = time.perf_counter()
        v_map = soft_value_last(reward, self.value_horizon, self.model.discount) if value else None
        t3 = time.perf_counter()
        xs, ys = self.model.grid.cell_centres((float(state[0]), float(state[1])))
        cell = tuple(self.model.grid.world_to_cell(np.asarray(state[:2]), state[:2])[0])
        floor = self.config.spread_floor
        r_c = fit_coefficients(_normalise(reward, cell, floor), xs, ys, self.reward_grid)
        v_c = None
        if v_map is not None:
            v_c = fit_coefficients(_normalise(v_map, cell, floor), xs, ys, self.value_grid)
        t4 = time.perf_counter()
        return FieldMaps(
            reward=reward,
            value=v_map,
            x_centres=xs,
            y_centres=ys,
            centre=grid_centre(xs, ys),
            reward_coeffs=coeffs_to_vector(r_c),
            value_coeffs=None if v_c is None else coeffs_to_vector(v_c),
            seconds={"features": t1 - t0, "network": t2 - t1, "value": t3 - t2, "fit": t4 - t3},
        )


def resolve_reward_model(model: Any, spec: ControllerSpec) -> Any:
    """The reward model a controller uses: an instance, a keyword or a checkpoint path.

    ``model`` may be a reward model object (anything with ``predict``/``reward_maps``), None
    (the spec's ``reward_model``), ``"default"`` (the shipped checkpoint, :func:`irl.model.
    load_model`), ``"handcrafted"`` (:class:`irl.model.HandcraftedRewardModel`, horizon 60),
    ``"random"`` (an untrained network, seed 0, identity normalisation: plumbing and speed
    only) or a path to a checkpoint.
    """
    from irl.features import FeatureNormaliser, GridSpec  # noqa: PLC0415 - torch-heavy
    from irl.model import HandcraftedRewardModel, LearnedRewardModel, load_model  # noqa: PLC0415

    if model is not None and not isinstance(model, str | Path):
        if not hasattr(model, "reward_maps"):
            raise ConfigurationError(f"model must be a reward model or a path, got {model!r}")
        return model
    key = str(model) if model is not None else spec.reward_model
    if key == "default":
        return load_model(None)
    if key == "handcrafted":
        return HandcraftedRewardModel(GridSpec(), horizon=60)
    if key == "random":
        import torch  # noqa: PLC0415

        from irl.network import NetworkConfig, build_network  # noqa: PLC0415

        torch.manual_seed(0)
        net = build_network(NetworkConfig())
        return LearnedRewardModel(net, FeatureNormaliser((0.0,) * 9, (1.0,) * 9), GridSpec(), 60)
    return load_model(key)


# ------------------------------------------------------------------------------- the solver


#: The NLP functions a solver evaluates; with ``jit`` they are compiled to C (see below).
_NLP_FUNCTIONS = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}


def _cache_dir() -> Path:
    """Where compiled NLP functions are kept (``ASV_DOCKING_CACHE`` overrides)."""
    root = os.environ.get("ASV_DOCKING_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "asv-docking" / "nmpc"


def _compiled_functions(solver: ca.Function, flags: tuple[str, ...]) -> dict[str, ca.Function]:
    """The solver's derivative functions compiled to a shared library, cached on disk.

    The C code of ``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` is generated (about 1 s),
    hashed with the compiler flags and the CasADi version, and compiled once (tens of seconds
    to minutes: the expressions are unrolled over the horizon); later builds of the same
    problem structure load the cached library at once. Weights and maps are parameters, so
    they never change the code.
    """
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise ConfigurationError(f"solver.jit needs a C compiler; {cc!r} was not found (set CC)")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("nmpc_functions.c", {"with_header": False})
        for name in _NLP_FUNCTIONS.values():
            gen.add(solver.get_function(name))
        gen.generate(tmp + os.sep)
        source = Path(tmp, "nmpc_functions.c").read_bytes()
        key = hashlib.sha256(source + repr((flags, ca.__version__)).encode()).hexdigest()[:20]
        lib = _cache_dir() / f"nmpc_{key}.so"
        if not lib.is_file():
            lib.parent.mkdir(parents=True, exist_ok=True)
            partial = Path(tmp, lib.name)
            cmd = [cc, *flags, "-fPIC", "-shared", str(Path(tmp, "nmpc_functions.c")), "-o"]
            result = subprocess.run([*cmd, str(partial)], capture_output=True, text=True)
            if result.returncode != 0:
                raise ConfigurationError(f"compiling the NLP failed: {result.stderr[-500:]}")
            shutil.move(str(partial), lib.with_suffix(".tmp"))
            os.replace(lib.with_suffix(".tmp"), lib)  # atomic: another process may race us
    return {option: ca.external(name, str(lib)) for option, name in _NLP_FUNCTIONS.items()}


def _solver_options(cfg: SolverConfig, equality: list[bool]) -> tuple[str, dict]:
    common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
    if cfg.name == "ipopt":
        opts = {
            **common,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.max_iter,
            "ipopt.tol": cfg.tol,
            "ipopt.acceptable_tol": 10 * cfg.tol,
            "ipopt.acceptable_iter": 3,
            "ipopt.hessian_approximation": cfg.hessian,
        }
        if cfg.warm_start:
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": cfg.mu_init,
                    "ipopt.warm_start_bound_push": 1e-6,
                    "ipopt.warm_start_slack_bound_push": 1e-6,
                    "ipopt.warm_start_mult_bound_push": 1e-6,
                }
            )
    elif cfg.name == "fatrop":
        opts = {
            **common,
            "structure_detection": "auto",
            "equality": equality,
            "fatrop.print_level": 0,
            "fatrop.max_iter": cfg.max_iter,
            "fatrop.tol": cfg.tol,
            "fatrop.mu_init": cfg.mu_init if cfg.warm_start else 1e-1,
        }
        if cfg.warm_start:
            opts["fatrop.warm_start_init_point"] = True
    else:  # sqpmethod
        opts = {
            **common,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "max_iter": cfg.max_iter,
            "tol_du": cfg.tol,
            "tol_pr": cfg.tol,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "hessian_approximation": "exact" if cfg.hessian == "exact" else "limited-memory",
        }
    opts.update(dict(cfg.options))
    return cfg.name, opts


@dataclass
class _Plan:
    """The last successful solution (for warm starts and the fallback)."""

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    xs: np.ndarray  # (N+1, 6)
    us: np.ndarray  # (N, 3)
    age: int = 0  # control periods since it was computed


class NmpcController:
    """NMPC with swappable cost terms; the simulator's controller protocol.

    Parameters
    ----------
    spec : ControllerSpec
        Terms, weights and configuration.
    model : reward model, str, Path or None
        Where reward maps come from (see :func:`resolve_reward_model`); ignored when no term
        needs them.
    vessel : VesselParams
        The vessel (the plant's own parameters: the prediction model is built from them).
    extra_constraints : sequence, optional
        More constraint objects (:class:`mpc.constraints.ConstraintTerm`), e.g. for tests.
    record_maps_every : float or None
        Keep ``(t, FieldMaps)`` every this many seconds in :attr:`map_snapshots` (figures).

    Notes
    -----
    The NLP is built once here; :meth:`set_weight` changes a weight without rebuilding;
    another set of terms is another controller.
    """

    def __init__(
        self,
        spec: ControllerSpec,
        model: Any = None,
        vessel: VesselParams = CYBERSHIP_II,
        extra_constraints: tuple = (),
        record_maps_every: float | None = None,
    ) -> None:
        if not isinstance(spec, ControllerSpec):
            raise ConfigurationError(f"spec must be a ControllerSpec, got {type(spec).__name__}")
        self.spec = spec
        self.name = spec.name
        self.config = cfg = spec.mpc
        self.vessel = vessel
        self.record_maps_every = record_maps_every
        t0 = time.perf_counter()
        self.terms = {t.key: t.build() for t in spec.terms}
        self._weights = np.array([t.weight for t in spec.terms], dtype=float)
        needs_maps = any(term.maps for term in self.terms.values())
        self.needs_value = any("value" in term.maps for term in self.terms.values())
        self.reward_model = resolve_reward_model(model, spec) if needs_maps else None
        self.fields = RewardFieldSource(self.reward_model, cfg) if needs_maps else None

        self.model = PredictionModel(vessel, cfg.dt, cfg.substeps)
        offsets, radius = hull_discs(vessel.length, vessel.beam, cfg.constraints.n_discs)
        self.context = BuildContext(
            horizon=cfg.horizon,
            dt=cfg.dt,
            tau_max=tuple(float(v) for v in vessel.tau_max),
            disc_offsets=offsets,
            disc_radius=radius,
            n_boxes=cfg.constraints.n_boxes,
            reward_grid=self.fields.reward_grid if self.fields else None,
            value_grid=self.fields.value_grid if self.fields else None,
        )
        self.constraints = _constraints(cfg.constraints) + list(extra_constraints)
        self.nlp = build_nlp(self.model, self.context, self.terms, self.constraints)
        equality = list(self.nlp.lbg == self.nlp.ubg)
        plugin, opts = _solver_options(cfg.solver, equality)
        problem = {"x": self.nlp.w, "p": self.nlp.p, "f": self.nlp.f, "g": self.nlp.g}
        self.solver = ca.nlpsol("nmpc", plugin, problem, opts)
        if cfg.solver.jit:
            compiled = _compiled_functions(self.solver, cfg.solver.jit_flags)
            opts = {**opts, **compiled}
            self.solver = ca.nlpsol("nmpc", plugin, problem, opts)
        # A warm-started solve may get its own, smaller iteration limit (a real-time-iteration
        # flavour): the first solve of an episode, from a cold guess, keeps max_iter.
        self.warm_solver = self.solver
        warm_iter = cfg.solver.warm_max_iter
        if warm_iter is not None and warm_iter != cfg.solver.max_iter:
            key = {"ipopt": "ipopt.max_iter", "fatrop": "fatrop.max_iter"}.get(plugin, "max_iter")
            self.warm_solver = ca.nlpsol("nmpc_warm", plugin, problem, {**opts, key: warm_iter})
        self.build_seconds = time.perf_counter() - t0

        lay = self.nlp.layout
        self._shift = lay.shift_matrix(cfg.control_period / cfg.dt)
        self._lbx0 = np.full(lay.size, -np.inf)
        self._ubx0 = np.full(lay.size, np.inf)
        tau_max = np.asarray(vessel.tau_max, dtype=float)
        for k in range(cfg.horizon):
            self._lbx0[lay.u_index(k)] = -tau_max
            self._ubx0[lay.u_index(k)] = tau_max
        if cfg.constraints.slack_l1 > 0:
            # With an L1 term the slack needs its bound s >= 0; with the quadratic penalty
            # alone a negative slack only tightens its constraint and costs more, so the
            # bound is redundant and IPOPT gets fewer complementarity pairs.
            for k in range(1, cfg.horizon + 1):
                self._lbx0[lay.s_index(k)] = 0.0
        self._x_idx = np.stack([lay.x_index(k) for k in range(cfg.horizon + 1)])
        self._tau_max = tau_max
        self._scenario: Scenario | None = None
        self.failures = 0
        self._diag: dict[str, float] = {}

    # ------------------------------------------------------------------------ protocol
    def reset(self, scenario: Scenario) -> None:
        """Start an episode in ``scenario``: clears the plan, history and counters."""
        self._scenario = scenario
        self._boxes = obstacle_boxes(scenario)
        self._plan: _Plan | None = None
        self._tau_prev = np.zeros(NU)
        dt = self.config.control_period
        n_back = int(round(self.reward_model.grid.history_s / dt)) if self.reward_model else 0
        self._history: deque = deque(maxlen=n_back + 1)
        self.failures = 0
        self.max_iter_steps = 0
        self.last_failure = ""  # why the last failed solve failed
        self.map_snapshots: list[tuple[float, FieldMaps]] = []
        self._next_snapshot = 0.0
        self._diag = {}

    @property
    def planned_path(self) -> None:
        """No global path: the NMPC plans over its horizon only (see :attr:`last_plan`)."""
        return None

    @property
    def last_plan(self) -> np.ndarray | None:
        """Predicted states (N+1, 6) of the last successful solve."""
        return None if self._plan is None else self._plan.xs.copy()

    def set_weight(self, label: str, weight: float) -> None:
        """Change one term's weight (a parameter: no rebuild)."""
        keys = self.nlp.term_keys
        if label not in keys:
            raise ConfigurationError(f"no cost term {label!r}; terms: {list(keys)}")
        is_number = isinstance(weight, int | float) and not isinstance(weight, bool)
        if not (is_number and math.isfinite(weight) and weight >= 0):
            raise ConfigurationError(f"weight of {label!r} must be finite and >= 0, got {weight}")
        self._weights[keys.index(label)] = float(weight)

    def step_diagnostics(self) -> dict[str, float]:
        return dict(self._diag)

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        """Force (3,) for ``state`` [x, y, psi, u, v, r]; never raises on a solver failure."""
        if self._scenario is None:
            raise RuntimeError("act() before reset()")
        t_start, cpu_start = time.perf_counter(), time.process_time()
        state = np.asarray(state, dtype=float).reshape(NX)
        self._history.append(state[:2].copy())
        timing = {"features": 0.0, "network": 0.0, "value": 0.0, "fit": 0.0}
        inputs = StepInputs(t=float(t), state=state, scenario=self._scenario)

        plan = self._plan
        if plan is not None:
            plan.age += 1
        # Warm start: the last plan shifted by the time since it was computed.
        x_init = state.copy()
        if plan is not None:
            shift = (
                self._shift
                if plan.age == 1
                else self.nlp.layout.shift_matrix(
                    plan.age * self.config.control_period / self.config.dt
                )
            )
            w0 = shift @ plan.w
            lam_x0 = shift @ plan.lam_x
            lam_g0 = shift_rows(self.nlp.g_blocks, plan.lam_g, plan.age * self._frac)
            # Keep psi continuous with the plan (the plant wraps it to (-pi, pi]).
            psi_plan = w0[self._x_idx[0, 2]]
            x_init[2] += 2 * math.pi * round((psi_plan - x_init[2]) / (2 * math.pi))
        else:
            zero_u = np.zeros((self.config.horizon, NU))
            xs = self.model.rollout(x_init, zero_u)
            w0 = self.nlp.layout.pack(xs, zero_u)
            lam_x0 = np.zeros(self.nlp.layout.size)
            lam_g0 = np.zeros(len(self.nlp.lbg))
        w0[self._x_idx[0]] = x_init
        inputs.state = x_init

        status, fallback, solve_s, iters, slack, cost = STATUS_FAILED, FALLBACK_NONE, 0.0, 0, 0.0, 0
        tau = None
        message = ""
        try:
            p = self._parameters(inputs, w0[self._x_idx], timing)
            lbx, ubx = self._bounds(inputs)
            solver = self.solver if plan is None else self.warm_solver
            s0 = time.perf_counter()
            sol = solver(
                x0=w0,
                p=p,
                lbx=lbx,
                ubx=ubx,
                lbg=self.nlp.lbg,
                ubg=self.nlp.ubg,
                lam_x0=lam_x0,
                lam_g0=lam_g0,
            )
            solve_s = time.perf_counter() - s0
            stats = solver.stats()
            iters = int(stats.get("iter_count", 0))
            w = np.asarray(sol["x"]).reshape(-1)
            g = np.asarray(sol["g"]).reshape(-1)
            status, message = self._judge(stats, w, g, lbx, ubx)
            if status != STATUS_FAILED:
                xs, us, ss = self.nlp.layout.unpack(w)
                self._plan = _Plan(
                    w=w,
                    lam_x=np.asarray(sol["lam_x"]).reshape(-1),
                    lam_g=np.asarray(sol["lam_g"]).reshape(-1),
                    xs=xs,
                    us=us,
                )
                tau = np.clip(us[0], -self._tau_max, self._tau_max)
                slack = max(0.0, float(ss.max())) if ss.size else 0.0
                cost = float(sol["f"])
        except Exception as exc:  # noqa: BLE001 - a failed solve must not end the episode
            status, message = STATUS_FAILED, f"{type(exc).__name__}: {exc}"
        if status == STATUS_MAX_ITER:
            self.max_iter_steps += 1
        if tau is None:
            self.failures += 1
            tau, fallback = self._fallback(state)
            self.last_failure = message
        self._tau_prev = tau.copy()
        step_s = time.perf_counter() - t_start
        self._diag = {
            "step_ms": 1e3 * step_s,
            "step_cpu_ms": 1e3 * (time.process_time() - cpu_start),
            "solve_ms": 1e3 * solve_s,
            "features_ms": 1e3 * timing["features"],
            "network_ms": 1e3 * timing["network"],
            "value_ms": 1e3 * timing["value"],
            "fit_ms": 1e3 * timing["fit"],
            "status": float(status),
            "fallback": float(fallback),
            "iterations": float(iters),
            "slack_max_m": slack,
            "cost": cost,
            "solver_failures": float(self.failures),
        }
        return tau

    # ------------------------------------------------------------------------- helpers
    @property
    def _frac(self) -> float:
        return self.config.control_period / self.config.dt

    def _parameters(self, inputs: StepInputs, reference: np.ndarray, timing: dict) -> np.ndarray:
        names = self.nlp.params.slices
        state = inputs.state
        values: dict[str, np.ndarray] = {"tau_prev": self._tau_prev}
        gates = np.array([term.gate(inputs) for term in self.terms.values()])
        values["weights"] = self._weights * gates
        if "target" in names:
            values["target"] = np.asarray(self._scenario.target, dtype=float)
        if "halfplanes" in names:
            # Reference poses x_1..x_N: the warm start (shifted plan or zero-input rollout).
            ref = reference[1:]
            boxes = nearest_boxes(self._boxes, reference[:, :2], self.context.n_boxes)
            centres = disc_centres_numpy(ref, self.context.disc_offsets)  # (N, discs, 2)
            clearance = self.context.disc_radius + self.config.constraints.margin
            planes = separating_halfplanes(boxes, centres, clearance)  # (N, discs, K, 3)
            values["halfplanes"] = planes.reshape(-1)
        if self.fields is not None:
            hist = np.array(self._history)
            maps = self.fields.compute(self._scenario, state, hist, self.needs_value)
            timing.update(maps.seconds)
            self._maps = maps
            for kind in ("reward", "value"):
                if f"{kind}_coeffs" in names:
                    values[f"{kind}_coeffs"] = getattr(maps, f"{kind}_coeffs")
                    values[f"{kind}_centre"] = np.asarray(maps.centre)
            if self.record_maps_every is not None and inputs.t >= self._next_snapshot - 1e-9:
                self.map_snapshots.append((inputs.t, maps))
                self._next_snapshot = inputs.t + self.record_maps_every
        for owner in [*self.terms.values(), *self.constraints]:
            values.update(owner.values(inputs))
        return self.nlp.params.pack(values)

    def _bounds(self, inputs: StepInputs) -> tuple[np.ndarray, np.ndarray]:
        lbx, ubx = self._lbx0.copy(), self._ubx0.copy()
        lbs, ubs = lbx[self._x_idx], ubx[self._x_idx]  # (N+1, 6) copies
        for c in self.constraints:
            c.variable_bounds(inputs, lbs, ubs)
        lbs[0] = ubs[0] = inputs.state
        lbx[self._x_idx], ubx[self._x_idx] = lbs, ubs
        return lbx, ubx

    def _judge(self, stats: dict, w: np.ndarray, g: np.ndarray, lbx, ubx) -> tuple[int, str]:
        """Status of a solve: success, accepted at max_iter, or failed (with a reason)."""
        ret = str(stats.get("return_status", ""))
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
            return STATUS_FAILED, f"non-finite solution ({ret})"
        if stats.get("success", False):
            return STATUS_OK, ret
        cfg = self.config.solver
        max_iter = ret in (
            "Maximum_Iterations_Exceeded",
            "Maximum iterations reached",
            "SOLVER_RET_LIMITED",
            "MAX_ITER",
        )
        if max_iter and cfg.accept_max_iter:
            tol = cfg.feasibility_tol
            viol = max(
                float(np.max(np.maximum(self.nlp.lbg - g, 0.0), initial=0.0)),
                float(np.max(np.maximum(g - self.nlp.ubg, 0.0), initial=0.0)),
                float(np.max(np.maximum(lbx - w, 0.0), initial=0.0)),
                float(np.max(np.maximum(w - ubx, 0.0), initial=0.0)),
            )
            if viol <= tol:
                return STATUS_MAX_ITER, ret
            return STATUS_FAILED, f"{ret} with constraint violation {viol:.3g}"
        return STATUS_FAILED, ret or "solver failed"

    def _fallback(self, state: np.ndarray) -> tuple[np.ndarray, int]:
        """The previous plan's control for now if it still covers now, else braking."""
        plan = self._plan
        if plan is not None:
            k = int(math.floor(plan.age * self._frac + 1e-9))
            if k < len(plan.us):
                return np.clip(plan.us[k], -self._tau_max, self._tau_max), FALLBACK_PLAN
        gain = np.asarray(self.config.braking_gain)
        return np.clip(-gain * state[3:6], -self._tau_max, self._tau_max), FALLBACK_BRAKE


def _constraints(cfg: ConstraintConfig) -> list[Any]:
    out: list[Any] = []
    if cfg.collision != "off":
        out.append(CollisionAvoidance(cfg.collision, cfg.slack_l1, cfg.slack_l2))
    if cfg.speed_limits is not None:
        out.append(SpeedLimits(*cfg.speed_limits))
    if cfg.tau_rate_max is not None:
        out.append(RateLimits(cfg.tau_rate_max))
    return out


# -------------------------------------------------------------------------------- variants


def _terms(*entries: tuple) -> tuple[TermSpec, ...]:
    return tuple(TermSpec(name, weight, tuple(opts.items())) for name, weight, opts in entries)


#: Terms for the final approach that docking within 0.2 m / 10 deg at rest needs.
_DOCKING_TERMS = (
    ("goal_pose", 4.0, {"active_within": 1.5, "ramp": 0.5, "heading_weight": 1.0}),
    (
        "velocity",
        1.0,
        {"active_within": 1.0, "ramp": 0.5, "stage_cost": False, "terminal_factor": 1.0},
    ),
)

# mpc-learned's terms, shared by its cheaper compiled twin.
_LEARNED_TERMS = _terms(
    ("learned_reward", 1.0, {}),
    ("soft_value", 2.0, {}),
    ("effort", 0.05, {}),
    ("smoothness", 0.5, {}),
    ("heading_alignment", 0.5, {}),
    ("clearance", 0.5, {}),
    *_DOCKING_TERMS,
)

VARIANTS: dict[str, ControllerSpec] = {
    "mpc-learned": ControllerSpec(
        name="mpc-learned",
        description="learned reward field + soft-value terminal + effort/smoothness, with goal "
        "pose and terminal velocity near the target, heading alignment and clearance",
        terms=_LEARNED_TERMS,
    ),
    "mpc-handcrafted": ControllerSpec(
        name="mpc-handcrafted",
        description="goal distance and heading + clearance + effort/smoothness; no learning",
        terms=_terms(
            ("goal_pose", 1.0, {"heading_weight": 0.5}),
            ("heading_alignment", 0.5, {}),
            ("clearance", 0.5, {}),
            ("effort", 0.05, {}),
            ("smoothness", 0.5, {}),
            (
                "velocity",
                1.0,
                {"active_within": 1.0, "ramp": 0.5, "stage_cost": False, "terminal_factor": 1.0},
            ),
        ),
        reward_model="handcrafted",
    ),
    "mpc-learned-fast": ControllerSpec(
        name="mpc-learned-fast",
        description="mpc-learned's terms on a cheaper problem: 12 x 12 reward field, 3 "
        "obstacle boxes, NLP derivatives compiled to C (first build compiles, then cached)",
        terms=_LEARNED_TERMS,
        mpc=MpcConfig(
            reward_field=(12, 12),
            solver=SolverConfig(jit=True),
            constraints=ConstraintConfig(n_boxes=3),
        ),
    ),
    "mpc-learned-map-only": ControllerSpec(
        name="mpc-learned-map-only",
        description="learned reward field + soft-value terminal + effort/smoothness/clearance "
        "only: what the learned maps achieve without any term that knows the target",
        terms=_terms(
            ("learned_reward", 1.0, {}),
            ("soft_value", 2.0, {}),
            ("effort", 0.05, {}),
            ("smoothness", 0.5, {}),
            ("clearance", 0.5, {}),
        ),
    ),
    "mpc-learned-no-value": ControllerSpec(
        name="mpc-learned-no-value",
        description="mpc-learned without the soft-value terminal: the goal is seen only "
        "through the reward map within the horizon",
        terms=_terms(
            ("learned_reward", 1.0, {}),
            ("effort", 0.05, {}),
            ("smoothness", 0.5, {}),
            ("heading_alignment", 0.5, {}),
            ("clearance", 0.5, {}),
            *_DOCKING_TERMS,
        ),
    ),
}


def make_controller(
    spec: ControllerSpec | str | Path,
    model: Any = None,
    vessel: VesselParams = CYBERSHIP_II,
    mpc: MpcConfig | None = None,
    weights: dict[str, float] | None = None,
    **options: Any,
) -> NmpcController:
    """An NMPC controller from a spec, a variant name or a config file path.

    Parameters
    ----------
    spec : ControllerSpec, variant name (see :data:`VARIANTS`) or path to a .toml/.yaml file
    model : reward model, path or keyword (see :func:`resolve_reward_model`)
    vessel : VesselParams
    mpc : MpcConfig, optional
        Replaces the spec's configuration.
    weights : dict label -> weight, optional
        Replaces term weights (unknown labels raise).
    **options
        ``extra_constraints``, ``record_maps_every`` (see :class:`NmpcController`).
    """
    if isinstance(spec, str) and spec in VARIANTS:
        spec = VARIANTS[spec]
    elif isinstance(spec, str | Path):
        spec = load_spec(spec)
    if not isinstance(spec, ControllerSpec):
        raise ConfigurationError(f"not a controller spec, variant name or file: {spec!r}")
    if mpc is not None:
        spec = replace(spec, mpc=mpc)
    if weights:
        labels = {t.key for t in spec.terms}
        unknown = sorted(set(weights) - labels)
        if unknown:
            raise ConfigurationError(f"no cost term(s) {unknown} in {spec.name}: {sorted(labels)}")
        spec = replace(
            spec,
            terms=tuple(
                replace(t, weight=weights[t.key]) if t.key in weights else t for t in spec.terms
            ),
        )
    allowed = {"extra_constraints", "record_maps_every"}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ConfigurationError(
            f"unknown controller option(s) {unknown}; known: {sorted(allowed)}"
        )
    return NmpcController(spec, model=model, vessel=vessel, **options)


def _factory(name: str):
    def build(model: Any = None, **options: Any) -> NmpcController:
        return make_controller(name, model=model, **options)

    build.__name__ = f"build_{name.replace('-', '_')}"
    build.__doc__ = f"The registry's {name!r}: {VARIANTS[name].description}."
    return build


for _name in VARIANTS:
    register(_name)(_factory(_name))
