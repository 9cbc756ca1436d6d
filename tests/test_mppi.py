"""Tests of MPPI as the NMPC's solver (mpc.mppi): it scores a trajectory exactly as the NLP does,
its slack and penalties follow from the rows, its rollouts are the prediction model's, it stays
within the thrust limits, it is reproducible, and its options are bounded."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.sim import PlantConfig, run_episode
from asv.vessel import CYBERSHIP_II
from mpc.config import SolverConfig, load_spec, spec_from_dict
from mpc.controller import VARIANTS, make_controller
from mpc.mppi import MppiSolver

pytest.importorskip("pytorch_mppi")

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


@pytest.fixture(scope="module")
def scenario():
    return make_scenario(scenario_seed(0, "test", 3))


@pytest.fixture(scope="module", params=["mpc-handcrafted-ipopt", "mpc-learned-ipopt"])
def solved(scenario, request):
    """An IPOPT NMPC after a few steps from the spawn (the hand-crafted one, and the learned
    one with the shipped model's fields): its NLP, the parameters and bounds of the last
    solve, and the solution IPOPT accepted there."""
    ctl = make_controller(request.param)
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    captured = {}
    solve = ctl.solver.solve

    def keep(w0, p, lbx, ubx, lam_x0, lam_g0, warm):
        result = solve(w0, p, lbx, ubx, lam_x0, lam_g0, warm)
        captured.update(p=p, lbx=lbx, ubx=ubx, result=result)
        return result

    ctl.solver.solve = keep
    for k in range(3):
        ctl.act(0.1 * k, state)
    slacks = tuple((c.name, c.n_slack(ctl.context)) for c in ctl.constraints)
    mppi = MppiSolver(ctl.nlp, ctl.model, SolverConfig(name="mppi"), slacks)
    return ctl, mppi, captured


def _trajectories(ctl, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs, us, _ = ctl.nlp.layout.unpack(w)
    return xs[0], xs[None, 1:], us[None]


def test_a_solution_the_nlp_accepts_scores_its_objective(solved):
    """The NLP's own objective at IPOPT's solution (a second evaluation, through CasADi's
    objective function) is MPPI's score of the same forces and states."""
    ctl, mppi, cap = solved
    result = cap["result"]
    assert not result.failed
    x0, xs, us = _trajectories(ctl, result.w)
    W, g = mppi.pack(x0, xs, us, cap["p"])
    objective = float(ca.Function("f", [ctl.nlp.w, ctl.nlp.p], [ctl.nlp.f])(result.w, cap["p"]))
    score = mppi.score(W, g, cap["p"], cap["lbx"], cap["ubx"])
    assert score.shape == (1,)
    assert score[0] == pytest.approx(objective, rel=1e-6, abs=1e-9)
    assert score[0] == pytest.approx(result.cost, rel=1e-6, abs=1e-9)


def test_the_rollout_of_the_solution_forces_is_the_solution(solved):
    """IPOPT's states satisfy the defects (to its tolerance), so rolling its forces out
    through the prediction model (what MPPI does) gives the same states."""
    ctl, _, cap = solved
    x0, xs, us = _trajectories(ctl, cap["result"].w)
    d = cap["p"][ctl.nlp.params.slices["disturbance"]]
    np.testing.assert_allclose(ctl.model.rollout(x0, us[0], d)[1:], xs[0], atol=1e-4)


def test_slack_is_the_least_that_satisfies_the_collision_rows(solved):
    """Each stage's slack is the largest shortfall of its collision rows (0 when none is
    short): those rows then hold with equality at the worst one. A trajectory pushed 3 m
    south, through the piers, needs slack, and it scores higher."""
    ctl, mppi, cap = solved
    p, lbx, ubx = cap["p"], cap["lbx"], cap["ubx"]
    x0, xs, us = _trajectories(ctl, cap["result"].w)
    lbg = mppi._lbg  # noqa: SLF001
    groups = mppi._slack_groups  # noqa: SLF001
    assert len(groups) == ctl.config.horizon  # one slack per stage 1..N
    shifted = xs.copy()
    shifted[0, :, 1] -= 3.0
    both = np.concatenate([xs, shifted])
    W, g = mppi.pack(x0, both, np.concatenate([us, us]), p)
    # Independent evaluations of the rows: with every slack zeroed, and at the packed slacks.
    g_fun = ca.Function("g", [ctl.nlp.w, ctl.nlp.p], [ctl.nlp.g])
    rows_kept = mppi._rows  # noqa: SLF001 - the rows MPPI keeps (no defects)
    W0 = W.copy()
    for _, s_index in groups:
        W0[s_index] = 0.0
    bare_all = np.column_stack([np.asarray(g_fun(W0[:, k], p)).ravel() for k in range(2)])
    at_slack = np.column_stack([np.asarray(g_fun(W[:, k], p)).ravel() for k in range(2)])
    np.testing.assert_allclose(g, at_slack[rows_kept], atol=1e-12)
    for rows, s_index in groups:
        slack = W[s_index]
        bare = bare_all[rows_kept][rows]  # the rows without their slack
        np.testing.assert_allclose(slack, np.maximum(0.0, (lbg[rows, None] - bare).max(axis=0)))
        assert np.all(g[rows] >= lbg[rows, None] - 1e-12)
    assert max(W[s, 1] for _, s in groups) > 0.1
    scores = mppi.score(W, g, p, lbx, ubx)
    assert scores[1] > scores[0] + 100.0


def test_a_broken_state_bound_costs_its_squared_violation(solved):
    """Speed limits are state bounds: a sample above one pays violation_weight times the
    square of the excess, on top of the objective."""
    ctl, mppi, cap = solved
    p, lbx, ubx = cap["p"], cap["lbx"], cap["ubx"]
    x0, xs, us = _trajectories(ctl, cap["result"].w)
    W, g = mppi.pack(x0, xs, us, p)
    base = mppi.score(W, g, p, lbx, ubx)[0]
    index = ctl.nlp.layout.x_index(5)[3]  # surge speed at stage 5
    assert np.isfinite(ubx[index])
    W2 = W.copy()
    W2[index, 0] = ubx[index] + 0.1
    f = ca.Function("f", [ctl.nlp.w, ctl.nlp.p], [ctl.nlp.f])
    expected = float(f(W2[:, 0], p)) + mppi.violation_weight * 0.1**2
    assert mppi.score(W2, g, p, lbx, ubx)[0] == pytest.approx(expected, rel=1e-9)
    assert mppi.score(W2, g, p, lbx, ubx)[0] > base


def _mppi_spec(name="mppi-handcrafted", **options):
    spec = VARIANTS[name]
    solver = replace(
        spec.mpc.solver, options=tuple({**dict(spec.mpc.solver.options), **options}.items())
    )
    return replace(spec, mpc=replace(spec.mpc, solver=solver))


def _forces(spec, scenario, steps=4):
    ctl = make_controller(spec)
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    out = []
    for k in range(steps):
        out.append(ctl.act(0.1 * k, state))
        state = state + np.r_[0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    return np.array(out), ctl


def test_forces_are_reproducible_and_the_seed_matters(scenario):
    few = {"mppi.samples": 32}
    first, ctl = _forces(_mppi_spec(**few), scenario)
    # another episode in between: the stream restarts at each episode's first solve
    _forces(_mppi_spec(**few), make_scenario(scenario_seed(0, "test", 0)), steps=2)
    again, _ = _forces(_mppi_spec(**few), scenario)
    np.testing.assert_array_equal(first, again)
    other, _ = _forces(_mppi_spec(**few, **{"mppi.seed": 7}), scenario)
    assert not np.array_equal(first, other)
    assert np.all(np.abs(first) <= TAU_MAX + 1e-12)
    diag = ctl.step_diagnostics()
    assert diag["status"] == 0 and diag["iterations"] == 1
    assert ctl.last_plan.shape == (ctl.config.horizon + 1, 6)


def test_plain_mppi_without_control_points_runs(scenario):
    forces, ctl = _forces(_mppi_spec(**{"mppi.support_points": 0, "mppi.samples": 16}), scenario)
    assert np.all(np.isfinite(forces)) and np.all(np.abs(forces) <= TAU_MAX + 1e-12)
    assert ctl.solver.last_sample_costs.shape == (16,)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("mppi.samples", 100000, "mppi.samples"),
        ("mppi.samples", 1, "mppi.samples"),
        ("mppi.lambda", 0.0, "mppi.lambda"),
        ("mppi.noise", 1.5, "mppi.noise"),
        ("mppi.iterations", 1000, "mppi.iterations"),
        ("mppi.support_points", "5", "mppi.support_points"),
        ("ipopt.tol", 1e-6, "not an allowed option for solver 'mppi'"),
    ],
)
def test_mppi_options_are_bounded_in_one_line(key, value, match):
    data = {
        "extends": "mppi-learned",
        "name": "x",
        "solver": {"name": "mppi", "options": {key: value}},
    }
    with pytest.raises(ConfigurationError, match=match) as info:
        spec_from_dict(data, "x.toml")
    assert "\n" not in str(info.value)


def test_more_control_points_than_stages_is_refused():
    spec = _mppi_spec(**{"mppi.support_points": 21})
    with pytest.raises(ConfigurationError, match="support_points"):
        make_controller(spec)


def test_the_variants_are_overlays_of_their_nmpc(tmp_path):
    for name in ("mppi-learned", "mppi-handcrafted"):
        spec, base = VARIANTS[name], VARIANTS[name.replace("mppi-", "mpc-") + "-ipopt"]
        assert spec.terms == base.terms and spec.reward_model == base.reward_model
        assert spec.mpc.constraints == base.mpc.constraints
        assert spec.mpc.solver.name == "mppi"
        assert name in controllers.names()
    path = tmp_path / "mine.toml"
    path.write_text('extends = "mppi-learned"\nname = "mine"\n[solver.options]\n"mppi.seed" = 3\n')
    assert dict(load_spec(path).mpc.solver.options)["mppi.seed"] == 3


@pytest.mark.slow
@pytest.mark.acceptance  # a closed-loop episode of 20 s: CI runs it (make test-acceptance)
def test_mppi_handcrafted_docks(scenario):
    """Test scenario 3 of the paper family (docks in about 25 s)."""
    controller = controllers.build("mppi-handcrafted")
    episode = run_episode(scenario, controller, PlantConfig(max_time=60.0))
    assert episode.outcome == "docked", episode.outcome
    assert np.all(np.abs(episode.tau) <= TAU_MAX + 1e-12)
