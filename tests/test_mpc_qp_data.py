"""Tests of the real-time step's QP data by parts (mpc.qp_data) and of the buffered calls
(mpc.buffered): every output against CasADi's derivatives of the whole expression graph,
which is how the real-time step computed them before."""

from __future__ import annotations

import dataclasses
import os
import shutil
from typing import ClassVar

import casadi as ca
import numpy as np
import pytest

from asv.errors import ConfigurationError
from mpc.buffered import BufferedFunction
from mpc.constraints import CollisionAvoidance
from mpc.controller import make_controller
from mpc.costs import LearnedReward
from mpc.field import FieldGrid
from mpc.prediction import PredictionModel
from mpc.problem import BuildContext, build_nlp
from mpc.qp_data import StageWiseQpData
from mpc.registry import VARIANTS
from mpc.transcription import StageWise

RNG = np.random.default_rng(5)


def whole_graph(problem):
    """The QP data as one SX function of the whole horizon (the reference)."""
    w, p, f, g = problem.w, problem.p, problem.f, problem.g
    lam = ca.SX.sym("lam", g.shape[0])
    hess, _ = ca.hessian(f + ca.dot(lam, g), w)
    return ca.Function("whole", [w, p, lam], [hess, ca.gradient(f, w), g, ca.jacobian(g, w), f])


def assert_same_data(problem, data: StageWiseQpData, points: int = 3) -> None:
    ref = whole_graph(problem)
    lay, m = problem.layout, problem.layout.block
    for _ in range(points):
        w = RNG.uniform(-2.0, 2.0, lay.size)
        p = RNG.uniform(-1.0, 1.0, problem.params.size)
        lam = RNG.normal(size=len(problem.lbg))
        hess, grad, g, jac, f = (np.asarray(ca.DM(v)) for v in ref(w, p, lam))
        got = data.evaluate(w, p, lam)
        blocks = np.zeros_like(hess)
        for k in range(lay.horizon + 1):
            a, b = k * m, min(lay.size, (k + 1) * m)
            blocks[a:b, a:b] = got.hessian_blocks[k][: b - a, : b - a]
        scale = 1.0 + np.abs(hess).max()
        np.testing.assert_allclose(blocks, hess, atol=1e-12 * scale)
        # Nothing beyond z_N in the padded terminal block.
        assert not np.any(got.hessian_blocks[-1][lay.size - lay.horizon * m :, :])
        np.testing.assert_allclose(
            got.gradient, grad.ravel(), atol=1e-12 * (1 + np.abs(grad).max())
        )
        np.testing.assert_allclose(got.g, g.ravel(), atol=1e-12 * (1 + np.abs(g).max()))
        jac_got = np.asarray(ca.DM(data.a_sparsity, got.jacobian))
        np.testing.assert_allclose(jac_got, jac, atol=1e-12 * (1 + np.abs(jac).max()))
        assert got.f == pytest.approx(f.item(), rel=1e-12, abs=1e-12)
        g_check, f_check = data.check(w, p)
        np.testing.assert_array_equal(g_check, got.g)
        assert f_check == pytest.approx(got.f, rel=1e-12, abs=1e-12)


@pytest.fixture(scope="module")
def learned_rt():
    return make_controller("mpc-learned-rt", model="default")


def test_the_parts_of_the_learned_real_time_problem_are_the_whole_graphs_derivatives(learned_rt):
    """mpc-learned-rt's OCP (two learned fields, hard collision rows): Hessian blocks,
    gradient, rows, Jacobian, objective and the check equal the whole graph's, at points
    inside and outside the fields' windows, call after call."""
    problem = learned_rt.strategy.rti.problem
    assert {u.kind for u in problem.fields} == {"reward", "value"}
    assert_same_data(problem, StageWiseQpData(problem))


def small_context(**changes) -> BuildContext:
    base = BuildContext(
        horizon=4, dt=0.2, tau_max=(2.0, 1.5, 1.5), disc_offsets=(-0.3, 0.3), disc_radius=0.3,
        n_boxes=2, reward_grid=FieldGrid(), value_grid=FieldGrid(),
    )  # fmt: skip
    return dataclasses.replace(base, **changes)


def learned_terms() -> dict:
    spec = VARIANTS["mpc-learned"]
    return {t.key: t.build() for t in spec.terms if t.name != "cost_to_go"}


def test_soft_rows_and_their_slacks_are_carried_through_the_gaps():
    """With soft collision rows the stage state carries the slack (z_k = [x, tau, s]); the
    gap rows' constant entries (sigma_k into s_{k+1}) and the slack penalty are the whole
    graph's too."""
    ctx = small_context()
    problem = build_nlp(
        PredictionModel(dt=ctx.dt), ctx, learned_terms(), [CollisionAvoidance("soft")], StageWise()
    )
    assert problem.layout.n_slack == 1
    assert_same_data(problem, StageWiseQpData(problem))


@pytest.mark.skipif(shutil.which(os.environ.get("CC", "gcc")) is None, reason="no C compiler")
def test_compiled_parts_equal_the_virtual_machines(tmp_path, monkeypatch):
    monkeypatch.setenv("ASV_DOCKING_CACHE", str(tmp_path))
    ctx = small_context()
    problem = build_nlp(
        PredictionModel(dt=ctx.dt), ctx, learned_terms(), [CollisionAvoidance("soft")], StageWise()
    )
    plain = StageWiseQpData(problem)
    compiled = StageWiseQpData(problem, jit=True, jit_flags=("-O0",))
    assert list(tmp_path.glob("rti_*.so")), "nothing was compiled"
    w = RNG.uniform(-2.0, 2.0, problem.layout.size)
    p = RNG.uniform(-1.0, 1.0, problem.params.size)
    lam = RNG.normal(size=len(problem.lbg))
    a, b = plain.evaluate(w, p, lam), compiled.evaluate(w, p, lam)
    for name in ("hessian_blocks", "gradient", "g", "jacobian"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-13, atol=1e-13)
    assert b.f == pytest.approx(a.f, rel=1e-13)


@dataclasses.dataclass(frozen=True)
class SquaredReward(LearnedReward):
    """Reads the reward coefficients nonlinearly: its field part is not FieldUse's."""

    name: ClassVar[str] = "squared_reward"

    def stage(self, s):
        return super().stage(s) ** 2


def test_a_term_that_reads_the_field_outside_field_use_puts_the_fields_back_in_the_graph():
    """A user's map-based term that declares no FieldUse (or a wrong one) makes the shortcut
    wrong: the data then differentiate the fields in the graph, say so, and stay exact."""
    ctx = small_context()
    terms = {**learned_terms(), "learned_reward": SquaredReward()}
    problem = build_nlp(PredictionModel(dt=ctx.dt), ctx, terms, [], StageWise())
    with pytest.warns(RuntimeWarning, match="field_uses"):
        data = StageWiseQpData(problem)
    assert data._fields == []
    assert_same_data(problem, data, points=1)


def test_a_wrong_field_factor_is_caught_by_the_construction_check():
    """The shortcut's guard bites: the reward field's factor flipped in sign (as a wrong
    FieldUse would be) no longer matches the whole graph, and the fields go back in it."""
    ctx = small_context()
    problem = build_nlp(PredictionModel(dt=ctx.dt), ctx, learned_terms(), [], StageWise())
    assert StageWiseQpData(problem)._fields  # as declared: the shortcut is taken
    flipped = dataclasses.replace(
        problem,
        fields=tuple(dataclasses.replace(u, factor=-u.factor) for u in problem.fields),
    )
    with pytest.warns(RuntimeWarning, match="field_uses"):
        data = StageWiseQpData(flipped)
    assert_same_data(flipped, data, points=1)


def test_gaps_that_are_not_the_stage_wise_transcriptions_are_refused():
    ctx = small_context()
    problem = build_nlp(PredictionModel(dt=ctx.dt), ctx, learned_terms(), [], StageWise())
    x, u, d = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("d", 5)
    other = ca.Function("F", [x, u, d], [x + 0.1 * ca.vertcat(u, u)])  # not the model's F
    with pytest.raises(ConfigurationError, match="gaps"), pytest.warns(RuntimeWarning):
        StageWiseQpData(dataclasses.replace(problem, dynamics=other))


def test_a_multiple_shooting_problem_is_refused():
    ctx = small_context()
    problem = build_nlp(PredictionModel(dt=ctx.dt), ctx, learned_terms(), [])
    with pytest.raises(ConfigurationError, match="stage-wise"):
        StageWiseQpData(problem)


def test_a_buffered_call_checks_its_argument_sizes_and_reports_its_stats():
    """(That repeated solves through buffers equal CasADi's own calls is guarded by
    tests/test_mpc_rti.py::test_converged_rti_iterates_equal_ipopts_solution: a reused
    buffer kept HPIPM's state and failed it.)"""
    x = ca.MX.sym("x", 2)
    twice = BufferedFunction(ca.Function("twice", [x], [2 * x, ca.sum1(x)]))
    first = twice(np.array([1.0, 2.0]))
    second = twice(np.array([3.0, 4.0]))
    np.testing.assert_array_equal(first[0], [2.0, 4.0])  # results are copies
    np.testing.assert_array_equal(second[0], [6.0, 8.0])
    assert second[1].tolist() == [7.0] and isinstance(twice.stats(), dict)
    with pytest.raises(ConfigurationError, match="needs 2 values"):
        twice(np.zeros(3))


def test_without_a_compiler_the_real_time_data_warn_and_run_uncompiled(monkeypatch):
    """mpc-learned-rt ships with solver.jit = true: on a machine without a C compiler it
    still runs (uncompiled), and says so; an IPOPT variant's jit stays an error
    (tests/test_mpc_controller.py)."""
    monkeypatch.setenv("CC", "no-such-compiler-here")
    ctx = small_context()
    problem = build_nlp(PredictionModel(dt=ctx.dt), ctx, learned_terms(), [], StageWise())
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        data = StageWiseQpData(problem, jit=True)
    assert_same_data(problem, data, points=1)
