"""How the NMPC's problem is solved at each control step: the solver strategies.

:class:`mpc.controller.NmpcController` owns the problem (terms, constraints, fields, the
parameters and bounds of a step, the plan) and hands each step to a strategy with two phases,
as acados does for its real-time iteration:

* ``feedback(controller, t, state, timing)``: from the measured state to a
  :class:`~mpc.solver.SolveResult` (this step's plan);
* ``prepare(controller, t_next)``: after the force is chosen, work for the next step that
  needs no measurement; returns this step's strategy diagnostics.

:func:`strategy_for` picks it from ``solver.name``:

* :class:`FullSolve` (``"ipopt"``, the other ``nlpsol`` plugins, ``"mppi"``): one full solve
  per step on the multiple-shooting NLP, warm-started from the last plan (IPOPT:
  :class:`mpc.solver.NlpSolver`; MPPI: :class:`mpc.mppi.MppiSolver`, which answers the same
  ``solve`` call by sampling). Nothing to prepare.
* :class:`RealTimeIteration` (``"rti"``): one SQP iteration per step on the stage-wise OCP
  (:class:`mpc.transcription.StageWise`). At the end of a step it *prepares* the next one: it
  shifts the new plan by one control period, computes the parameters for the next instant
  (target, term gates and half-planes from the shifted plan's first node, the fields) and
  linearises the QP (:class:`mpc.rti.RtiSolver`). The next step then only sets the measured
  state into the bounds and solves that QP (*feedback*). IPOPT solves the same OCP at the
  first step of an episode and whenever the RTI step fails. The maps are drawn around the
  predicted state with the predicted position appended to the position history, as the full
  solve draws them at the next step.

RTI diagnostics: ``prep_ms`` (the preparation done at the end of this step for the next one,
map work included; ``features_ms`` etc. are that map work), ``feedback_ms`` (measurement to
force: bounds, QP, checks), ``rti`` (1 if this step's plan came from the RTI step, 0 if from
IPOPT) and ``ipopt_fallbacks`` (RTI steps that failed and were solved by IPOPT in this
episode).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from asv.vessel import angle_near
from mpc.problem import FilledSlacks, NlpProblem, StepInputs, shift_rows, slack_groups
from mpc.reward_field import MAP_PARTS
from mpc.rti import PreparedQp, RtiSolver
from mpc.solver import NlpSolver, SolveResult
from mpc.traffic import TrafficAvoidance
from mpc.transcription import MultipleShooting, StageWise

if TYPE_CHECKING:
    from asv.harbour import Scenario
    from asv.history import HistoryWindow
    from asv.vessel import VesselParams
    from mpc.config import MpcConfig
    from mpc.prediction import PredictionModel
    from mpc.problem import BuildContext

__all__ = ["FullSolve", "RealTimeIteration", "SolverStrategy", "StepProblem", "strategy_for"]


class StepProblem(Protocol):
    """What a strategy uses of the controller (:class:`mpc.controller.NmpcController`): the
    problem of the current step, its plan and how to solve it from that plan."""

    nlp: NlpProblem
    vessel: VesselParams
    last_failure: str

    @property
    def plan(self) -> Any: ...  # w, lam_x, lam_g, age; None before the first solve

    @property
    def tau_prev(self) -> np.ndarray: ...

    @property
    def scenario(self) -> Scenario | None: ...

    @property
    def history(self) -> HistoryWindow: ...

    @property
    def x_rows(self) -> np.ndarray: ...

    @property
    def steps_per_period(self) -> float: ...

    def shift_matrix(self, age: int) -> np.ndarray: ...

    def parameters(
        self, inputs: StepInputs, reference: np.ndarray, timing: dict, history: Any = None
    ) -> np.ndarray: ...

    def bounds(self, inputs: StepInputs) -> tuple[np.ndarray, np.ndarray]: ...

    def solve_from_plan(
        self, solver: Any, t: float, state: np.ndarray, timing: dict
    ) -> SolveResult: ...


class SolverStrategy(Protocol):
    """What the controller asks of a strategy (see the module docstring)."""

    #: The transcription its problem is built on (a class of :mod:`mpc.transcription`).
    transcription: type
    #: The full solver (IPOPT or MPPI): the first step's and the fallback's.
    solver: Any

    def reset(self) -> None: ...

    def feedback(
        self, ctl: StepProblem, t: float, state: np.ndarray, timing: dict
    ) -> SolveResult: ...

    def prepare(self, ctl: StepProblem, t_next: float) -> dict[str, float]: ...


def with_traffic_slacks_filled(solver: NlpSolver, nlp: NlpProblem, slacks: tuple) -> Any:
    """``solver``, its warm starts' traffic slacks filled (:class:`mpc.problem.FilledSlacks`)
    where the problem has traffic rows.

    The traffic rows' data jump when a vessel's keep-out water changes, and IPOPT from the
    shifted plan's old slacks can fail for many steps. Only theirs are filled, so that a
    problem without traffic is solved exactly as before. ``slacks``: each constraint's
    ``(name, n_slack)`` in order.
    """
    groups = slack_groups(nlp, slacks, kinds=(TrafficAvoidance.name,))
    return FilledSlacks(solver, nlp, groups) if groups else solver


class FullSolve:
    """One full, warm-started solve per step (IPOPT, another nlpsol plugin, or MPPI)."""

    transcription = MultipleShooting

    def __init__(
        self,
        nlp: NlpProblem,
        model: PredictionModel,
        context: BuildContext,
        constraints: list[Any],
        cfg: MpcConfig,
    ) -> None:
        slacks = tuple((c.name, c.n_slack(context)) for c in constraints)
        if cfg.solver.name == "mppi":
            from mpc.mppi import MppiSolver  # noqa: PLC0415 - imports torch

            self.solver = MppiSolver(nlp, model, cfg.solver, slacks)
        else:
            self.solver = with_traffic_slacks_filled(NlpSolver(nlp, cfg.solver), nlp, slacks)

    def reset(self) -> None:
        """Nothing is kept between episodes."""

    def feedback(self, ctl: StepProblem, t: float, state: np.ndarray, timing: dict) -> SolveResult:
        return ctl.solve_from_plan(self.solver, t, state, timing)

    def prepare(self, ctl: StepProblem, t_next: float) -> dict[str, float]:
        return {}


@dataclass(frozen=True)
class _Prepared:
    """What the preparation left for the next step."""

    age: int  # the plan's age (control periods) at the step it was prepared for
    qp: PreparedQp
    lam_x: np.ndarray  # shifted bound multipliers (IPOPT fallback warm start)
    timing: dict  # the map parts' seconds


class RealTimeIteration:
    """One real-time SQP iteration per step, IPOPT first and as the fallback (see the module
    docstring).

    Attributes
    ----------
    reference_every : int or None
        Every this many RTI steps, also solve the same OCP with IPOPT and log both in
        :attr:`reference_log` (benchmarks; None: never). The extra solve is inside the step,
        so time nothing then.
    ipopt_fallbacks : int
        RTI steps of this episode that failed and were solved by IPOPT.
    """

    transcription = StageWise

    def __init__(
        self,
        nlp: NlpProblem,
        model: PredictionModel,
        context: BuildContext,
        constraints: list[Any],
        cfg: MpcConfig,
    ) -> None:
        # The fallback is rare: its functions stay uncompiled whatever `jit` says (the
        # whole horizon compiles for minutes; the QP data, by parts, in seconds).
        slacks = tuple((c.name, c.n_slack(context)) for c in constraints)
        self.solver = with_traffic_slacks_filled(
            NlpSolver(nlp, replace(cfg.solver, name="ipopt", jit=False)), nlp, slacks
        )
        self.rti = RtiSolver(
            nlp,
            qp_solver=cfg.solver.qp_solver or "hpipm",
            hessian_floor=cfg.solver.hessian_floor or 1e-4,
            max_violation=cfg.solver.feasibility_tol,
            jit=cfg.solver.jit,
            jit_flags=cfg.solver.jit_flags,
        )
        self.reference_every: int | None = None
        self.reference_log: list[dict[str, float]] = []
        self.reset()

    def reset(self) -> None:
        self._prepared: _Prepared | None = None
        self.ipopt_fallbacks = 0
        self._rti_steps = 0
        self._used_rti = False
        self._feedback_s = 0.0

    # ------------------------------------------------------------------------- phases
    def feedback(self, ctl: StepProblem, t: float, state: np.ndarray, timing: dict) -> SolveResult:
        """The prepared QP at the measured ``state``; IPOPT at the first step, after a
        failure (no plan prepared for this step) or when the QP step fails."""
        prep = self._prepared
        if prep is None or ctl.plan is None or ctl.plan.age != prep.age:
            return ctl.solve_from_plan(self.solver, t, state, timing)
        start = time.perf_counter()
        qp = prep.qp
        x_init = state.copy()
        x_init[2] = angle_near(x_init[2], qp.w_bar[ctl.x_rows[0, 2]])
        lbx, ubx = ctl.bounds(StepInputs(t=t, state=x_init, scenario=ctl.scenario))
        result = self.rti.feedback(qp, lbx, ubx)
        self._feedback_s = time.perf_counter() - start
        if not result.failed:
            self._used_rti = True
            if self.reference_every and self._rti_steps % self.reference_every == 0:
                self._reference(ctl, prep, x_init, lbx, ubx, result)
            self._rti_steps += 1
            return result
        self.ipopt_fallbacks += 1
        ctl.last_failure = f"RTI step: {result.message}"
        return self._ipopt(ctl, prep, x_init, lbx, ubx)

    def prepare(self, ctl: StepProblem, t_next: float) -> dict[str, float]:
        """Linearise the next step's QP at the plan shifted to ``t_next``; this step's
        diagnostics (what its feedback did is reported, then forgotten)."""
        start = time.perf_counter()
        self._prepared = None
        plan, prep_s = ctl.plan, 0.0
        if plan is not None:
            age = plan.age + 1
            shift = ctl.shift_matrix(age)
            w_bar = shift @ plan.w
            w_bar[ctl.nlp.layout.tau_prev_index(0)] = ctl.tau_prev
            lam_g = shift_rows(ctl.nlp.g_blocks, plan.lam_g, age * ctl.steps_per_period)
            # The shifted plan's first node stands in for the state that is not measured yet;
            # the maps are drawn as the full solve draws them at the next step: around that
            # state, with a position history that ends there (the network saw a state and its
            # own past in training).
            reference = w_bar[ctl.x_rows]
            inputs = StepInputs(t=t_next, state=reference[0].copy(), scenario=ctl.scenario)
            timing = dict.fromkeys(MAP_PARTS, 0.0)
            history = ctl.history.extended(inputs.state)
            p = ctl.parameters(inputs, reference, timing, history)
            qp = self.rti.prepare(w_bar, lam_g, p)
            prep_s = time.perf_counter() - start
            self._prepared = _Prepared(age, qp, shift @ plan.lam_x, timing)
        diag = {
            "prep_ms": 1e3 * prep_s,
            "feedback_ms": 1e3 * self._feedback_s,
            "rti": float(self._used_rti),
            "ipopt_fallbacks": float(self.ipopt_fallbacks),
        }
        if self._prepared is not None:
            diag.update({f"{part}_ms": 1e3 * s for part, s in self._prepared.timing.items()})
        self._used_rti, self._feedback_s = False, 0.0
        return diag

    def _ipopt(self, ctl: StepProblem, prep: _Prepared, x_init, lbx, ubx) -> SolveResult:
        """IPOPT on the prepared step's OCP, started at its linearisation point with the
        measured ``x_init`` and the prepared multipliers."""
        w0 = prep.qp.w_bar.copy()
        w0[ctl.x_rows[0]] = x_init
        return self.solver.solve(w0, prep.qp.p, lbx, ubx, prep.lam_x, prep.qp.lam_g, warm=True)

    def _reference(
        self, ctl: StepProblem, prep: _Prepared, x_init, lbx, ubx, result: SolveResult
    ) -> None:
        """IPOPT on the same OCP, start, parameters and bounds as this RTI step (untimed
        bookkeeping for :attr:`reference_log`)."""
        ref = self._ipopt(ctl, prep, x_init, lbx, ubx)
        if ref.failed:
            return
        u0 = ctl.nlp.layout.u_index(0)
        tau_max = np.asarray(ctl.vessel.tau_max, dtype=float)
        self.reference_log.append(
            {
                "rti_cost": result.cost,
                "ipopt_cost": ref.cost,
                "u0_diff": float(np.max(np.abs(result.w[u0] - ref.w[u0]) / tau_max)),
            }
        )


def strategy_for(solver_name: str) -> type[FullSolve] | type[RealTimeIteration]:
    """The strategy class for ``solver.name``: real-time iteration for ``"rti"``, else a
    full solve per step."""
    return RealTimeIteration if solver_name == "rti" else FullSolve
