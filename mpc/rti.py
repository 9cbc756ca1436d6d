"""Real-time iteration (SQP-RTI) for the stage-wise OCP (:class:`mpc.transcription.StageWise`).

One SQP iteration per control period, split in two (Diehl's real-time iteration):

* :meth:`RtiSolver.prepare` (before the measurement): at the warm start ``w_bar`` (the last
  plan shifted by one control period) and its multipliers, evaluate the objective gradient,
  the constraints, their Jacobian and the Hessian of the Lagrangian, and convexify the
  Hessian stage by stage (eigenvalues clipped at ``hessian_floor``: the learned fields and
  the heading terms make it indefinite). No measured state is used here.
* :meth:`RtiSolver.feedback` (once the state is known): the only new numbers are the bounds
  (the measured state fixes ``z_0``); one QP in the step ``dw`` with HPIPM (a Riccati-based
  interior point solver for stage-wise QPs), ``w = w_bar + dw``, the QP's multipliers are
  the new multipliers.

A feedback step counts as failed when the QP solver fails, the result is not finite, or the
new iterate violates a nonlinear constraint (dynamics gaps, collision rows, bounds) by more
than ``max_violation``: the controller then solves the same OCP with IPOPT.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError
from mpc.buffered import BufferedFunction
from mpc.config import QP_SOLVERS
from mpc.problem import NlpProblem
from mpc.qp_data import StageWiseQpData
from mpc.solver import STATUS_FAILED, STATUS_OK, SolveResult

__all__ = ["PreparedQp", "RtiSolver", "path_rows_per_stage"]


def path_rows_per_stage(problem: NlpProblem) -> list[int]:
    """Rows of each stage k = 0..N besides its gap (HPIPM's ``ng``)."""
    n = problem.layout.horizon
    ng = [0] * (n + 1)
    for kind, stages in problem.g_blocks:
        if kind == "defect":
            continue
        for k, start, stop in stages:
            ng[k] += stop - start
    return ng


@dataclass(frozen=True)
class PreparedQp:
    """The QP of one RTI step, linearised at ``w_bar`` (everything but the bounds)."""

    w_bar: np.ndarray  # (n,) linearisation point
    p: np.ndarray  # parameters
    h: np.ndarray  # nonzeros of the convexified Hessian of the Lagrangian (RtiSolver.h_sparsity)
    grad: np.ndarray  # objective gradient at w_bar
    a: np.ndarray  # nonzeros of the constraint Jacobian at w_bar (RtiSolver.a_sparsity)
    lba: np.ndarray  # lbg - g(w_bar)
    uba: np.ndarray  # ubg - g(w_bar)
    lam_g: np.ndarray  # multipliers the Hessian was taken with (QP warm start)
    f_bar: float  # objective at w_bar


class RtiSolver:
    """QP data functions and the QP solver of one stage-wise OCP.

    Parameters
    ----------
    problem : NlpProblem
        Built on the stage-wise transcription (:class:`mpc.transcription.StageWiseLayout`).
    qp_solver : str
        ``"hpipm"``.
    hessian_floor : float
        Smallest eigenvalue kept in each stage's Hessian block.
    max_violation : float
        Largest constraint violation of an accepted iterate (m, m/s, rad, N).
    jit : bool
        Compile the QP data's dynamics and rest to C (:class:`mpc.qp_data.StageWiseQpData`,
        cached on disk; seconds to compile, docs/mpc.md).
    jit_flags : tuple of str
        Compiler flags for ``jit`` (:data:`mpc.config.JIT_FLAGS`).
    """

    def __init__(
        self,
        problem: NlpProblem,
        qp_solver: str = "hpipm",
        hessian_floor: float = 1e-4,
        max_violation: float = 1e-2,
        jit: bool = False,
        jit_flags: tuple[str, ...] = ("-O1",),
    ) -> None:
        self.problem = problem
        self.hessian_floor = float(hessian_floor)
        self.max_violation = float(max_violation)
        self._data = StageWiseQpData(problem, jit, jit_flags)
        lay = problem.layout
        n, size = lay.horizon, lay.size
        # Stage k's variables [z_k, u_k] are contiguous (the terminal block is z_N alone):
        # the Hessian is block-diagonal by stage. Its (N+1) square blocks (the terminal one
        # padded) are convexified in one batched eigh and gathered into the QP's
        # block-diagonal sparsity.
        m = lay.block
        rows, cols = [], []
        for k in range(n + 1):
            width = min(m, size - k * m)
            for j in range(width):  # column-major: column j, then its rows
                for i in range(width):
                    rows.append(k * m + i)
                    cols.append(k * m + j)
        self.h_sparsity = ca.Sparsity.triplet(size, size, rows, cols)
        rr, cc = (np.asarray(v) for v in self.h_sparsity.get_triplet())
        self._h_gather = (rr // m) * m * m + (rr % m) * m + (cc % m)
        self.a_sparsity = self._data.a_sparsity
        if qp_solver not in QP_SOLVERS:
            raise ConfigurationError(f"unknown QP solver {qp_solver!r}; known: {QP_SOLVERS}")
        opts = {
            "N": n,
            "nx": [lay.nz] * (n + 1),
            "nu": [lay.block - lay.nz] * n + [0],
            "ng": path_rows_per_stage(problem),
            "print_time": False,
            "error_on_fail": False,
            # HPIPM's own default tolerances are out of reach in double precision here (it
            # stops at iter_max with a converged iterate): 1e-6 on every residual.
            "hpipm": {"iter_max": 50, "mode": "speed", "res_g_max": 1e-6, "res_b_max": 1e-6,
                      "res_d_max": 1e-6, "res_m_max": 1e-6},
        }  # fmt: skip
        self.qp = ca.conic("rti_qp", qp_solver, {"h": self.h_sparsity, "a": self.a_sparsity}, opts)
        self._qp = BufferedFunction(self.qp)  # no DM conversions: about 1 ms a step

    # --------------------------------------------------------------------------- phases
    def prepare(self, w_bar: np.ndarray, lam_g: np.ndarray, p: np.ndarray) -> PreparedQp:
        """Linearise at ``w_bar`` with multipliers ``lam_g`` and parameters ``p``."""
        data = self._data.evaluate(w_bar, p, lam_g)
        # The terminal block's padding beyond z_N is zero (StageWiseQpData writes none):
        # its eigenvalues are floored there, and the gather leaves it out.
        eig, vec = np.linalg.eigh(data.hessian_blocks)
        convex = (vec * np.maximum(eig, self.hessian_floor)[:, None, :]) @ vec.transpose(0, 2, 1)
        nlp = self.problem
        return PreparedQp(
            w_bar=np.asarray(w_bar, dtype=float),
            p=np.asarray(p, dtype=float),
            h=convex.flat[self._h_gather],
            grad=data.gradient,
            a=data.jacobian,
            lba=nlp.lbg - data.g,
            uba=nlp.ubg - data.g,
            lam_g=np.asarray(lam_g, dtype=float),
            f_bar=data.f,
        )

    def feedback(self, prep: PreparedQp, lbx: np.ndarray, ubx: np.ndarray) -> SolveResult:
        """One QP with the variable bounds ``lbx``, ``ubx`` (the measured state among them).

        Returns a :class:`mpc.solver.SolveResult` (``iterations`` counts the QP's).
        """
        start = time.perf_counter()
        try:
            dw, _, lam_a, lam_x = self._qp(
                prep.h, prep.grad, prep.a, prep.lba, prep.uba, lbx - prep.w_bar, ubx - prep.w_bar
            )
            error = ""
        except RuntimeError as exc:  # CasADi's errors from inside the QP solver
            dw, error = None, f"{type(exc).__name__}: {exc}"
        stats = self._qp.stats()
        iterations = int(stats.get("iter_count", 0) or 0)
        if dw is None or not stats.get("success", False):
            seconds = time.perf_counter() - start
            reason = error or f"QP failed: {stats.get('return_status', '')}"
            return SolveResult(STATUS_FAILED, reason, iterations=iterations, seconds=seconds)
        w = prep.w_bar + dw
        g, f = self._data.check(w, prep.p)
        seconds = time.perf_counter() - start
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
            return SolveResult(STATUS_FAILED, "non-finite RTI iterate", seconds=seconds)
        nlp = self.problem
        viol = max(
            float(np.max(np.maximum(nlp.lbg - g, 0.0), initial=0.0)),
            float(np.max(np.maximum(g - nlp.ubg, 0.0), initial=0.0)),
            float(np.max(np.maximum(lbx - w, 0.0), initial=0.0)),
            float(np.max(np.maximum(w - ubx, 0.0), initial=0.0)),
        )
        if viol > self.max_violation:
            return SolveResult(
                STATUS_FAILED, f"RTI iterate violates its constraints by {viol:.3g}",
                iterations=iterations, seconds=seconds,
            )  # fmt: skip
        return SolveResult(
            STATUS_OK,
            "rti",
            w=w,
            lam_x=lam_x,
            lam_g=lam_a,
            cost=float(f),
            iterations=iterations,
            seconds=seconds,
        )
