"""Tests of the real-time NMPC: the stage-wise transcription (mpc.transcription.StageWise)
against multiple shooting, the RTI step (mpc.rti) against IPOPT, the preparation/feedback
split of the real-time strategy (mpc.strategy.RealTimeIteration) and the low-rate fields
(mpc.map_schedule)."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil

import casadi as ca
import numpy as np
import pytest

from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.sim import run_episode
from asv.vessel import CYBERSHIP_II
from mpc.config import ConstraintConfig, MpcConfig, SolverConfig, TermSpec
from mpc.constraints import CollisionAvoidance, RateLimits, SpeedLimits, hull_discs
from mpc.controller import make_controller
from mpc.map_schedule import StagedFieldSource
from mpc.prediction import NU, NX, PredictionModel
from mpc.problem import BuildContext, StepInputs, build_nlp
from mpc.registry import VARIANTS
from mpc.rti import RtiSolver
from mpc.solver import NlpSolver
from mpc.strategy import RealTimeIteration
from mpc.transcription import StageWise, StageWiseLayout


def build_ocp(model, ctx, terms, constraints):
    """The stage-wise problem of these terms and constraints."""
    return build_nlp(model, ctx, terms, constraints, StageWise())


RNG = np.random.default_rng(11)
TAU_MAX = np.asarray(CYBERSHIP_II.tau_max, dtype=float)


def context(n_boxes: int = 2, horizon: int = 8) -> BuildContext:
    offsets, radius = hull_discs(CYBERSHIP_II.length, CYBERSHIP_II.beam, 3)
    return BuildContext(
        horizon=horizon,
        dt=0.2,
        tau_max=tuple(TAU_MAX),
        disc_offsets=offsets,
        disc_radius=radius,
        n_boxes=n_boxes,
    )


def handcrafted_terms() -> dict:
    """The handcrafted variant's terms (no maps: no torch, no model)."""
    return {t.key: t.build() for t in VARIANTS["mpc-handcrafted"].terms}


def parameters(nlp, ctx: BuildContext, tau_prev: np.ndarray) -> np.ndarray:
    n_planes = ctx.horizon * len(ctx.disc_offsets) * ctx.n_boxes
    planes = np.zeros((n_planes, 3))
    angle = RNG.uniform(0, 2 * math.pi, n_planes)
    planes[:, 0], planes[:, 1] = np.cos(angle), np.sin(angle)
    planes[:, 2] = RNG.uniform(-3, 3, n_planes)
    values = {
        "weights": RNG.uniform(0.2, 2.0, len(nlp.term_keys)),
        "target": np.array([3.0, -1.0, 0.4]),
        "tau_prev": tau_prev,
        # A current and a force bias: both transcriptions must predict with them.
        "disturbance": np.array([0.06, -0.04, 0.2, -0.1, 0.03]),
        "waypoint": np.array([2.0, -0.5]),
        "halfplanes": planes.reshape(-1),
    }
    return nlp.params.pack({k: v for k, v in values.items() if k in nlp.params.slices})


# ------------------------------------------------------------------ the transcription


def test_augmented_transcription_has_todays_cost_and_dynamics():
    """Same terms, constraints and inputs: build_ocp and build_nlp give the same objective,
    each term's cost, the same dynamics defects (sign flipped) and the same path rows; the
    OCP's previous-force gaps vanish on a consistent vector."""
    ctx = context()
    model = PredictionModel(CYBERSHIP_II, ctx.dt)
    terms = handcrafted_terms()
    cons = [CollisionAvoidance("hard"), SpeedLimits(), RateLimits((4.0, 3.0, 3.0))]
    nlp = build_nlp(model, ctx, terms, cons)
    ocp = build_ocp(model, ctx, terms, cons)
    assert ocp.params.slices == nlp.params.slices
    n = ctx.horizon
    f_nlp = ca.Function("f", [nlp.w, nlp.p], [nlp.f, nlp.g])
    f_ocp = ca.Function("f", [ocp.w, ocp.p], [ocp.f, ocp.g])
    for _ in range(5):
        xs = np.column_stack(
            [RNG.uniform(-2, 4, (n + 1, 2)), RNG.uniform(-3, 3, n + 1),
             RNG.uniform(-0.3, 0.3, (n + 1, 3))]
        )  # fmt: skip
        us = RNG.uniform(-1, 1, (n, NU)) * TAU_MAX
        tau_prev = RNG.uniform(-1, 1, NU) * TAU_MAX
        p = parameters(nlp, ctx, tau_prev)
        w_nlp = nlp.layout.pack(xs, us)
        w_ocp = ocp.layout.pack(xs, us, tau_prev=tau_prev)
        fa, ga = (np.asarray(v).reshape(-1) for v in f_nlp(w_nlp, p))
        fb, gb = (np.asarray(v).reshape(-1) for v in f_ocp(w_ocp, p))
        assert fb[0] == pytest.approx(fa[0], rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(
            np.asarray(ocp.term_costs(w_ocp, p)), np.asarray(nlp.term_costs(w_nlp, p)), 1e-12
        )
        rows_a = dict((kind, stages) for kind, stages in nlp.g_blocks)
        rows_b = dict((kind, stages) for kind, stages in ocp.g_blocks)
        for (k, a0, a1), (kb, b0, b1) in zip(rows_a["defect"], rows_b["defect"], strict=True):
            assert k == kb
            np.testing.assert_allclose(gb[b0 : b0 + NX], -ga[a0:a1], atol=1e-12)
            np.testing.assert_array_equal(gb[b0 + NX : b1], 0.0)  # previous-force gap
        for kind in ("collision", "rate_limits"):
            for (k, a0, a1), (kb, b0, b1) in zip(rows_a[kind], rows_b[kind], strict=True):
                assert k == kb
                np.testing.assert_allclose(gb[b0:b1], ga[a0:a1], atol=1e-12)


def test_stage_wise_layout_packs_shifts_and_carries_slacks():
    lay = StageWiseLayout(4)
    xs, us = RNG.normal(size=(5, NX)), RNG.normal(size=(4, NU))
    w = lay.pack(xs, us, tau_prev=np.array([1.0, 2.0, 3.0]))
    back_x, back_u, ss = lay.unpack(w)
    np.testing.assert_array_equal(back_x, xs)
    np.testing.assert_array_equal(back_u, us)
    assert ss.shape == (4, 0)
    np.testing.assert_array_equal(w[lay.tau_prev_index(0)], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(w[lay.tau_prev_index(3)], us[2])
    # One whole step: node k takes node k + 1, the last is held.
    shifted = lay.shift_matrix(1.0) @ w
    sx, su, _ = lay.unpack(shifted)
    np.testing.assert_array_equal(sx[:4], xs[1:])
    np.testing.assert_array_equal(sx[4], xs[4])
    np.testing.assert_array_equal(su[:3], us[1:])
    np.testing.assert_array_equal(shifted[lay.tau_prev_index(1)], us[1])
    # Slacks: s_k is part of z_k, chosen as sigma_{k-1} with the control of stage k - 1.
    soft = StageWiseLayout(4, n_slack=2)
    ss = RNG.normal(size=(4, 2))
    w = soft.pack(xs, us, ss)
    back_x, back_u, back_s = soft.unpack(w)
    np.testing.assert_array_equal(back_s, ss)
    np.testing.assert_array_equal(back_x, xs)
    assert soft.size == 11 + 4 * 16 and soft.nz == 11
    assert soft.fixed_zero_index().tolist() == [9, 10]  # s_0: nothing uses it
    assert soft.s_index(2).tolist() == (soft.z_index(2)[9:]).tolist()
    w[soft.sigma_index(1)] = ss[1]  # the gap z_2[s] = sigma_1 closed
    shifted = soft.shift_matrix(1.0) @ w
    np.testing.assert_array_equal(soft.unpack(shifted)[2][:3], ss[1:])
    np.testing.assert_array_equal(shifted[soft.sigma_index(0)], ss[1])
    # A soft constraint builds a stage-wise OCP: every row and cost of stage k sees only
    # stage k's variables (the RTI's Hessian check refuses anything else).
    ctx = context()
    model = PredictionModel(CYBERSHIP_II, ctx.dt)
    ocp = build_ocp(model, ctx, handcrafted_terms(), [CollisionAvoidance("soft")])
    assert ocp.layout.n_slack == 1
    RtiSolver(ocp, hessian_floor=1e-8, max_violation=1e-6)


# ------------------------------------------------------------------------ the RTI step


class LinearModel:
    """x+ = A x + B tau: a linear prediction model (only ``F`` is used by build_ocp; it takes
    the disturbance parameter and ignores it)."""

    def __init__(self) -> None:
        x, tau, d = ca.SX.sym("x", NX), ca.SX.sym("tau", NU), ca.SX.sym("d", 5)
        a = np.eye(NX) + 0.2 * np.diag(np.ones(3), 3) - 0.05 * np.diag([0, 0, 0, 1, 1, 1])
        b = np.zeros((NX, NU))
        b[3:, :] = 0.2 * np.diag([1 / 25.0, 1 / 33.0, 1 / 2.8])
        self.F = ca.Function("F", [x, tau, d], [ca.mtimes(a, x) + ca.mtimes(b, tau)])


def linear_quadratic_problem():
    """Linear dynamics, quadratic terms (effort, smoothness, terminal velocity), linear
    rate limits and speed bounds: the OCP is a convex QP, so one SQP step from any point
    is its exact solution."""
    ctx = context(horizon=10)
    terms = {
        "effort": TermSpec("effort", 1.0).build(),
        "smoothness": TermSpec("smoothness", 1.0).build(),
        "velocity": TermSpec(
            "velocity", 1.0, (("stage_cost", True), ("terminal_factor", 2.0))
        ).build(),
    }
    ocp = build_ocp(LinearModel(), ctx, terms, [RateLimits((3.0, 3.0, 3.0))])
    p = ocp.params.pack(
        {
            "weights": np.array([0.05, 0.5, 1.0]),
            "tau_prev": np.array([1.5, -1.0, 0.5]),
            "disturbance": np.zeros(5),
        }
    )
    lay = ocp.layout
    lbx, ubx = np.full(lay.size, -np.inf), np.full(lay.size, np.inf)
    x0 = np.array([0.0, 0.0, 0.3, 0.28, -0.1, 0.08])
    for k in range(lay.horizon):
        lbx[lay.u_index(k)], ubx[lay.u_index(k)] = -TAU_MAX, TAU_MAX
    for k in range(1, lay.horizon + 1):
        lbx[lay.x_index(k)[3]] = 0.25  # the cost wants u -> 0: this bound becomes active
    lbx[lay.x_index(0)] = ubx[lay.x_index(0)] = x0
    lbx[lay.tau_prev_index(0)] = ubx[lay.tau_prev_index(0)] = [1.5, -1.0, 0.5]
    return ocp, p, lbx, ubx


def ipopt(problem, tol: float = 1e-10) -> NlpSolver:
    return NlpSolver(problem, SolverConfig(tol=tol, warm_start=False, max_iter=200))


def test_one_rti_step_is_the_exact_solution_of_a_convex_qp_ocp():
    ocp, p, lbx, ubx = linear_quadratic_problem()
    zeros = np.zeros(ocp.layout.size)
    ref = ipopt(ocp).solve(zeros, p, lbx, ubx, zeros, np.zeros(len(ocp.lbg)), False)
    assert not ref.failed
    xs, _, _ = ocp.layout.unpack(ref.w)
    assert np.min(xs[1:, 3]) == pytest.approx(0.25, abs=1e-6)  # the bound is active
    rti = RtiSolver(ocp, hessian_floor=1e-12, max_violation=1e-6)
    w_bar = RNG.normal(size=ocp.layout.size)  # anywhere: the step is exact
    result = rti.feedback(rti.prepare(w_bar, np.zeros(len(ocp.lbg)), p), lbx, ubx)
    assert not result.failed, result.message
    np.testing.assert_allclose(result.w, ref.w, atol=1e-5)
    assert result.cost == pytest.approx(ref.cost, rel=1e-6, abs=1e-9)
    # The QP's multipliers are the NLP's (same sign convention as IPOPT's).
    np.testing.assert_allclose(result.lam_g, ref.lam_g, atol=1e-5)


@pytest.mark.skipif(shutil.which(os.environ.get("CC", "gcc")) is None, reason="no C compiler")
def test_the_compiled_rti_step_is_the_sx_one(tmp_path, monkeypatch):
    """jit: the QP data and check functions compiled to C give the same RTI step."""
    monkeypatch.setenv("ASV_DOCKING_CACHE", str(tmp_path))
    ocp, p, lbx, ubx = linear_quadratic_problem()
    w_bar = RNG.normal(size=ocp.layout.size)
    lam = RNG.normal(size=len(ocp.lbg))
    steps = []
    for jit in (False, True):
        rti = RtiSolver(ocp, hessian_floor=1e-12, max_violation=1e-6, jit=jit, jit_flags=("-O0",))
        prep = rti.prepare(w_bar, lam, p)
        steps.append((prep, rti.feedback(prep, lbx, ubx)))
    (sx_prep, sx), (c_prep, c) = steps
    assert list(tmp_path.glob("rti_*.so")), "nothing was compiled"
    np.testing.assert_array_equal(np.asarray(c_prep.h), np.asarray(sx_prep.h))
    np.testing.assert_array_equal(c_prep.grad, sx_prep.grad)
    np.testing.assert_array_equal(c_prep.lba, sx_prep.lba)
    assert not c.failed and c.cost == sx.cost
    np.testing.assert_array_equal(c.w, sx.w)


def rt_controller(collision: str = "hard", **mpc_changes):
    """mpc-handcrafted's terms on the RTI solver (no maps), hard collision by default."""
    spec = VARIANTS["mpc-handcrafted-ipopt"]  # as the RTI form is, uncompiled
    mpc = dataclasses.replace(
        spec.mpc,
        solver=dataclasses.replace(spec.mpc.solver, name="rti", feasibility_tol=1e-2),
        constraints=dataclasses.replace(spec.mpc.constraints, collision=collision, n_boxes=3),
        **mpc_changes,
    )
    ctl = make_controller(dataclasses.replace(spec, name="rt-handcrafted", mpc=mpc))
    assert isinstance(ctl.strategy, RealTimeIteration)  # an option, not another class
    return ctl


def warmed(ctl):
    """``ctl`` after a few closed-loop steps of test scenario 3: (ctl, scenario, state)."""
    scenario = make_scenario(scenario_seed(0, "test", 3))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    model = PredictionModel(CYBERSHIP_II, 0.1, 2)
    for k in range(5):
        tau = ctl.act(0.1 * k, state)
        state = model.step(state, tau)
    return ctl, scenario, state


@pytest.fixture(scope="module")
def warm_controller():
    """An RTI controller after a few closed-loop steps of test scenario 3."""
    return warmed(rt_controller())


def converge_at_state(ctl, scenario, state):
    """RTI steps repeated at ``state`` from the prepared QP against IPOPT's solution of the
    same OCP: (the last RTI result, IPOPT's, the prepared QP, the bounds)."""
    prep = ctl.strategy._prepared.qp
    x0 = state.copy()
    x0[2] += 2 * math.pi * round((prep.w_bar[ctl._x_idx[0, 2]] - x0[2]) / (2 * math.pi))
    lbx, ubx = ctl.bounds(StepInputs(t=0.5, state=x0, scenario=scenario))
    w, lam = prep.w_bar, prep.lam_g
    for _ in range(12):
        res = ctl.strategy.rti.feedback(ctl.strategy.rti.prepare(w, lam, prep.p), lbx, ubx)
        assert not res.failed, res.message
        w, lam = res.w, res.lam_g
    zeros = np.zeros(ctl.nlp.layout.size)
    ref = ipopt(ctl.nlp).solve(prep.w_bar, prep.p, lbx, ubx, zeros, np.zeros(lam.size), False)
    assert not ref.failed
    np.testing.assert_allclose(w, ref.w, atol=1e-4)  # QP tolerance 1e-6 on the residuals
    assert res.cost == pytest.approx(ref.cost, rel=1e-7, abs=1e-9)
    return res, ref, prep, (lbx, ubx)


def test_converged_rti_iterates_equal_ipopts_solution(warm_controller):
    """On the nonlinear OCP, RTI steps repeated at one state converge to IPOPT's optimum."""
    ctl, scenario, state = warm_controller
    _, ref, prep, (lbx, ubx) = converge_at_state(ctl, scenario, state)
    # A single step from the shifted plan is close already (what the controller applies).
    one = ctl.strategy.rti.feedback(prep, lbx, ubx)
    u0 = ctl.nlp.layout.u_index(0)
    assert np.max(np.abs(one.w[u0] - ref.w[u0]) / TAU_MAX) < 0.05


def test_converged_rti_iterates_with_soft_rows_equal_ipopts_solution():
    """Soft collision rows (a slack per stage, carried in the stage-wise state): RTI steps
    repeated at one state converge to IPOPT's optimum of the same problem."""
    ctl, scenario, state = warmed(rt_controller("soft"))
    assert ctl.nlp.layout.n_slack == 1
    converge_at_state(ctl, scenario, state)


def test_feedback_uses_the_prepared_qp_and_the_measured_state_only(warm_controller):
    """act() = feedback on the QP prepared at the end of the previous step (no
    re-linearisation), with the measured state, not the prediction, as x_0."""
    ctl, scenario, state = warm_controller
    prepared = ctl.strategy._prepared
    frozen = {k: np.array(v, copy=True) for k, v in vars(prepared.qp).items()
              if isinstance(v, np.ndarray)}  # fmt: skip
    measured = state + np.array([0.03, -0.02, 0.01, 0.01, 0.0, 0.0])  # not the prediction
    x0 = measured.copy()
    x0[2] += 2 * math.pi * round((prepared.qp.w_bar[ctl._x_idx[0, 2]] - x0[2]) / (2 * math.pi))
    lbx, ubx = ctl.bounds(StepInputs(t=0.5, state=x0, scenario=scenario))
    expected = ctl.strategy.rti.feedback(prepared.qp, lbx, ubx)
    for key, value in frozen.items():  # feedback changes nothing it was prepared with
        np.testing.assert_array_equal(getattr(prepared.qp, key), value)
    previous = ctl._tau_prev.copy()
    tau = ctl.act(0.5, measured)
    d = ctl.step_diagnostics()
    # The plan starts from the previous command (the smoothness term's tau_{-1}).
    np.testing.assert_allclose(ctl._plan.w[ctl._tau_prev_idx], previous, atol=1e-9)
    assert d["rti"] == 1.0 and d["prep_ms"] > 0 and d["feedback_ms"] > 0
    u0 = ctl.nlp.layout.u_index(0)
    np.testing.assert_allclose(tau, np.clip(expected.w[u0], -TAU_MAX, TAU_MAX), atol=1e-12)
    np.testing.assert_allclose(ctl.last_plan[0], x0, atol=1e-9)
    # The next step is prepared from the new plan: shifted, first force the command.
    assert ctl.strategy._prepared is not prepared
    np.testing.assert_array_equal(ctl.strategy._prepared.qp.w_bar[ctl._tau_prev_idx], tau)


def test_reference_log_compares_rti_steps_with_ipopt_on_the_same_states():
    ctl = rt_controller()
    ctl.strategy.reference_every = 2
    scenario = make_scenario(scenario_seed(0, "test", 3))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    model = PredictionModel(CYBERSHIP_II, 0.1, 2)
    for k in range(9):
        state = model.step(state, ctl.act(0.1 * k, state))
    log = ctl.strategy.reference_log
    assert len(log) == 4  # RTI steps 0, 2, 4, 6 of the 8 after the first (IPOPT) step
    for entry in log:
        # One RTI step is close to IPOPT's solution (to tol 1e-4) of the same problem; it may
        # cost a little less, being a little infeasible.
        gap = abs(entry["rti_cost"] - entry["ipopt_cost"])
        assert gap < 1e-2 * max(1.0, abs(entry["ipopt_cost"]))
        assert entry["u0_diff"] < 0.05


def test_a_failed_rti_step_falls_back_to_ipopt():
    ctl = rt_controller()
    scenario = make_scenario(scenario_seed(0, "test", 3))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    ctl.act(0.0, state)
    ctl.strategy.rti.max_violation = -1.0  # every RTI iterate now counts as infeasible
    tau = ctl.act(0.1, state)
    d = ctl.step_diagnostics()
    assert d["rti"] == 0.0 and d["ipopt_fallbacks"] == 1.0 and d["fallback"] == 0.0
    assert "RTI step" in ctl.last_failure
    assert np.all(np.abs(tau) <= TAU_MAX)


def test_rti_configuration_is_checked():
    # Soft rows have their slacks in the stage-wise OCP; fatrop's structure still has none.
    MpcConfig(solver=SolverConfig(name="rti"), constraints=ConstraintConfig("soft"))
    with pytest.raises(ConfigurationError, match="collision"):
        MpcConfig(solver=SolverConfig(name="fatrop"), constraints=ConstraintConfig("soft"))
    with pytest.raises(ConfigurationError, match="map_every"):
        MpcConfig(map_every=4)
    with pytest.raises(ConfigurationError, match="qp_solver"):
        SolverConfig(name="rti", qp_solver="quadprog")
    # The default NMPCs are the real-time forms; their IPOPT references keep every step's
    # maps and IPOPT; mpc-learned-rt is mpc-learned under its former name.
    for name in ("mpc-learned", "mpc-handcrafted"):
        rt, ref = VARIANTS[name], VARIANTS[f"{name}-ipopt"]
        assert rt.mpc.solver.name == "rti" and rt.mpc.solver.jit
        assert ref.mpc.solver.name == "ipopt" and ref.mpc.map_every is None
        assert rt.terms == ref.terms and rt.mpc.observer == ref.mpc.observer
    assert VARIANTS["mpc-learned"].mpc.map_every == 3
    rt = VARIANTS["mpc-learned-rt"]
    assert dataclasses.replace(rt, name="mpc-learned", description="") == dataclasses.replace(
        VARIANTS["mpc-learned"], description=""
    )


# ------------------------------------------------------------------- low-rate fields


class CountingSource:
    """A field source whose maps record the state they were drawn around."""

    reward_grid = value_grid = None

    def __init__(self) -> None:
        self.parts: list[str] = []

    def stages(self, scenario, state, history, value, traffic=None):
        from mpc.reward_field import FieldMaps  # noqa: PLC0415

        for part in ("features", "network", "value"):
            self.parts.append(part)
            yield part
        self.parts.append("fit")
        xy = (float(state[0]), float(state[1]))
        zeros = np.zeros(1)
        return FieldMaps(
            reward=zeros, value=None, x_centres=zeros, y_centres=zeros, centre=xy,
            reward_coeffs=np.array(xy), value_coeffs=None,
            seconds={"features": 1.0, "network": 1.0, "value": 1.0, "fit": 1.0},
        )  # fmt: skip

    def compute(self, scenario, state, history, value, traffic=None):
        gen = self.stages(scenario, state, history, value)
        while True:
            try:
                next(gen)
            except StopIteration as done:
                return done.value


@pytest.mark.parametrize("every", [1, 2, 3, 4, 6])
def test_staged_fields_refresh_every_k_steps_a_few_parts_at_a_time(every):
    """The first call draws the whole pipeline; then a refresh starts at every call i with
    i % every == 0, from that call's state, doing ceil(4 / every) parts per call, so it is
    done (and its fields used) within its period; meanwhile the last fields stay in use."""
    src = CountingSource()
    staged = StagedFieldSource(src, every, follow=False)
    per_call = math.ceil(4 / every)
    lag = math.ceil(4 / per_call) - 1  # calls after the start until the fields are ready
    done = 0
    for i in range(30):
        state = np.array([float(i), 0.0, 0, 0, 0, 0])
        maps = staged.compute(None, state, None, True)
        started = [j for j in range(every, i + 1, every) if j + lag <= i]
        assert maps.centre[0] == (started[-1] if started else 0.0), i
        parts = len(src.parts) - done
        done = len(src.parts)
        assert parts == (4 if i == 0 else (per_call if i % every <= lag and i >= every else 0))
    assert staged.refreshes == 1 + len([j for j in range(every, 30, every) if j + lag < 30])


def test_staged_fields_follow_the_vessel():
    """With ``follow``, fields drawn earlier are moved by the vessel's displacement since."""
    staged = StagedFieldSource(CountingSource(), 10, follow=True)
    staged.compute(None, np.array([1.0, 2.0, 0, 0, 0, 0]), None, True)
    maps = staged.compute(None, np.array([1.3, 1.8, 0, 0, 0, 0]), None, True)
    assert maps.centre == pytest.approx((1.3, 1.8))
    np.testing.assert_allclose(maps.reward_coeffs, [1.0, 2.0])  # the same field, moved
    assert sum(maps.seconds.values()) == 0.0  # no map work in this call


# ------------------------------------------------------------------------ closed loop


@pytest.mark.slow
def test_mpc_learned_rt_docks_a_test_scenario_in_real_time_iterations():
    ctl = make_controller("mpc-learned-rt")
    ep = run_episode(make_scenario(scenario_seed(0, "test", 3)), ctl)
    assert ep.outcome == "docked" and ep.duration < 25.0
    d = ep.diagnostics
    assert np.mean(d["rti"]) > 0.95  # nearly every step is one RTI step
    assert d["solver_failures"][-1] == 0
    assert np.all(np.abs(ep.tau_cmd) <= TAU_MAX * (1 + 1e-9))
