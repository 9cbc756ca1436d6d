"""The NMPC controller: reward maps -> smooth fields -> warm-started NLP -> first control.

Each control step (:meth:`NmpcController.act`):

1. the reward and soft value fields of the current state, when a cost term needs them
   (:class:`mpc.reward_field.RewardFieldSource`; ``mpc-handcrafted`` never runs a network);
2. the other parameters (previous command, target, separating half-planes to the nearest
   obstacle boxes, term weights times their activation, the disturbance estimate) and the
   bounds (thrust, speed). With the variant's ``[observer]`` enabled, the disturbance
   observer (:class:`mpc.observer.DisturbanceObserver`) is updated first with the measured
   state and the force commanded at the previous step, and the prediction model is given its
   estimate of the world current and the body force bias (offset-free NMPC); a non-finite
   measurement is not used by the filter;
3. the solver strategy's feedback (:mod:`mpc.strategy`, chosen by ``solver.name``) on the
   problem built once at construction (:func:`mpc.problem.build_nlp` over the strategy's
   transcription): one IPOPT (or other ``nlpsol``, or MPPI) solve warm-started from the
   previous primal and dual solution shifted by one control period, or the real-time
   iteration's QP prepared at the end of the previous step;
4. the first control of the plan, then the strategy's preparation of the next step (nothing
   for a full solve). Only the solve itself may fail quietly: a failed solve
   (solver status, an error from inside the solver call, a non-finite result) or a state that
   cannot be solved from (NaN or infinite) uses the previous plan's control for this instant
   if the plan still covers it, else a saturated braking force against the current velocity;
   after ``max_consecutive_failures`` such steps in a row the next one raises
   :class:`asv.errors.SolverFailure`. Anything else (a bug in a cost term, a constraint or
   the map pipeline) propagates, and Ctrl-C during a solve raises ``KeyboardInterrupt``.

The variants are the TOML files of ``mpc/variants/`` (:mod:`mpc.registry`, re-exported here
as :data:`VARIANTS`), registered by name in the controller registry (:mod:`asv.controllers`);
see docs/mpc.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from asv.errors import ConfigurationError, SolverFailure
from asv.features import TRAFFIC_LEADS_S
from asv.harbour import Scenario
from asv.history import HistoryWindow
from asv.traffic_tracker import TrafficTracker
from asv.vessel import CYBERSHIP_II, VesselParams, angle_near
from mpc.config import ConstraintConfig, ControllerSpec, MpcConfig, load_spec
from mpc.constraints import (
    CollisionAvoidance,
    RateLimits,
    SpeedLimits,
    hull_discs,
    obstacle_boxes,
)
from mpc.map_schedule import StagedFieldSource
from mpc.observer import DisturbanceObserver
from mpc.prediction import NDIST, NU, NX, PredictionModel
from mpc.problem import BuildContext, StepInputs, build_nlp, shift_rows
from mpc.registry import VARIANTS
from mpc.reward_field import (
    MAP_KINDS,
    MAP_PARTS,
    FieldMaps,
    RewardFieldSource,
    resolve_reward_model,
)
from mpc.solver import STATUS_FAILED, STATUS_MAX_ITER, STATUS_OK, SolveResult
from mpc.strategy import SolverStrategy, strategy_for
from mpc.traffic import TrafficAvoidance

__all__ = [
    "FALLBACK_BRAKE",
    "FALLBACK_NONE",
    "FALLBACK_PLAN",
    "STATUS_FAILED",
    "STATUS_MAX_ITER",
    "STATUS_OK",
    "VARIANTS",
    "FieldMaps",
    "NmpcController",
    "RewardFieldSource",
    "make_controller",
    "resolve_reward_model",
]

#: What a step used when it had no new plan: nothing (it had one), the previous plan, braking.
FALLBACK_NONE, FALLBACK_PLAN, FALLBACK_BRAKE = 0, 1, 2


def __getattr__(name: str) -> Any:
    # soft_value_last lives in irl.mdp, which imports torch: re-exported on first use only.
    if name == "soft_value_last":
        from irl.mdp import soft_value_last  # noqa: PLC0415

        return soft_value_last
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class _Plan:
    """The last successful solution (for warm starts and the fallback)."""

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    xs: np.ndarray  # (N+1, 6)
    us: np.ndarray  # (N, 3) as the solver returned them (not clipped)
    age: int = 0  # control periods since it was computed


@dataclass(frozen=True)
class _Problem:
    """One built NLP with what a step needs of it: its strategy, constraints, the warm-start
    shift, the base variable bounds and the state and previous-force indices."""

    nlp: Any
    strategy: SolverStrategy
    constraints: list
    shift: np.ndarray
    lbx0: np.ndarray
    ubx0: np.ndarray
    x_idx: np.ndarray
    tau_prev_idx: np.ndarray

    @classmethod
    def of(cls, nlp, strategy, constraints, cfg: MpcConfig, tau_max: np.ndarray) -> _Problem:
        lay = nlp.layout
        lbx0, ubx0 = np.full(lay.size, -np.inf), np.full(lay.size, np.inf)
        for k in range(cfg.horizon):
            lbx0[lay.u_index(k)] = -tau_max
            ubx0[lay.u_index(k)] = tau_max
        if cfg.constraints.slack_l1 > 0:
            # With an L1 term the slack needs its bound s >= 0; with the quadratic penalty
            # alone a negative slack only tightens its constraint and costs more, so the
            # bound is redundant and IPOPT gets fewer complementarity pairs.
            for k in range(1, cfg.horizon + 1):
                lbx0[lay.s_index(k)] = 0.0
        lbx0[lay.fixed_zero_index()] = ubx0[lay.fixed_zero_index()] = 0.0
        return cls(
            nlp=nlp,
            strategy=strategy,
            constraints=constraints,
            shift=lay.shift_matrix(cfg.control_period / cfg.dt),
            lbx0=lbx0,
            ubx0=ubx0,
            x_idx=np.stack([lay.x_index(k) for k in range(cfg.horizon + 1)]),
            tau_prev_idx=lay.tau_prev_index(0),  # empty unless the force is a state
        )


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
    another set of terms is another controller. The solver is an option of the spec
    (``solver.name``), not a subclass: :attr:`strategy` (:mod:`mpc.strategy`) solves each
    step through the members below its "for the solver strategies" line (:attr:`plan`,
    :meth:`solve_from_plan`, :meth:`parameters`, :meth:`bounds`, ...).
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
        #: The map kinds the terms declare (``maps``): the pipeline computes these, and
        #: their ``<kind>_coeffs`` / ``<kind>_centre`` parameters are filled for any term.
        self.map_kinds = _declared_maps(self.terms)
        needs_maps = bool(self.map_kinds)
        self.needs_value = "value" in self.map_kinds
        self.reward_model = resolve_reward_model(model, spec) if needs_maps else None
        self.fields = RewardFieldSource(self.reward_model, cfg) if needs_maps else None
        if self.fields is not None and cfg.map_every is not None:  # fields at a lower rate
            self.fields = StagedFieldSource(self.fields, cfg.map_every)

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
            margin=cfg.constraints.margin,
        )
        self._extra_constraints = list(extra_constraints)
        self.observer = (
            DisturbanceObserver(cfg.observer, vessel, cfg.control_period)
            if cfg.observer.enabled
            else None
        )
        #: The tracks of the observed traffic (:meth:`observe_traffic`).
        self.tracker = TrafficTracker()
        self._tau_max = np.asarray(vessel.tau_max, dtype=float)
        # One problem without traffic rows, built now; one with rows for n vessels when a
        # scenario with n first comes (mpc.traffic): traffic-free episodes solve exactly the
        # problem they solved before traffic existed.
        self._problems: dict[int, _Problem] = {}
        self._use(self._problem(0))
        self.build_seconds = time.perf_counter() - t0
        self._scenario: Scenario | None = None
        self.failures = 0
        self.consecutive_failures = 0
        self._diag: dict[str, float] = {}

    def _problem(self, slots: int) -> _Problem:
        """The NLP, its solver strategy and its index arrays, with traffic rows for
        ``slots`` vessels (0: none; built on first use, then kept)."""
        if slots not in self._problems:
            cfg = self.config
            constraints = _constraints(cfg.constraints, slots) + self._extra_constraints
            strategy = strategy_for(cfg.solver.name)
            nlp = build_nlp(
                self.model, self.context, self.terms, constraints, strategy.transcription()
            )
            self._problems[slots] = _Problem.of(
                nlp, strategy(nlp, self.model, self.context, constraints, cfg), constraints, cfg,
                self._tau_max,
            )  # fmt: skip
        return self._problems[slots]

    def _use(self, problem: _Problem) -> None:
        self.nlp, self.strategy, self.constraints = (
            problem.nlp,
            problem.strategy,
            problem.constraints,
        )
        self.solver = self.strategy.solver  # the full solve (IPOPT or MPPI)
        self._shift, self._lbx0, self._ubx0 = problem.shift, problem.lbx0, problem.ubx0
        self._x_idx, self._tau_prev_idx = problem.x_idx, problem.tau_prev_idx

    # ------------------------------------------------------------------------ protocol
    def reset(self, scenario: Scenario) -> None:
        """Start an episode in ``scenario``: clears the plan, history, counters, the
        disturbance estimate and the traffic tracks; takes the problem with traffic rows when
        the scenario has traffic (the plans of which it never reads: it sees the vessels
        through :meth:`observe_traffic` only). Its traffic rows cover as many vessels as the
        scenario has, up to ``constraints.traffic_slots``: vessels leave but never come, and a
        slot no vessel could fill would only add rows that never bind."""
        slots = 0
        if self.config.constraints.traffic_mode != "off":
            slots = min(len(scenario.traffic), self.config.constraints.traffic_slots)
        self._use(self._problem(slots))
        self.tracker.reset()
        self._scenario = scenario
        self._boxes = obstacle_boxes(scenario)
        self._plan: _Plan | None = None
        self._tau_prev = np.zeros(NU)
        self._disturbance = np.zeros(NDIST)
        self._observer_started = False
        dt = self.config.control_period
        history_s = self.reward_model.grid.history_s if self.reward_model else 0.0
        self._history = HistoryWindow(history_s, dt)
        self.failures = 0
        self.consecutive_failures = 0
        self.max_iter_steps = 0
        self.last_failure = ""  # why the last failed solve failed
        self.map_snapshots: list[tuple[float, FieldMaps]] = []
        self._next_snapshot = 0.0
        self._diag = {}
        if self.fields is not None:
            self.fields.reset()
        self.strategy.reset()

    @property
    def planned_path(self) -> None:
        """No global path: the NMPC plans over its horizon only (see :attr:`last_plan`)."""
        return None

    @property
    def last_plan(self) -> np.ndarray | None:
        """Predicted states (N+1, 6) of the last successful solve."""
        return None if self._plan is None else self._plan.xs.copy()

    @property
    def last_controls(self) -> np.ndarray | None:
        """Planned forces (N, 3) of the last successful solve, N, N, N m, exactly as the
        solver returned them (before the round-off clip that ``act`` applies to the first)."""
        return None if self._plan is None else self._plan.us.copy()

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

    def observe_traffic(self, obs: Any) -> None:
        """Take the step's :class:`asv.traffic.TrafficObservation` (before :meth:`act`)."""
        self.tracker.update(obs)

    def _traffic_boxes(self, t: float) -> np.ndarray | None:
        """The tracked traffic's boxes at :data:`asv.features.TRAFFIC_LEADS_S`, for a reward
        model with traffic channels (None for the others, which do not read them)."""
        if not getattr(self.reward_model, "traffic_channels", False):
            return None
        return self.tracker.predict(t + np.asarray(TRAFFIC_LEADS_S))

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        """Force (3,) N, N, N m for ``state`` [x, y, psi, u, v, r].

        Always finite and within the thrust limits. A failed solve, or a state with NaN or
        infinite entries, falls back to the previous plan, then to braking (see the module
        docstring).

        Raises
        ------
        SolverFailure
            More than ``max_consecutive_failures`` steps in a row without a solved plan.
        KeyboardInterrupt
            Ctrl-C during the solve.
        """
        if self._scenario is None:
            raise RuntimeError("act() before reset()")
        t_start, cpu_start = time.perf_counter(), time.process_time()
        state = np.asarray(state, dtype=float).reshape(NX)
        timing = dict.fromkeys(MAP_PARTS, 0.0)
        if np.all(np.isfinite(state[:2])):
            self._history.push(state)
        if self._plan is not None:
            self._plan.age += 1
        self._observe(state)
        if np.all(np.isfinite(state)):
            result = self.strategy.feedback(self, float(t), state, timing)
        else:  # no NLP can start from it (and no map can be drawn around it)
            result = SolveResult(STATUS_FAILED, f"non-finite state {state.tolist()}")

        fallback, slack, tau_ratio = FALLBACK_NONE, 0.0, float("nan")
        if result.status == STATUS_MAX_ITER:
            self.max_iter_steps += 1
        if not result.failed:
            xs, us, ss = self.nlp.layout.unpack(result.w)
            self._plan = _Plan(w=result.w, lam_x=result.lam_x, lam_g=result.lam_g, xs=xs, us=us)
            # The bounds hold every u_k within tau_max; the clip only removes IPOPT's
            # round-off beyond them (relative 1e-8).
            tau = np.clip(us[0], -self._tau_max, self._tau_max)
            tau_ratio = float(np.max(np.abs(us) / self._tau_max))
            slack = max(0.0, float(ss.max())) if ss.size else 0.0
            self.consecutive_failures = 0
        else:
            self.failures += 1
            self.consecutive_failures += 1
            self.last_failure = result.message
            limit = self.config.max_consecutive_failures
            if self.consecutive_failures > limit:
                raise SolverFailure(
                    f"{self.name}: {self.consecutive_failures} steps in a row without a solved "
                    f"plan (last: {result.message}); mpc.max_consecutive_failures is {limit}"
                )
            tau, fallback = self._fallback(state)
        self._tau_prev = tau.copy()
        strategy_diag = self.strategy.prepare(self, float(t) + self.config.control_period)
        self._diag = self._diagnostics(result, timing, fallback, slack, tau_ratio)
        self._diag["step_ms"] = 1e3 * (time.perf_counter() - t_start)
        self._diag["step_cpu_ms"] = 1e3 * (time.process_time() - cpu_start)
        self._diag.update(strategy_diag)
        return tau

    def _diagnostics(
        self, result: SolveResult, timing: dict, fallback: int, slack: float, tau_ratio: float
    ) -> dict[str, float]:
        """This step's diagnostics (``step_ms`` and ``step_cpu_ms`` are set by ``act``)."""
        diag = {
            "step_ms": 0.0,
            "step_cpu_ms": 0.0,
            "solve_ms": 1e3 * result.seconds,
            "features_ms": 1e3 * timing["features"],
            "network_ms": 1e3 * timing["network"],
            "value_ms": 1e3 * timing["value"],
            "fit_ms": 1e3 * timing["fit"],
            "status": float(result.status),
            "fallback": float(fallback),
            "iterations": float(result.iterations),
            "slack_max_m": slack,
            "cost": 0.0 if result.failed else result.cost,
            "plan_tau_ratio": tau_ratio,
            "solver_failures": float(self.failures),
        }
        if self.observer is not None:
            d = self._disturbance
            diag.update(
                {
                    "current_x": float(d[0]),
                    "current_y": float(d[1]),
                    "bias_x": float(d[2]),
                    "bias_y": float(d[3]),
                    "bias_n": float(d[4]),
                }
            )
        return diag

    @property
    def disturbance(self) -> np.ndarray:
        """The disturbance (5,) the prediction model uses now: world current Vx, Vy (m/s),
        body force bias X, Y (N), N (N m); zeros without an observer."""
        return self._disturbance.copy()

    # ------------------------------------------------------------------------- helpers
    def _observe(self, state: np.ndarray) -> None:
        """Update the disturbance estimate with this measurement and the force that acted
        since the last one (the previous command; the plant's lag and saturation are unknown
        here, the force bias absorbs them). The filter starts at the first finite
        measurement."""
        if self.observer is None:
            return
        if not self._observer_started:
            if np.all(np.isfinite(state)):
                self.observer.reset(state)
                self._observer_started = True
            return
        self.observer.update(self._tau_prev, state)
        self._disturbance = self.observer.prediction_disturbance()

    # ----------------------------------------------------------- for the solver strategies
    @property
    def plan(self) -> _Plan | None:
        """The last successful solution (decision vector, multipliers, age), or None."""
        return self._plan

    @property
    def tau_prev(self) -> np.ndarray:
        """The force (3,) commanded at the last step, N, N, N m."""
        return self._tau_prev

    @property
    def scenario(self) -> Scenario | None:
        return self._scenario

    @property
    def history(self) -> HistoryWindow:
        """The measured positions the maps are drawn with."""
        return self._history

    @property
    def x_rows(self) -> np.ndarray:
        """Indices (N+1, 6) of x_0..x_N in the decision vector."""
        return self._x_idx

    @property
    def steps_per_period(self) -> float:
        """Prediction steps per control period (the warm-start shift of one step)."""
        return self.config.control_period / self.config.dt

    def shift_matrix(self, age: int) -> np.ndarray:
        """The warm-start shift of a plan ``age`` control periods old."""
        if age == 1:
            return self._shift
        return self.nlp.layout.shift_matrix(age * self.steps_per_period)

    def solve_from_plan(
        self, solver: Any, t: float, state: np.ndarray, timing: dict
    ) -> SolveResult:
        """Warm start, parameters and bounds for ``state`` (finite), then one full solve by
        ``solver`` (``solve(w0, p, lbx, ubx, lam_x0, lam_g0, warm)``: IPOPT or MPPI)."""
        plan = self._plan
        # Warm start: the last plan shifted by the time since it was computed.
        x_init = state.copy()
        if plan is not None:
            shift = self.shift_matrix(plan.age)
            w0 = shift @ plan.w
            lam_x0 = shift @ plan.lam_x
            lam_g0 = shift_rows(self.nlp.g_blocks, plan.lam_g, plan.age * self.steps_per_period)
            # Keep psi continuous with the plan (the plant wraps it to (-pi, pi]).
            x_init[2] = angle_near(x_init[2], w0[self._x_idx[0, 2]])
        else:
            zero_u = np.zeros((self.config.horizon, NU))
            xs = self.model.rollout(x_init, zero_u, self._disturbance)
            w0 = self.nlp.layout.pack(xs, zero_u)
            lam_x0 = np.zeros(self.nlp.layout.size)
            lam_g0 = np.zeros(len(self.nlp.lbg))
        w0[self._x_idx[0]] = x_init
        inputs = StepInputs(t=t, state=x_init, scenario=self._scenario)
        p = self.parameters(inputs, w0[self._x_idx], timing)
        lbx, ubx = self.bounds(inputs)
        return solver.solve(w0, p, lbx, ubx, lam_x0, lam_g0, warm=plan is not None)

    def parameters(
        self,
        inputs: StepInputs,
        reference: np.ndarray,
        timing: dict,
        history: HistoryWindow | None = None,
    ) -> np.ndarray:
        """The NLP's parameter vector for ``inputs``.

        Parameters
        ----------
        inputs : StepInputs
        reference : ndarray (N+1, 6)
            The states the half-planes are drawn along (the warm start).
        timing : dict
            Gets the map pipeline's part times (s).
        history : HistoryWindow, optional
            The positions the maps are drawn with (default: the measured ones).
        """
        state = inputs.state
        # Each term and constraint fills its own parameters from these (a fresh memo a step).
        inputs = replace(
            inputs,
            reference=reference,
            boxes=self._boxes,
            context=self.context,
            memo={},
            traffic=self.tracker,
        )
        values: dict[str, np.ndarray] = {
            "tau_prev": self._tau_prev,
            "disturbance": self._disturbance,
        }
        gates = np.array([term.gate(inputs) for term in self.terms.values()])
        values["weights"] = self._weights * gates
        if self.fields is not None:
            hist = (self._history if history is None else history).positions()
            maps = self.fields.compute(
                self._scenario, state, hist, self.needs_value, self._traffic_boxes(inputs.t)
            )
            timing.update(maps.seconds)
            self._maps = maps
            for kind in self.map_kinds:
                values[f"{kind}_coeffs"] = getattr(maps, f"{kind}_coeffs")
                values[f"{kind}_centre"] = np.asarray(maps.centre)
            if self.record_maps_every is not None and inputs.t >= self._next_snapshot - 1e-9:
                self.map_snapshots.append((inputs.t, maps))
                self._next_snapshot = inputs.t + self.record_maps_every
        for owner in [*self.terms.values(), *self.constraints]:
            values.update(owner.values(inputs))
        return self.nlp.params.pack(values)

    def bounds(self, inputs: StepInputs) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds (size,) for ``inputs``: thrust, the constraints' own, ``x_0`` fixed
        to the state and, where it is a variable, the previous force to the last command."""
        lbx, ubx = self._lbx0.copy(), self._ubx0.copy()
        lbs, ubs = lbx[self._x_idx], ubx[self._x_idx]  # (N+1, 6) copies
        for c in self.constraints:
            c.variable_bounds(inputs, lbs, ubs)
        lbs[0] = ubs[0] = inputs.state
        lbx[self._x_idx], ubx[self._x_idx] = lbs, ubs
        if self._tau_prev_idx.size:
            lbx[self._tau_prev_idx] = ubx[self._tau_prev_idx] = self._tau_prev
        return lbx, ubx

    def _fallback(self, state: np.ndarray) -> tuple[np.ndarray, int]:
        """The previous plan's control for now if it still covers now, else braking."""
        plan = self._plan
        if plan is not None:
            k = int(math.floor(plan.age * self.steps_per_period + 1e-9))
            if k < len(plan.us):
                return np.clip(plan.us[k], -self._tau_max, self._tau_max), FALLBACK_PLAN
        gain = np.asarray(self.config.braking_gain)
        with np.errstate(invalid="ignore"):  # 0 * inf: that component has no gain
            brake = -gain * state[3:6]
        # A NaN velocity component brakes nothing; an infinite one saturates.
        return np.clip(
            np.nan_to_num(brake, nan=0.0, posinf=np.inf, neginf=-np.inf),
            -self._tau_max,
            self._tau_max,
        ), FALLBACK_BRAKE


def _declared_maps(terms: dict[str, Any]) -> tuple[str, ...]:
    """The map kinds the terms read, in :data:`mpc.reward_field.MAP_KINDS` order.

    Raises
    ------
    ConfigurationError
        A term declares a kind that the map pipeline does not compute.
    """
    declared = {kind: label for label, term in terms.items() for kind in term.maps}
    unknown = sorted(set(declared) - set(MAP_KINDS))
    if unknown:
        label = declared[unknown[0]]
        raise ConfigurationError(
            f"cost term {label!r} reads map(s) {unknown}; the map pipeline computes "
            f"{list(MAP_KINDS)}"
        )
    return tuple(kind for kind in MAP_KINDS if kind in declared)


def _constraints(cfg: ConstraintConfig, slots: int = 0) -> list[Any]:
    """The constraint terms of ``cfg``, with traffic rows for ``slots`` vessels."""
    out: list[Any] = []
    if cfg.collision != "off":
        out.append(CollisionAvoidance(cfg.collision, cfg.slack_l1, cfg.slack_l2))
    if slots and cfg.traffic_mode != "off":
        out.append(
            TrafficAvoidance(
                cfg.traffic_mode, cfg.slack_l1, cfg.slack_l2, slots=slots,
                margin=cfg.traffic_margin, growth=cfg.traffic_growth,
            )
        )  # fmt: skip
    if cfg.speed_limits is not None:
        out.append(SpeedLimits(*cfg.speed_limits))
    if cfg.tau_rate_max is not None:
        out.append(RateLimits(cfg.tau_rate_max))
    return out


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
