"""The real-time NMPC: one SQP iteration per control step (``solver.name = "rti"``).

:class:`RtiController` is :class:`mpc.controller.NmpcController` with three changes:

* the problem is the stage-wise OCP of :func:`mpc.ocp.build_ocp` (the previous force a
  state), solved by IPOPT at the first step of an episode and whenever the RTI step fails;
* every other step is one real-time iteration (:class:`mpc.rti.RtiSolver`). At the end of
  ``act`` the controller *prepares* the next step: it shifts the new plan by one control
  period, computes the parameters for the next instant (target, term gates and half-planes
  from the shifted plan's first node, the fields) and linearises the QP. The next ``act``
  then only sets the measured state into the bounds and solves that QP (*feedback*);
* with ``mpc.map_every`` the fields are refreshed every that many steps, a few parts of the
  pipeline per step, and moved with the vessel in between
  (:class:`mpc.map_schedule.StagedFieldSource`); the maps are drawn around the predicted
  state with the predicted position appended to the position history, as the IPOPT variant
  draws them at the next step.

Diagnostics add ``prep_ms`` (the preparation done at the end of this step for the next one,
map work included; ``features_ms`` etc. are that map work), ``feedback_ms`` (measurement to
force: bounds, QP, checks), ``rti`` (1 if this step's plan came from the RTI step, 0 if from
IPOPT) and ``ipopt_fallbacks`` (RTI steps that failed and were solved by IPOPT in this
episode). ``step_ms`` and ``step_cpu_ms`` are the whole ``act`` call (wall and process time),
preparation included.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mpc.controller import NmpcController
from mpc.map_schedule import StagedFieldSource
from mpc.model import StepInputs, shift_rows
from mpc.ocp import build_ocp
from mpc.rti import PreparedQp, RtiSolver
from mpc.solver import NlpSolver, SolveResult

__all__ = ["RtiController"]


@dataclass(frozen=True)
class _Prepared:
    """What the preparation left for the next step."""

    age: int  # the plan's age (control periods) at the step it was prepared for
    qp: PreparedQp
    lam_x: np.ndarray  # shifted bound multipliers (IPOPT fallback warm start)
    seconds: float
    timing: dict


class RtiController(NmpcController):
    """Real-time-iteration NMPC (see the module docstring); same arguments as
    :class:`~mpc.controller.NmpcController`."""

    def __init__(self, spec, *args: Any, **kwargs: Any) -> None:
        super().__init__(spec, *args, **kwargs)
        cfg = self.config
        self.rti = RtiSolver(
            self.nlp,
            qp_solver=cfg.solver.qp_solver or "hpipm",
            hessian_floor=cfg.solver.hessian_floor or 1e-4,
            max_violation=cfg.solver.feasibility_tol,
        )
        if self.fields is not None and cfg.map_every is not None:
            self.fields = StagedFieldSource(self.fields, cfg.map_every)
        self._tau_prev_idx = self.nlp.layout.tau_prev_index(0)
        #: Every this many RTI steps, also solve the same OCP with IPOPT and log both
        #: (benchmarks; None: never). The extra solve is inside ``act``, so time nothing then.
        self.reference_every: int | None = None
        self.reference_log: list[dict[str, float]] = []

    def _build_problem(self) -> tuple[Any, NlpSolver]:
        nlp = build_ocp(self.model, self.context, self.terms, self.constraints)
        return nlp, NlpSolver(nlp, replace(self.config.solver, name="ipopt"))

    def reset(self, scenario) -> None:
        super().reset(scenario)
        if isinstance(self.fields, StagedFieldSource):
            self.fields.reset()
        self._prepared: _Prepared | None = None
        self.ipopt_fallbacks = 0
        self._rti_steps = 0

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        """Force (3,) for ``state``: the feedback phase, then the next step's preparation."""
        t_start, cpu_start = time.perf_counter(), time.process_time()
        self._used_rti = False
        self._feedback_s = 0.0
        tau = super().act(t, state)
        prep_s = self._prepare(float(t) + self.config.control_period)
        self._diag.update(
            {
                "step_ms": 1e3 * (time.perf_counter() - t_start),
                "step_cpu_ms": 1e3 * (time.process_time() - cpu_start),
                "prep_ms": 1e3 * prep_s,
                "feedback_ms": 1e3 * self._feedback_s,
                "rti": float(self._used_rti),
                "ipopt_fallbacks": float(self.ipopt_fallbacks),
            }
        )
        if self._prepared is not None:
            for part, seconds in self._prepared.timing.items():
                self._diag[f"{part}_ms"] = 1e3 * seconds
        return tau

    # ------------------------------------------------------------------------- phases
    def _prepare(self, t_next: float) -> float:
        """Linearise the next step's QP at the plan shifted to ``t_next``; seconds spent."""
        start = time.perf_counter()
        self._prepared = None
        plan = self._plan
        if plan is None:
            return 0.0
        age = plan.age + 1
        lay = self.nlp.layout
        shift = self._shift if age == 1 else lay.shift_matrix(age * self._frac)
        w_bar = shift @ plan.w
        w_bar[self._tau_prev_idx] = self._tau_prev
        lam_g = shift_rows(self.nlp.g_blocks, plan.lam_g, age * self._frac)
        # The shifted plan's first node stands in for the state that is not measured yet.
        inputs = StepInputs(t=t_next, state=w_bar[self._x_idx[0]].copy(), scenario=self._scenario)
        timing = {"features": 0.0, "network": 0.0, "value": 0.0, "fit": 0.0}
        # The maps are drawn as the IPOPT variant draws them at the next step: around that
        # state, with a position history that ends there (the network saw a state and its
        # own past in training); the real history is restored afterwards.
        history = self._history
        self._history = history.extended(inputs.state)
        try:
            p = self._parameters(inputs, w_bar[self._x_idx], timing)
        finally:
            self._history = history
        qp = self.rti.prepare(w_bar, lam_g, p)
        seconds = time.perf_counter() - start
        self._prepared = _Prepared(age, qp, shift @ plan.lam_x, seconds, timing)
        return seconds

    def _solve(self, t: float, state: np.ndarray, timing: dict) -> SolveResult:
        prep = self._prepared
        if prep is None or self._plan is None or self._plan.age != prep.age:
            return super()._solve(t, state, timing)  # IPOPT: first step, or after a failure
        start = time.perf_counter()
        qp = prep.qp
        x_init = state.copy()
        psi_ref = qp.w_bar[self._x_idx[0, 2]]
        x_init[2] += 2 * math.pi * round((psi_ref - x_init[2]) / (2 * math.pi))
        inputs = StepInputs(t=t, state=x_init, scenario=self._scenario)
        lbx, ubx = self._bounds(inputs)
        result = self.rti.feedback(qp, lbx, ubx)
        self._feedback_s = time.perf_counter() - start
        if not result.failed:
            self._used_rti = True
            if self.reference_every and self._rti_steps % self.reference_every == 0:
                self._reference(prep, x_init, lbx, ubx, result)
            self._rti_steps += 1
            return result
        self.ipopt_fallbacks += 1
        self.last_failure = f"RTI step: {result.message}"
        w0 = qp.w_bar.copy()
        w0[self._x_idx[0]] = x_init
        return self.solver.solve(w0, qp.p, lbx, ubx, prep.lam_x, qp.lam_g, warm=True)

    def _reference(self, prep: _Prepared, x_init, lbx, ubx, result: SolveResult) -> None:
        """IPOPT on the same OCP, start, parameters and bounds as this RTI step (untimed
        bookkeeping for :attr:`reference_log`)."""
        w0 = prep.qp.w_bar.copy()
        w0[self._x_idx[0]] = x_init
        ref = self.solver.solve(w0, prep.qp.p, lbx, ubx, prep.lam_x, prep.qp.lam_g, warm=True)
        if ref.failed:
            return
        u0 = self.nlp.layout.u_index(0)
        self.reference_log.append(
            {
                "rti_cost": result.cost,
                "ipopt_cost": ref.cost,
                "u0_diff": float(np.max(np.abs(result.w[u0] - ref.w[u0]) / self._tau_max)),
            }
        )

    def _bounds(self, inputs: StepInputs) -> tuple[np.ndarray, np.ndarray]:
        lbx, ubx = super()._bounds(inputs)
        lbx[self._tau_prev_idx] = ubx[self._tau_prev_idx] = self._tau_prev
        return lbx, ubx
