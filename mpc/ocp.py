"""The NMPC's problem as a stage-wise optimal control problem: the previous force as a state.

:func:`mpc.model.build_nlp` lets the smoothness term (and the rate limits) couple ``u_k``
with ``u_{k-1}``, so its Hessian is not block-diagonal by stage, and structure-exploiting QP
solvers (HPIPM, fatrop: Riccati recursions over the stages) cannot take it. Here the force
of the previous interval is part of the state,

    z_k = [x_k (6), tau_{k-1} (3)],   z_{k+1} = [F(x_k, u_k, d), u_k],

so every cost term and constraint of stage k sees only ``(z_k, u_k)``, and the problem is a
standard OCP. ``tau_{-1}`` (the previous command) is fixed by the bounds of ``z_0``, as the
measured state is. The decision vector is ``w = [z_0, u_0, z_1, u_1, ..., u_{N-1}, z_N]``
(the order HPIPM needs), the constraint rows per stage ``[gap_k, path rows of stage k]`` with
``gap_k = f(z_k, u_k) - z_{k+1}`` (the ``A B -I`` pattern). Hard constraints only: a slack of
stage k+1 would couple two stages.

The same cost terms and constraint objects as :func:`mpc.model.build_nlp` build it, so both
transcriptions have the same cost and dynamics on the same inputs (a test checks it), and
the result is an :class:`mpc.model.NlpProblem` that IPOPT (:class:`mpc.solver.NlpSolver`)
solves as it is.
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
from mpc.model import (
    NU,
    NX,
    BuildContext,
    NlpProblem,
    PredictionModel,
    RowCollector,
    StageSymbols,
    declare_parameters,
    weighted_term_costs,
)

__all__ = ["NZ", "AugmentedLayout", "build_ocp"]

NZ = NX + NU  # augmented state [x (6), previous force (3)]


@dataclass(frozen=True)
class AugmentedLayout:
    """Index bookkeeping of ``w = [z_0, u_0, z_1, ..., u_{N-1}, z_N]``.

    Offers what the controller uses of :class:`mpc.model.ShootingLayout` (``x_index``,
    ``u_index``, ``unpack``, ``pack``, ``shift_matrix``, ``size``; no slacks) and
    ``tau_prev_index``, the previous-force part of ``z_k``.
    """

    horizon: int
    n_slack: int = 0  # always 0: the OCP has hard constraints only

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 1:
            raise ConfigurationError(f"horizon must be an integer >= 1, got {self.horizon!r}")

    @property
    def block(self) -> int:
        """Variables per stage: z_k, u_k."""
        return NZ + NU

    @property
    def size(self) -> int:
        return NZ + self.horizon * self.block

    def z_index(self, k: int) -> NDArray[np.intp]:
        """Indices (9,) of z_k, k = 0..N."""
        return np.arange(k * self.block, k * self.block + NZ)

    def x_index(self, k: int) -> NDArray[np.intp]:
        """Indices (6,) of the vessel state x_k, k = 0..N."""
        return self.z_index(k)[:NX]

    def tau_prev_index(self, k: int) -> NDArray[np.intp]:
        """Indices (3,) of the previous force held in z_k (u_{k-1}; k = 0: the command)."""
        return self.z_index(k)[NX:]

    def u_index(self, k: int) -> NDArray[np.intp]:
        """Indices (3,) of u_k, k = 0..N-1."""
        return np.arange(k * self.block + NZ, k * self.block + NZ + NU)

    def s_index(self, k: int) -> NDArray[np.intp]:
        return np.arange(0)

    def unpack(self, w: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """States (N+1, 6), controls (N, 3) and (N, 0) slacks of a decision vector."""
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.size != self.size:
            raise ConfigurationError(f"decision vector has {w.size} entries, expected {self.size}")
        n = self.horizon
        xs = np.stack([w[self.x_index(k)] for k in range(n + 1)])
        us = np.stack([w[self.u_index(k)] for k in range(n)])
        return xs, us, np.zeros((n, 0))

    def pack(
        self, xs: ArrayLike, us: ArrayLike, ss: ArrayLike | None = None, tau_prev=None
    ) -> NDArray:
        """Inverse of :meth:`unpack`; ``z_k``'s previous force is ``u_{k-1}`` and
        ``tau_prev`` (default zero) for k = 0."""
        n = self.horizon
        xs = np.asarray(xs, dtype=float).reshape(n + 1, NX)
        us = np.asarray(us, dtype=float).reshape(n, NU)
        w = np.zeros(self.size)
        for k in range(n + 1):
            w[self.x_index(k)] = xs[k]
            prev = us[k - 1] if k else (np.zeros(NU) if tau_prev is None else tau_prev)
            w[self.tau_prev_index(k)] = prev
        for k in range(n):
            w[self.u_index(k)] = us[k]
        return w

    def shift_matrix(self, fraction: float) -> NDArray[np.float64]:
        """Linear map advancing ``w`` by ``fraction`` of a step (linear interpolation
        between nodes, the last node held), as :meth:`mpc.model.ShootingLayout.shift_matrix`."""
        if not (math.isfinite(fraction) and fraction >= 0.0):
            raise ConfigurationError(f"shift must be a number of steps >= 0, got {fraction}")
        n = self.horizon
        j, a = int(math.floor(fraction)), fraction - math.floor(fraction)
        S = np.zeros((self.size, self.size))
        for index_of, last in ((self.z_index, n), (self.u_index, n - 1)):
            for node in range(last + 1):
                n0, n1 = min(node + j, last), min(node + j + 1, last)
                for r, c0, c1 in zip(index_of(node), index_of(n0), index_of(n1), strict=True):
                    S[r, c0] += 1.0 - a
                    S[r, c1] += a
        return S


def build_ocp(
    model: PredictionModel,
    context: BuildContext,
    terms: Mapping[str, Any],
    constraints: list[Any],
) -> NlpProblem:
    """The stage-wise OCP of the same terms and constraints as :func:`mpc.model.build_nlp`.

    Parameters and their layout (``weights`` first, then each declared name once) are built
    the same way, so one parameter vector serves both. Constraints that need slack variables
    (soft collision) are refused: choose ``collision = "hard"``.

    Returns
    -------
    NlpProblem
        With an :class:`AugmentedLayout`; ``ng`` per stage is in ``g_blocks``.
    """
    if not terms:
        raise ConfigurationError("an NLP needs at least one cost term")
    if any(c.n_slack(context) for c in constraints):
        raise ConfigurationError(
            "the stage-wise OCP (solver 'rti') has hard constraints only: set "
            "constraints.collision to 'hard' or 'off'"
        )
    p, psyms, params = declare_parameters(context, terms, constraints)
    weights = psyms["weights"]

    n = context.horizon
    layout = AugmentedLayout(n)
    w = ca.SX.sym("w", layout.size)
    zs = [w[layout.z_index(k).tolist()] for k in range(n + 1)]
    us = [w[layout.u_index(k).tolist()] for k in range(n)]

    def stage_symbols(k: int) -> StageSymbols:
        u = us[k] if k < n else None
        u_prev = None if u is None else zs[k][NX:]
        return StageSymbols(k, zs[k][:NX], u, u_prev, psyms, context)

    per_term = weighted_term_costs(terms, weights, stage_symbols, context)
    f = sum(per_term[1:], per_term[0])

    rows = RowCollector()
    add = rows.add

    for k in range(n + 1):
        st = stage_symbols(k)
        if not st.terminal:
            gap = ca.vertcat(model.F(st.x, st.u, psyms["disturbance"]), st.u) - zs[k + 1]
            add("defect", k, gap, np.zeros(NZ), np.zeros(NZ))
        for c in constraints:
            expr = c.stage(st, None)
            if expr is not None and expr.shape[0]:
                lo, hi = c.bounds(k, expr.shape[0])
                add(c.name, k, expr, lo, hi)

    return rows.problem(w, p, f, layout, params, terms, per_term)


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
