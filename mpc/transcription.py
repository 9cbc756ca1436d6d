"""The NMPC's two transcriptions: how the horizon becomes a decision vector and its gaps.

:func:`mpc.problem.build_nlp` sums the cost terms and stacks the constraints over one of
these, stage by stage (rockit's "method" objects serve the same purpose). Both give the cost
terms and constraints the same :class:`mpc.problem.StageSymbols`, so one set of terms builds
either problem; they differ in what the decision vector holds and in what couples the stages:

* :class:`MultipleShooting` (IPOPT, the nlpsol plugins, MPPI)::

      w = [x_0, u_0, s_1, x_1, u_1, s_2, x_2, ..., u_{N-1}, s_N, x_N]

  with states ``x_k`` (6,), controls ``u_k = tau_k`` (3,) and ``n_slack`` slack variables
  ``s_k`` per predicted state (``k = 1..N``; soft constraints on ``x_k`` use ``s_k``). The
  defects are ``x_{k+1} - F(x_k, u_k, d) = 0``; the smoothness term and the rate limits of
  stage 0 see the previous command as the parameter ``tau_prev``, and those of stage k the
  control ``u_{k-1}``, so the Hessian couples neighbouring stages.
* :class:`StageWise` (the real-time iteration's QP, HPIPM): the previous force is part of the
  state, ``z_k = [x_k (6), tau_{k-1} (3), s_k (n_slack)]``, and the control is
  ``v_k = [u_k (3), sigma_k (n_slack)]`` with ``z_{k+1} = [F(x_k, u_k, d), u_k, sigma_k]``:
  the slack of x_{k+1} is chosen with the control of stage k and carried into z_{k+1}, so that
  every cost term and constraint of stage k sees only ``(z_k, v_k)`` and the problem is a
  standard OCP (Riccati recursions over the stages can take it). ``w = [z_0, v_0, z_1, v_1,
  ..., v_{N-1}, z_N]`` (the order HPIPM needs), gaps ``f(z_k, v_k) - z_{k+1}`` (the ``A B -I``
  pattern). ``tau_{-1}`` is fixed by the bounds of ``z_0``, as the measured state is, and
  ``s_0`` (no constraint uses it) to zero (:meth:`DecisionLayout.fixed_zero_index`).

In both, ``x_0`` is a decision variable fixed by its bounds to the measured state. The layouts
(:class:`ShootingLayout`, :class:`StageWiseLayout`) own the indexing; what the controller does
with a decision vector (pack, unpack, the warm-start shift, the previous force's indices)
is written once, in :class:`DecisionLayout`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError
from mpc.prediction import NDIST, NU, NX, PredictionModel

__all__ = [
    "NZ",
    "DecisionLayout",
    "MultipleShooting",
    "ShootingLayout",
    "StageWise",
    "StageWiseLayout",
    "Transcribed",
]

NZ = NX + NU  # the stage-wise state [x (6), previous force (3)]

_EMPTY = np.arange(0)


@dataclass(frozen=True)
class DecisionLayout:
    """Index bookkeeping of a decision vector: what both transcriptions share.

    A subclass gives :attr:`size` and the indices of ``x_k``, ``u_k``, ``s_k`` and (stage-wise)
    the previous force held with ``x_k``; packing, unpacking and the warm-start shift follow
    from those indices.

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
    def size(self) -> int:
        """Length of the decision vector."""
        raise NotImplementedError

    def x_index(self, k: int) -> NDArray[np.intp]:
        """Indices (6,) of x_k, k = 0..N."""
        raise NotImplementedError

    def u_index(self, k: int) -> NDArray[np.intp]:
        """Indices (3,) of u_k, k = 0..N-1."""
        raise NotImplementedError

    def s_index(self, k: int) -> NDArray[np.intp]:
        """Indices (n_slack,) of s_k, k = 1..N."""
        raise NotImplementedError

    def tau_prev_index(self, k: int) -> NDArray[np.intp]:
        """Indices of the previous force held with x_k (u_{k-1}; k = 0: the last command);
        empty where the previous force is not a variable."""
        return _EMPTY

    def sigma_index(self, k: int) -> NDArray[np.intp]:
        """Indices of the slack chosen with u_k for x_{k+1} (k = 0..N-1; stage-wise only)."""
        return _EMPTY

    def fixed_zero_index(self) -> NDArray[np.intp]:
        """Variables that nothing uses, fixed to zero by the bounds (stage-wise: s_0)."""
        return _EMPTY

    # One index array per kind, built once: unpack and pack run at every control step.
    @cached_property
    def _rows(self) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        n = self.horizon
        xs = np.stack([self.x_index(k) for k in range(n + 1)])
        us = np.stack([self.u_index(k) for k in range(n)])
        ss = np.stack([self.s_index(k) for k in range(1, n + 1)]).reshape(n, self.n_slack)
        return xs, us, ss

    def unpack(self, w: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """States (N+1, 6), controls (N, 3) and slacks (N, n_slack) of a decision vector."""
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.size != self.size:
            raise ConfigurationError(f"decision vector has {w.size} entries, expected {self.size}")
        xs, us, ss = self._rows
        return w[xs], w[us], w[ss]

    def pack(
        self,
        xs: ArrayLike,
        us: ArrayLike,
        ss: ArrayLike | None = None,
        tau_prev: ArrayLike | None = None,
    ) -> NDArray:
        """Inverse of :meth:`unpack`: slacks default to zero; where the previous force is a
        variable, that of x_k is ``u_{k-1}`` and ``tau_prev`` (default zero) for k = 0."""
        n = self.horizon
        xs = np.asarray(xs, dtype=float).reshape(n + 1, NX)
        us = np.asarray(us, dtype=float).reshape(n, NU)
        x_rows, u_rows, s_rows = self._rows
        w = np.zeros(self.size)
        w[x_rows], w[u_rows] = xs, us
        if ss is not None and self.n_slack:
            w[s_rows] = np.asarray(ss, dtype=float).reshape(n, self.n_slack)
        if self.tau_prev_index(0).size:
            first = np.zeros(NU) if tau_prev is None else np.asarray(tau_prev, dtype=float)
            for k in range(n + 1):
                w[self.tau_prev_index(k)] = us[k - 1] if k else first
        return w

    def shift_matrix(self, fraction: float) -> NDArray[np.float64]:
        """Linear map that advances a decision vector by ``fraction`` of a prediction step.

        Every trajectory (states, controls, slacks, held forces) is resampled at
        ``t + fraction * dt`` by linear interpolation between neighbouring nodes, and held at
        its last node beyond the end. The MPC's step (0.2 s) may be longer than the control
        period (0.1 s), so the warm start of the next solve shifts by ``control_period / dt``
        of a step, not by a whole one (and by more after a failed solve). The same map shifts
        the bound multipliers, which live on the same variables.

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
        groups = (
            (self.x_index, 0, n),
            (self.tau_prev_index, 0, n),
            (self.u_index, 0, n - 1),
            (self.s_index, 1, n),
            (self.sigma_index, 0, n - 1),
        )
        for index_of, first, last in groups:
            for node in range(first, last + 1):
                n0, n1 = min(node + j, last), min(node + j + 1, last)
                for r, c0, c1 in zip(index_of(node), index_of(n0), index_of(n1), strict=True):
                    S[r, c0] += 1.0 - a
                    S[r, c1] += a
        return S


@dataclass(frozen=True)
class ShootingLayout(DecisionLayout):
    """``w = [x_0, u_0, s_1, x_1, ..., u_{N-1}, s_N, x_N]`` (see the module docstring)."""

    @property
    def block(self) -> int:
        """Variables per interval: u_k, s_{k+1}, x_{k+1}."""
        return NU + self.n_slack + NX

    @property
    def size(self) -> int:
        return NX + self.horizon * self.block

    def x_index(self, k: int) -> NDArray[np.intp]:
        start = 0 if k == 0 else NX + (k - 1) * self.block + NU + self.n_slack
        return np.arange(start, start + NX)

    def u_index(self, k: int) -> NDArray[np.intp]:
        start = NX + k * self.block
        return np.arange(start, start + NU)

    def s_index(self, k: int) -> NDArray[np.intp]:
        start = NX + (k - 1) * self.block + NU
        return np.arange(start, start + self.n_slack)


@dataclass(frozen=True)
class StageWiseLayout(DecisionLayout):
    """``w = [z_0, v_0, z_1, ..., v_{N-1}, z_N]``, ``z_k = [x_k, tau_{k-1}, s_k]``,
    ``v_k = [u_k, sigma_k]`` (see the module docstring)."""

    @property
    def nz(self) -> int:
        """Stage state size: x (6), the previous force (3), the slacks."""
        return NZ + self.n_slack

    @property
    def block(self) -> int:
        """Variables per stage: z_k, v_k."""
        return self.nz + NU + self.n_slack

    @property
    def size(self) -> int:
        return self.nz + self.horizon * self.block

    def z_index(self, k: int) -> NDArray[np.intp]:
        """Indices (nz,) of z_k, k = 0..N."""
        return np.arange(k * self.block, k * self.block + self.nz)

    def x_index(self, k: int) -> NDArray[np.intp]:
        return self.z_index(k)[:NX]

    def tau_prev_index(self, k: int) -> NDArray[np.intp]:
        return self.z_index(k)[NX:NZ]

    def u_index(self, k: int) -> NDArray[np.intp]:
        return np.arange(k * self.block + self.nz, k * self.block + self.nz + NU)

    def s_index(self, k: int) -> NDArray[np.intp]:
        return self.z_index(k)[NZ:]

    def sigma_index(self, k: int) -> NDArray[np.intp]:
        start = k * self.block + self.nz + NU
        return np.arange(start, start + self.n_slack)

    def fixed_zero_index(self) -> NDArray[np.intp]:
        return self.s_index(0)


@dataclass(frozen=True)
class Transcribed:
    """The symbols of one transcription (SX).

    Attributes
    ----------
    w : SX (size, 1)
        Decision vector.
    xs : list of SX (6, 1)
        x_0..x_N.
    us : list of SX (3, 1)
        u_0..u_{N-1}.
    u_prev : list of SX (3, 1)
        What stage k = 0..N-1 sees as the previous force.
    ss : list of SX (n_slack, 1)
        s_1..s_N (empty SX when n_slack == 0).
    gaps : list of SX
        The equality rows that close stage k -> k+1, k = 0..N-1.
    layout : DecisionLayout
    """

    w: ca.SX
    xs: list
    us: list
    u_prev: list
    ss: list
    gaps: list
    layout: DecisionLayout


class MultipleShooting:
    """The multiple-shooting transcription (see the module docstring); slacks allowed."""

    allows_slack = True

    def layout(self, horizon: int, n_slack: int) -> ShootingLayout:
        return ShootingLayout(horizon, n_slack)

    def transcribe(
        self, model: PredictionModel, layout: DecisionLayout, params: dict[str, Any]
    ) -> Transcribed:
        """Decision symbols and defects ``x_{k+1} - F(x_k, u_k, d)`` (this sign and order let
        fatrop detect the stages) under the parameters' ``disturbance`` (zero if absent); the
        previous force of stage 0 is the parameter ``tau_prev`` (zero if absent)."""
        d = params.get("disturbance", ca.DM.zeros(NDIST))
        n = layout.horizon
        w = ca.SX.sym("w", layout.size)
        xs = [w[layout.x_index(k).tolist()] for k in range(n + 1)]
        us = [w[layout.u_index(k).tolist()] for k in range(n)]
        ss = [w[layout.s_index(k).tolist()] for k in range(1, n + 1)]
        defects = ca.vertcat(*[xs[k + 1] - model.F(xs[k], us[k], d) for k in range(n)])
        gaps = [defects[k * NX : (k + 1) * NX] for k in range(n)]
        u_prev = [params.get("tau_prev", ca.DM.zeros(NU)), *us[:-1]]
        return Transcribed(w=w, xs=xs, us=us, u_prev=u_prev, ss=ss, gaps=gaps, layout=layout)


class StageWise:
    """The stage-wise transcription, the previous force and the slacks states (see the module
    docstring)."""

    allows_slack = True

    def layout(self, horizon: int, n_slack: int) -> StageWiseLayout:
        return StageWiseLayout(horizon, n_slack)

    def transcribe(
        self, model: PredictionModel, layout: DecisionLayout, params: dict[str, Any]
    ) -> Transcribed:
        """Decision symbols and gaps ``[F(x_k, u_k, d), u_k, sigma_k] - z_{k+1}``."""
        d = params.get("disturbance", ca.DM.zeros(NDIST))
        n = layout.horizon
        w = ca.SX.sym("w", layout.size)
        zs = [w[layout.z_index(k).tolist()] for k in range(n + 1)]
        us = [w[layout.u_index(k).tolist()] for k in range(n)]
        sigmas = [w[layout.sigma_index(k).tolist()] for k in range(n)]
        gaps = [
            ca.vertcat(model.F(zs[k][:NX], us[k], d), us[k], sigmas[k]) - zs[k + 1]
            for k in range(n)
        ]
        return Transcribed(
            w=w,
            xs=[z[:NX] for z in zs],
            us=us,
            u_prev=[z[NX:NZ] for z in zs[:n]],
            ss=[z[NZ:] for z in zs[1:]],
            gaps=gaps,
            layout=layout,
        )
