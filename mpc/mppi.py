"""MPPI as the NMPC's solver: the same problem, scored by sampling instead of Newton steps.

:class:`MppiSolver` answers :meth:`mpc.solver.NlpSolver.solve`'s call with Model Predictive Path
Integral control (Williams et al. 2017, the ``pytorch-mppi`` package): ``samples`` force
sequences are drawn around the warm start (the controller's shifted previous plan), rolled
out through the prediction model's own step function (``PredictionModel.F``) and scored by the
NLP's own objective, so ``mppi-learned`` and ``mpc-learned`` minimise one cost built by one
piece of code (the terms of :mod:`mpc.costs` with the same parameters each step).

How a sampled trajectory is scored (:meth:`MppiSolver.score`), for each sample:

1. the states ``x_1..x_N`` from the rollout, so the shooting defects are zero;
2. the slack of each stage set to the smallest value that satisfies the soft constraint rows
   of that stage (``max(0, max_r(lbg_r - g_r))``), which is the slack the NLP would choose for
   this trajectory: the objective then includes the NLP's own slack penalty;
3. the objective ``f(w, p)`` plus ``violation_weight`` times the sum of squared violations of
   every remaining row and state bound (hard collision rows, rate limits, speed limits), 0 for
   a trajectory the NLP could accept.

A trajectory the NLP accepts therefore scores exactly its objective value; a test checks it.
MPPI's own control cost (``lambda * u^T Sigma^-1 eps``, the importance-sampling term) comes on
top inside the library, as the algorithm prescribes.

Options (``[solver.options]`` of a variant with ``[solver] name = "mppi"``; typed and bounded
by :data:`mpc.config.SOLVER_OPTIONS`): ``mppi.samples`` K, ``mppi.lambda`` the temperature,
``mppi.noise`` the sampling standard deviation as a fraction of each axis's thrust limit,
``mppi.iterations`` refinements per control step, ``mppi.seed`` and
``mppi.violation_weight``. The thrust limits are MPPI's sampling bounds. The random stream
restarts from the seed at the first solve of every episode, inside a forked torch RNG, so an
episode's forces are the same whatever ran before it in the process.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError
from mpc.config import SolverConfig
from mpc.prediction import NX, PredictionModel
from mpc.problem import NlpProblem, slack_groups
from mpc.solver import STATUS_FAILED, STATUS_OK, SolveResult

__all__ = ["MPPI_DEFAULTS", "MppiSolver"]

#: Defaults of the ``mppi.*`` solver options (chosen on training scenarios: docs/mpc.md).
MPPI_DEFAULTS: dict[str, Any] = {
    "mppi.samples": 128,
    "mppi.lambda": 1.0,
    "mppi.noise": 0.3,
    "mppi.iterations": 1,
    "mppi.seed": 0,
    "mppi.violation_weight": 1.0e4,
    "mppi.support_points": 0,
}


class MppiSolver:
    """Sampling solver of an :class:`~mpc.problem.NlpProblem` (see the module docstring).

    Parameters
    ----------
    nlp : NlpProblem
        The NMPC's problem, built by :func:`mpc.problem.build_nlp`.
    model : PredictionModel
        The prediction model whose step function ``F`` rolls the samples out; its ``dt`` is
        the problem's stage length.
    cfg : SolverConfig
        ``name == "mppi"``, with the ``mppi.*`` options.
    slacks : sequence of (kind, n_slack)
        Each constraint's row kind (its ``g_blocks`` name) and its slack count per stage, in
        the order of the problem's constraints (their slacks' order in a stage's block); a
        soft constraint has one slack per stage that relaxes all its rows of the stage.
    """

    def __init__(
        self,
        nlp: NlpProblem,
        model: PredictionModel,
        cfg: SolverConfig,
        slacks: tuple[tuple[str, int], ...] = (),
    ) -> None:
        if cfg.name != "mppi":
            raise ConfigurationError(f"MppiSolver needs solver.name 'mppi', got {cfg.name!r}")
        options = {**MPPI_DEFAULTS, **dict(cfg.options)}
        self.samples = int(options["mppi.samples"])
        self.temperature = float(options["mppi.lambda"])
        self.noise = float(options["mppi.noise"])
        self.iterations = int(options["mppi.iterations"])
        self.seed = int(options["mppi.seed"])
        self.violation_weight = float(options["mppi.violation_weight"])
        self.support_points = int(options["mppi.support_points"])
        if self.support_points > nlp.layout.horizon:
            raise ConfigurationError(
                f"mppi.support_points ({self.support_points}) must not exceed the horizon "
                f"({nlp.layout.horizon})"
            )
        self.nlp = nlp
        self.model = model
        lay = nlp.layout
        self.horizon = lay.horizon
        self._x_idx = np.stack([lay.x_index(k) for k in range(lay.horizon + 1)])  # (N+1, 6)
        self._u_idx = np.stack([lay.u_index(k) for k in range(lay.horizon)])  # (N, 3)
        # The rows without the shooting defects, which a rollout satisfies by construction:
        # slicing them off drops the RK4 graph from the function (a quarter of the work).
        rows = np.ones(nlp.g.shape[0], dtype=bool)
        for kind, stages in nlp.g_blocks:
            if kind == "defect":
                for _, start, stop in stages:
                    rows[start:stop] = False
        self._rows = np.flatnonzero(rows)
        self._f = ca.Function("mppi_f", [nlp.w, nlp.p], [nlp.f])
        self._g = ca.Function("mppi_g", [nlp.w, nlp.p], [nlp.g[self._rows.tolist()]])
        self._maps: dict[int, tuple[ca.Function, ca.Function, ca.Function]] = {}
        self._dist_slice = nlp.params.slices["disturbance"]
        # Rows that a stage's slack relaxes: (row indices, slack index in w), per stage.
        self._slack_groups: list[tuple[np.ndarray, int]] = []
        row_of = np.full(nlp.g.shape[0], -1)
        row_of[self._rows] = np.arange(len(self._rows))  # a row's place in mppi_g's output
        for rows, s_index in slack_groups(nlp, tuple(slacks)):
            self._slack_groups.append((row_of[rows], s_index))
        self._lbg = np.asarray(nlp.lbg, dtype=float)[self._rows]
        self._ubg = np.asarray(nlp.ubg, dtype=float)[self._rows]
        self._n_g = len(nlp.lbg)
        self._rng_state = None
        self.last_sample_costs = np.zeros(0)

    # ----------------------------------------------------------------------- scoring
    def _mapped(self, count: int) -> tuple[ca.Function, ca.Function, ca.Function]:
        if count not in self._maps:
            if len(self._maps) > 4:  # a test's odd batch sizes: keep the cache bounded
                self._maps.clear()
            self._maps[count] = (
                self._f.map(count),
                self._g.map(count),
                self.model.F.map(count),
            )
        return self._maps[count]

    def pack(
        self, x0: np.ndarray, xs: np.ndarray, us: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Decision vectors (n_w, K) for K trajectories, their slacks filled as the NLP would,
        and their constraint rows (defects left out) at those slacks.

        ``x0`` (6,), ``xs`` (K, N, 6) the states x_1..x_N, ``us`` (K, N, 3) the forces.
        """
        count = xs.shape[0]
        W = np.zeros((self.nlp.layout.size, count))
        W[self._x_idx[0]] = np.asarray(x0, dtype=float).reshape(NX, 1)
        W[self._x_idx[1:].reshape(-1)] = xs.transpose(1, 2, 0).reshape(-1, count)
        W[self._u_idx.reshape(-1)] = us.transpose(1, 2, 0).reshape(-1, count)
        g = np.asarray(self._mapped(count)[1](W, p))  # (rows, K), slacks 0
        for rows, s_index in self._slack_groups:
            slack = np.maximum(0.0, (self._lbg[rows, None] - g[rows]).max(axis=0))
            W[s_index] = slack
            g[rows] += slack  # each row is g_r(x) + s: no second evaluation
        return W, g

    def score(
        self,
        W: np.ndarray,
        g: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
    ) -> np.ndarray:
        """Cost (K,) of the decision vectors ``W`` (n_w, K) with rows ``g`` (from
        :meth:`pack`): the NLP objective plus ``violation_weight`` times the squared
        violation of every row and state bound."""
        f = np.asarray(self._mapped(W.shape[1])[0](W, p)).reshape(-1)
        over = np.maximum(self._lbg[:, None] - g, 0.0) + np.maximum(g - self._ubg[:, None], 0.0)
        # The thrust bounds hold by construction (MPPI clamps); the state bounds need not.
        idx = self._x_idx[1:].reshape(-1)
        lo, hi = lbx[idx, None], ubx[idx, None]
        xw = W[idx]
        with np.errstate(invalid="ignore"):  # inf - inf where a bound is absent
            bound = np.nan_to_num(np.maximum(lo - xw, 0.0) + np.maximum(xw - hi, 0.0))
        # A sample that leaves the harbour at a wild speed may overflow to inf: MPPI gives it
        # zero weight (and a step whose every sample is inf fails, see solve).
        with np.errstate(over="ignore", invalid="ignore"):
            violation = (over**2).sum(axis=0) + (bound**2).sum(axis=0)
        return f + self.violation_weight * violation

    # ------------------------------------------------------------------------- solve
    def _controller(self, dynamics, trajectory_cost, sigma, nominal, u_lo, u_hi) -> Any:
        """The pytorch-mppi object of one solve (KMPPI with control points, else MPPI): the
        whole cost is the trajectory's (a terminal cost over the rollout), none per stage."""
        import torch  # noqa: PLC0415
        from pytorch_mppi import KMPPI, MPPI  # noqa: PLC0415

        def running_cost(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            return torch.zeros(state.shape[0], dtype=torch.float64)

        kind, extra = MPPI, {}
        if self.support_points:
            kind, extra = KMPPI, {"num_support_pts": self.support_points}
        mppi = kind(
            dynamics,
            running_cost,
            NX,
            sigma,
            num_samples=self.samples,
            horizon=self.horizon,
            terminal_state_cost=trajectory_cost,
            lambda_=self.temperature,
            u_min=torch.tensor(u_lo),
            u_max=torch.tensor(u_hi),
            U_init=nominal,
            **extra,
        )
        if self.support_points:
            # The control points on the nominal sequence: the RBF interpolation passes through
            # them, so the warm start is kept at the support times.
            times = mppi.Tk[0].numpy()
            steps = np.arange(self.horizon)
            theta = np.stack([np.interp(times, steps, col) for col in nominal.numpy().T], 1)
            mppi.theta = torch.from_numpy(theta)
            mppi.U, _ = mppi.deparameterize_to_trajectory_single(mppi.theta)
        return mppi

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lam_x0: np.ndarray,
        lam_g0: np.ndarray,
        warm: bool,
    ) -> SolveResult:
        """One MPPI update of the warm start ``x0`` (its forces are the nominal sequence).

        The same call as :meth:`mpc.solver.NlpSolver.solve`; the multipliers are returned as
        zeros. ``warm=False`` (an episode's first solve) restarts the random stream.
        """
        import torch  # noqa: PLC0415 - only MPPI variants need torch here

        start = time.perf_counter()
        state0 = np.asarray(lbx[self._x_idx[0]], dtype=float)
        u_lo = np.asarray(lbx[self._u_idx[0]], dtype=float)
        u_hi = np.asarray(ubx[self._u_idx[0]], dtype=float)
        d = np.asarray(p[self._dist_slice], dtype=float).reshape(-1, 1)
        K = self.samples
        step = self._mapped(K)[2]

        def dynamics(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            nxt = step(state.numpy().T, u.numpy().T, d)
            return torch.from_numpy(np.asarray(nxt).T.copy())

        def trajectory_cost(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            xs, us = states[0].numpy(), actions[0].numpy()
            return torch.from_numpy(self.score(*self.pack(state0, xs, us, p), p, lbx, ubx))

        sigma = torch.diag(torch.tensor((self.noise * u_hi) ** 2, dtype=torch.float64))
        nominal = torch.tensor(x0[self._u_idx].copy(), dtype=torch.float64)  # (N, 3)
        if not warm or self._rng_state is None:
            gen = torch.Generator().manual_seed(self.seed)
            self._rng_state = gen.get_state()
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self._rng_state)
            mppi = self._controller(dynamics, trajectory_cost, sigma, nominal, u_lo, u_hi)
            state_t = torch.tensor(state0)
            for _ in range(self.iterations):
                mppi.command(state_t, shift_nominal_trajectory=False)
            self._rng_state = torch.get_rng_state()
        self.last_sample_costs = mppi.cost_total.numpy().copy()  # (K,) for diagnostics
        us = np.clip(mppi.U.numpy(), u_lo, u_hi)  # (N, 3)
        xs = self.model.rollout(state0, us, d.reshape(-1))  # (N+1, 6)
        W, g = self.pack(state0, xs[None, 1:], us[None], p)
        cost = float(self.score(W, g, p, lbx, ubx)[0])
        seconds = time.perf_counter() - start
        if not (np.all(np.isfinite(W)) and np.isfinite(cost)):
            return SolveResult(STATUS_FAILED, "mppi: non-finite rollout", seconds=seconds)
        w = W[:, 0]
        return SolveResult(
            STATUS_OK,
            "mppi",
            w=w,
            lam_x=np.zeros_like(w),
            lam_g=np.zeros(self._n_g),
            cost=cost,
            iterations=self.iterations,
            seconds=seconds,
        )
