"""The real-time iteration's QP data, evaluated by parts of the stage-wise OCP.

One SQP step needs, at the linearisation point ``w``, the objective gradient, the constraint
values and Jacobian and the Hessian of the Lagrangian. Differentiating the whole horizon as one
expression graph (CasADi's SX virtual machine) spends its time on two things that repeat every
stage, so this module evaluates three parts and assembles them:

* **Dynamics.** Every gap row is ``[F(x_k, u_k, d), u_k, sigma_k] - z_{k+1}``
  (:class:`mpc.transcription.StageWise`). ``F`` is the same function at every stage, so its
  value, Jacobian and multiplier-weighted Hessian are one small function mapped over the N
  stages (about 7,700 SX instructions a stage, two thirds of the whole graph); the constant
  entries of the gap Jacobian (the ``-I`` on ``z_{k+1}``, the ``I`` on ``u_k`` and
  ``sigma_k``) are written once.
* **Learned fields.** The objective is linear in the spline coefficients
  (:class:`mpc.problem.FieldUse`); their part is evaluated with the 4 x 4 local support of the
  spline (:func:`mpc.field.field_derivatives_numpy`) instead of the graph's dense basis.
* **The rest** (every other cost term and the path rows) stays one SX function of the whole
  decision vector, built from the objective with the coefficients set to zero.

With ``jit`` the dynamics and the rest are compiled to C (:func:`mpc.solver.compile_functions`,
cached on disk; seconds, where the whole graph took minutes). A check at construction evaluates
the assembled objective and rows against the whole expressions at a random point: where the
field shortcut does not add up (a cost term reads a field without declaring its
:class:`mpc.problem.FieldUse`) the fields go back into the graph, with a warning; where the
rest does not, it is an error, never a wrong QP. The tests compare every output with CasADi's
derivatives of the whole graph.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError
from mpc.buffered import BufferedFunction
from mpc.field import field_derivatives_numpy, field_numpy
from mpc.prediction import NDIST, NU, NX
from mpc.problem import FieldUse, NlpProblem
from mpc.solver import compile_functions, compiler_available

__all__ = ["QpData", "StageWiseQpData"]

# Relative tolerance of the construction check (the parts sum in another order).
_CHECK_RTOL = 1e-9


@dataclass(frozen=True)
class QpData:
    """The QP data at one linearisation point (sizes: n variables, m rows, N + 1 stages).

    Attributes
    ----------
    hessian_blocks : ndarray, shape (N + 1, b, b)
        Hessian of the Lagrangian, stage block by stage block (symmetric; the terminal block
        padded with zeros beyond z_N).
    gradient : ndarray, shape (n,)
        Objective gradient.
    g : ndarray, shape (m,)
        Constraint values.
    jacobian : ndarray
        Nonzeros of the constraint Jacobian in the order of :attr:`StageWiseQpData.a_sparsity`.
    f : float
        Objective.
    """

    hessian_blocks: np.ndarray
    gradient: np.ndarray
    g: np.ndarray
    jacobian: np.ndarray
    f: float


class StageWiseQpData:
    """Evaluate the QP data of a stage-wise OCP by parts (see the module docstring).

    Parameters
    ----------
    problem : NlpProblem
        Built on :class:`mpc.transcription.StageWise`, with its ``dynamics``.
    jit : bool
        Compile the dynamics and the rest to C.
    jit_flags : tuple of str
        Compiler flags (:data:`mpc.config.JIT_FLAGS`).

    Raises
    ------
    ConfigurationError
        The problem is not stage-wise, has no dynamics, couples two stages in its Hessian, or
        its parts do not add up to its expressions even with the fields in the graph.
    """

    def __init__(
        self, problem: NlpProblem, jit: bool = False, jit_flags: tuple[str, ...] = ("-O1",)
    ) -> None:
        lay = problem.layout
        if problem.dynamics is None or not hasattr(lay, "z_index"):
            raise ConfigurationError("the RTI's QP data need a stage-wise OCP with its dynamics")
        self.problem = problem
        self._n, self._m = lay.horizon, lay.block
        self._index_rows_and_stages()
        self._build(problem.fields, jit, jit_flags)
        if self._parts_add_up():
            return
        if problem.fields:
            # A term reads a field outside its FieldUse (a map-based term of a user's that
            # declares none, say): differentiate the fields in the graph, as before.
            warnings.warn(
                "the real-time QP data's field shortcut does not match this problem's "
                "objective (a cost term reads a learned field without declaring it in "
                "field_uses, mpc.problem.FieldUse): the fields are differentiated in the "
                "expression graph instead, which is slower",
                RuntimeWarning,
                stacklevel=2,
            )
            self._build((), jit, jit_flags)
            if self._parts_add_up():
                return
        raise ConfigurationError(
            "the stage-wise OCP's parts (dynamics, learned fields, the rest) do not add up to "
            "its objective and rows: its gaps are not the stage-wise transcription's"
        )

    def _index_rows_and_stages(self) -> None:
        """Row and variable indices of the stages: path rows, gap rows, x_k, u_k, sigma_k,
        z_{k+1} and the parameters the parts read."""
        problem, lay, n = self.problem, self.problem.layout, self._n
        gap_start, path = [-1] * n, []
        for kind, stages in problem.g_blocks:
            for k, start, stop in stages:
                if kind == "defect":
                    if stop - start != lay.nz:
                        raise ConfigurationError(f"gap rows of stage {k} are not z_{k + 1}")
                    gap_start[k] = start
                else:
                    path.extend(range(start, stop))
        self._path = np.asarray(sorted(path), dtype=np.intp)
        self._gap_rows = np.asarray(gap_start)[:, None] + np.arange(lay.nz)  # (N, nz)
        self._x = np.stack([lay.x_index(k) for k in range(n + 1)])  # (N + 1, 6)
        self._u = np.stack([lay.u_index(k) for k in range(n)])  # (N, 3)
        self._sigma = np.stack([lay.sigma_index(k) for k in range(n)]).reshape(n, lay.n_slack)
        self._z_next = np.stack([lay.z_index(k + 1) for k in range(n)])  # (N, nz)
        self._d = problem.params.slices["disturbance"]
        self._weights = problem.params.slices["weights"]

    def _build(self, fields: tuple[FieldUse, ...], jit: bool, jit_flags: tuple[str, ...]) -> None:
        """The parts' functions with the field uses ``fields`` taken out of the graph."""
        slices = self.problem.params.slices
        grids = list(dict.fromkeys(use.grid for use in fields))
        self._fields = [
            _FieldGroup.of([u for u in fields if u.grid == grid], slices) for grid in grids
        ]
        rest, rest_check = self._rest_functions()
        dyn, dyn_value = self._dynamics_functions()
        self._hessian_map = self._hessian_layout(rest.sparsity_out(0))
        n_path = len(self._path)
        self._rows_map = _scatter(
            len(self.problem.lbg),
            np.concatenate([self._path, self._gap_rows.ravel()]),
            np.arange(n_path + self._gap_rows.size),
            n_path + self._gap_rows.size,
        )
        self._a_gather, self.a_sparsity = self._jacobian_layout(rest.sparsity_out(3))
        evaluate, check = self._fused(rest, rest_check, dyn.map(self._n), dyn_value.map(self._n))
        if jit and not compiler_available():
            # The shipped real-time variants compile; without a compiler they still run,
            # about 1.3 times slower a step (docs/mpc.md), and say so once.
            warnings.warn(
                "solver.jit: no C compiler found (set CC); the real-time QP data run uncompiled",
                RuntimeWarning,
                stacklevel=3,
            )
        elif jit:
            evaluate, check = compile_functions([evaluate, check], jit_flags, "rti")
        self._evaluate, self._check = BufferedFunction(evaluate), BufferedFunction(check)

    def _rest_functions(self) -> tuple[ca.Function, ca.Function]:
        """The objective with the taken-out fields' coefficients zero (it is linear in them)
        and the path rows: ``(w, p, lam_path) -> (tril Hessian, gradient, rows, Jacobian,
        objective)`` and ``(w, p) -> (rows, objective)``."""
        problem = self.problem
        w, p = problem.w, problem.p
        keep = np.ones(p.shape[0], dtype=bool)
        for group in self._fields:
            for coeffs in group.coeffs:
                keep[coeffs] = False
        p_rest = ca.vertcat(*[p[i] if keep[i] else ca.SX(0) for i in range(p.shape[0])])
        f_rest = ca.substitute(problem.f, p, p_rest)
        g_path = problem.g[self._path.tolist()]
        lam = ca.SX.sym("lam_path", len(self._path))
        hess = ca.tril(ca.hessian(f_rest + ca.dot(lam, g_path), w)[0])
        rest = ca.Function(
            "rti_rest", [w, p, lam],
            [hess, ca.gradient(f_rest, w), g_path, ca.jacobian(g_path, w), f_rest],
        )  # fmt: skip
        return rest, ca.Function("rti_rest_check", [w, p], [g_path, f_rest])

    def _dynamics_functions(self) -> tuple[ca.Function, ca.Function]:
        """One stage's dynamics: ``(x, u, d, lam_x) -> (F, dF/d[x, u], Hessian of lam_x^T F)``
        and ``(x, u, d) -> F``."""
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        d, lam_x = ca.SX.sym("d", NDIST), ca.SX.sym("lam_x", NX)
        xu = ca.vertcat(x, u)
        fx = self.problem.dynamics(x, u, d)
        dyn = ca.Function(
            "rti_dynamics", [x, u, d, lam_x],
            [fx, ca.densify(ca.jacobian(fx, xu)), ca.densify(ca.hessian(ca.dot(lam_x, fx), xu)[0])],
        )  # fmt: skip
        return dyn, ca.Function("rti_dynamics_value", [x, u, d], [fx])

    def _hessian_layout(self, rest_sparsity: ca.Sparsity) -> ca.DM:
        """The sparse map from ``[the rest's tril Hessian nonzeros, vec of the mapped
        dynamics Hessians (9, 9N)]`` to the (N + 1) stage blocks, flattened."""
        lay, n, m = self.problem.layout, self._n, self._m
        r, c = (np.asarray(v, dtype=np.intp) for v in rest_sparsity.get_triplet())
        if np.any(r // m != c // m):
            raise ConfigurationError(
                "the OCP's Hessian couples two stages: build it on mpc.transcription.StageWise"
            )
        xu_local = np.concatenate([lay.x_index(0), lay.u_index(0)])  # x_k, u_k in block k
        nxu = NX + NU
        k, i, j = np.meshgrid(np.arange(n), np.arange(nxu), np.arange(nxu), indexing="ij")
        dyn_target = k * m * m + xu_local[i] * m + xu_local[j]  # (k, i, j)
        dyn_source = (k * nxu + j) * nxu + i  # vec of the mapped (9, 9N) output
        block = (r // m) * m * m
        lower, upper = block + (r % m) * m + c % m, block + (c % m) * m + r % m
        off = r != c  # the diagonal once
        n_rest = len(r)
        return _scatter(
            (n + 1) * m * m,
            np.concatenate([lower, upper[off], dyn_target.ravel()]),
            np.concatenate([np.arange(n_rest), np.arange(n_rest)[off], n_rest + dyn_source.ravel()]),  # noqa: E501
            n_rest + n * nxu * nxu,
        )  # fmt: skip

    def _fused(self, rest, rest_check, dyn, dyn_value) -> tuple[ca.Function, ca.Function]:
        """The parts in two MX functions, ``(w, p, lam) -> (Hessian blocks flat, gradient,
        rows, Jacobian nonzeros, objective)`` and ``(w, p) -> (rows, objective)``, all but
        the fields' contributions."""
        lay, n = self.problem.layout, self._n
        w = ca.MX.sym("w", lay.size)
        p = ca.MX.sym("p", self.problem.params.size)
        lam = ca.MX.sym("lam", len(self.problem.lbg))

        def stages(index: np.ndarray, source: ca.MX = w) -> ca.MX:  # (N, k) -> (k, N)
            return ca.reshape(source[index.ravel().tolist()], index.shape[1], index.shape[0])

        xs, us, d = stages(self._x[:n]), stages(self._u), p[self._d.start : self._d.stop]

        def rows(g_path: ca.MX, f_next: ca.MX) -> ca.MX:
            carried = ca.vertcat(f_next, us, stages(self._sigma)) - stages(self._z_next)
            return ca.mtimes(self._rows_map, ca.vertcat(g_path, ca.vec(carried)))

        hess, grad, g_path, jac, f = rest(w, p, lam[self._path.tolist()])
        f_next, dfdxu, hess_dyn = dyn(xs, us, d, stages(self._gap_rows[:, :NX], lam))
        blocks = ca.densify(ca.mtimes(self._hessian_map, ca.vertcat(hess.nz[:], ca.vec(hess_dyn))))
        source = ca.vertcat(jac.nz[:], ca.vec(dfdxu), ca.DM([1.0, -1.0]))
        evaluate = ca.Function(
            "rti_qp_data", [w, p, lam],
            [blocks, grad, rows(g_path, f_next), source[self._a_gather.tolist()], f],
        )  # fmt: skip
        g_path, f = rest_check(w, p)
        check = ca.Function("rti_qp_check", [w, p], [rows(g_path, dyn_value(xs, us, d)), f])
        return evaluate, check

    # ------------------------------------------------------------------------ structure
    def _jacobian_layout(self, rest_sparsity: ca.Sparsity) -> tuple[np.ndarray, ca.Sparsity]:
        """The Jacobian's sparsity and, per nonzero, where its value comes from in the
        source vector ``[rest nonzeros, vec of the mapped dynamics Jacobians (6, 9N), 1,
        -1]``."""
        n = self._n
        rr, rc = (np.asarray(v, dtype=np.intp) for v in rest_sparsity.get_triplet())
        n_rest, n_dyn = len(rr), n * NX * (NX + NU)
        one, minus_one = n_rest + n_dyn, n_rest + n_dyn + 1
        rows, cols, src = [self._path[rr]], [rc], [np.arange(n_rest)]
        xu = np.concatenate([self._x[:n], self._u], axis=1)  # (N, 9) columns of dF
        gap = self._gap_rows
        rows.append(np.repeat(gap[:, :NX], NX + NU, axis=1).ravel())
        cols.append(np.tile(xu, (1, NX)).ravel())
        k, i, j = np.meshgrid(np.arange(n), np.arange(NX), np.arange(NX + NU), indexing="ij")
        src.append(n_rest + ((k * (NX + NU) + j) * NX + i).ravel())  # vec of (6, 9N)
        rows.append(gap.ravel())  # -z_{k+1}
        cols.append(self._z_next.ravel())
        src.append(np.full(gap.size, minus_one))
        carried = np.concatenate([self._u, self._sigma], axis=1)  # u_k, sigma_k into z_{k+1}
        rows.append(gap[:, NX:].ravel())
        cols.append(carried.ravel())
        src.append(np.full(carried.size, one))
        rows, cols, src = (np.concatenate(v) for v in (rows, cols, src))
        order = np.lexsort((rows, cols))  # column-major, as CasADi stores nonzeros
        shape = (len(self.problem.lbg), self.problem.layout.size)
        sparsity = ca.Sparsity.triplet(*shape, rows[order].tolist(), cols[order].tolist())
        if sparsity.nnz() != len(rows):
            raise ConfigurationError("the gap rows overlap the path rows' Jacobian")
        return src[order], sparsity

    def _parts_add_up(self) -> bool:
        """Whether the assembled objective and rows equal the whole expressions at a random
        point."""
        rng = np.random.default_rng(0)
        w = rng.uniform(-1.0, 1.0, self.problem.layout.size)
        p = rng.uniform(-1.0, 1.0, self.problem.params.size)
        whole = ca.Function("rti_whole", [self.problem.w, self.problem.p],
                            [self.problem.g, self.problem.f])  # fmt: skip
        g_ref, f_ref = (np.asarray(v).reshape(-1) for v in whole(w, p))
        g, f = self.check(w, p)
        scale = 1.0 + max(np.max(np.abs(g_ref), initial=0.0), abs(float(f_ref[0])))
        worst = max(np.max(np.abs(g - g_ref), initial=0.0), abs(f - float(f_ref[0])))
        return bool(worst <= _CHECK_RTOL * scale)

    # ------------------------------------------------------------------------ evaluation
    def _field_inputs(self, w: np.ndarray, p: np.ndarray):
        """Per group of fields on one grid: each point's factor ``a`` (P,) (its cost is ``a``
        times the field's value there), its stage (P,), its position in its field's frame
        (P, 2), its field (P,), the coefficient stack (F, n_y, n_x) and the grid."""
        weights = p[self._weights]
        for g in self._fields:
            a = -weights[g.weight] * g.factor
            stack = np.stack([p[sl].reshape(g.grid.n_y, g.grid.n_x, order="F") for sl in g.coeffs])
            centres = np.stack([p[sl] for sl in g.centres])
            pts = w[self._x[g.stages, :2]] - centres[g.which]
            yield a[g.which], g.stages, pts, g.which, stack, g.grid

    def evaluate(self, w: np.ndarray, p: np.ndarray, lam: np.ndarray) -> QpData:
        """The QP data at ``w`` (n,) with parameters ``p`` and row multipliers ``lam`` (m,)."""
        w = np.asarray(w, dtype=float)
        p = np.asarray(p, dtype=float)
        blocks, grad, g, jac, f = self._evaluate(w, p, lam)
        blocks = blocks.reshape(self._n + 1, self._m, self._m)
        f = float(f[0])
        for a, stages, pts, which, stack, grid in self._field_inputs(w, p):
            value, gradient, hessian = field_derivatives_numpy(
                pts[:, 0], pts[:, 1], stack, grid, which
            )
            f += float(a @ value)
            np.add.at(grad, self._x[stages, :2], a[:, None] * gradient)  # a stage may repeat
            hxy = a[:, None] * hessian
            np.add.at(blocks[:, :2, :2], stages, hxy[:, [0, 1, 1, 2]].reshape(-1, 2, 2))
        return QpData(blocks, grad, g, jac, f)

    def check(self, w: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, float]:
        """Constraint values (m,) and objective at ``w`` (the accepted iterate's check)."""
        w = np.asarray(w, dtype=float)
        p = np.asarray(p, dtype=float)
        g, f = self._check(w, p)
        f = float(f[0])
        for a, _, pts, which, stack, grid in self._field_inputs(w, p):
            f += float(a @ field_numpy(pts[:, 0], pts[:, 1], stack, grid, which))
        return g, f


@dataclass(frozen=True)
class _FieldGroup:
    """The field uses on one grid, evaluated together (index arrays per point)."""

    grid: Any
    coeffs: tuple[slice, ...]  # each field's coefficient parameter
    centres: tuple[slice, ...]  # and its centre
    weight: np.ndarray  # (F,) each use's entry in the weights parameter
    factor: np.ndarray  # (F,) dt or 1
    stages: np.ndarray  # (P,) the stage of each point
    which: np.ndarray  # (P,) its use

    @classmethod
    def of(cls, uses: list[FieldUse], slices: dict[str, slice]) -> _FieldGroup:
        return cls(
            grid=uses[0].grid,
            coeffs=tuple(slices[f"{u.kind}_coeffs"] for u in uses),
            centres=tuple(slices[f"{u.kind}_centre"] for u in uses),
            weight=np.array([u.weight for u in uses], dtype=np.intp),
            factor=np.array([u.factor for u in uses], dtype=float),
            stages=np.concatenate([np.asarray(u.stages, dtype=np.intp) for u in uses]),
            which=np.concatenate([np.full(len(u.stages), i) for i, u in enumerate(uses)]),
        )


def _scatter(n_target: int, target: np.ndarray, source: np.ndarray, n_source: int) -> ca.DM:
    """The constant sparse matrix (n_target, n_source) that adds ``v[source[t]]`` into entry
    ``target[t]`` of its product with ``v``."""
    sp = ca.Sparsity.triplet(n_target, n_source, target.tolist(), source.tolist())
    if sp.nnz() != len(target):
        raise ConfigurationError("two parts of the QP data write the same number twice")
    return ca.DM(sp, 1.0)
