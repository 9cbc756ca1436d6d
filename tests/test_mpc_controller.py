"""Tests of the NMPC controller: the lean soft value against irl.mdp, the fallback on forced
solver failures, weights as parameters, the registry, and closed-loop episodes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.sim import PlantConfig, run_episode
from asv.vessel import CYBERSHIP_II
from irl.features import GridSpec
from irl.mdp import soft_value_iteration
from irl.model import HandcraftedRewardModel
from mpc.constraints import ConstraintTerm
from mpc.controller import (
    FALLBACK_BRAKE,
    FALLBACK_NONE,
    FALLBACK_PLAN,
    STATUS_FAILED,
    STATUS_OK,
    VARIANTS,
    NmpcController,
    make_controller,
    soft_value_last,
)

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


@pytest.fixture(scope="module")
def scenario():
    return make_scenario(scenario_seed(0, "test", 3))


# ------------------------------------------------------------------------------ soft value


@pytest.mark.parametrize(("horizon", "discount"), [(0, 1.0), (1, 1.0), (60, 1.0), (25, 0.9)])
def test_soft_value_matches_irl_mdp(horizon, discount):
    rng = np.random.default_rng(horizon)
    reward = rng.normal(size=(40, 40)) * 1.5 - 2.0
    ref = soft_value_iteration(torch.tensor(reward)[None], horizon, discount)[0][0, horizon]
    got = soft_value_last(reward, horizon, discount)
    np.testing.assert_allclose(got, ref.numpy(), rtol=1e-11, atol=1e-10)


def test_soft_value_of_rectangular_map_and_extreme_rewards():
    rng = np.random.default_rng(1)
    reward = rng.normal(size=(7, 11))
    ref = soft_value_iteration(torch.tensor(reward)[None], 9)[0][0, 9].numpy()
    np.testing.assert_allclose(soft_value_last(reward, 9), ref, rtol=1e-12, atol=1e-12)
    # A wall of -1000 per move: the exact values there are far below the floor; ours stay
    # finite and the rest of the map is unaffected.
    harsh = np.zeros((20, 20))
    harsh[:, :5] = -1000.0
    v = soft_value_last(harsh, 30)
    assert np.all(np.isfinite(v))
    ref = soft_value_iteration(torch.tensor(harsh)[None], 30)[0][0, 30].numpy()
    np.testing.assert_allclose(v[:, 6:], ref[:, 6:], rtol=1e-12)


# ------------------------------------------------------------------------------- fallback


class Switchable(ConstraintTerm):
    """Test hook: makes the NLP infeasible (surge 5 m/s at x_1) or raises, on demand."""

    name = "switchable"

    def __init__(self) -> None:
        self.mode = "off"

    def variable_bounds(self, inputs, lbx, ubx):
        if self.mode == "infeasible":
            lbx[1, 3] = ubx[1, 3] = 5.0
        elif self.mode == "raise":
            raise RuntimeError("boom")


def small_spec(name="mpc-handcrafted", horizon=4):
    spec = VARIANTS[name]
    solver = dataclasses.replace(spec.mpc.solver, max_iter=15)
    return dataclasses.replace(
        spec, mpc=dataclasses.replace(spec.mpc, horizon=horizon, solver=solver)
    )


def test_forced_failures_fall_back_to_plan_then_brake(scenario):
    hook = Switchable()
    ctl = NmpcController(small_spec(horizon=4), extra_constraints=(hook,))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.1, -0.05, 0.02])

    hook.mode = "infeasible"  # no plan yet: brake against the velocity, saturated
    tau = ctl.act(0.0, state)
    diag = ctl.step_diagnostics()
    np.testing.assert_allclose(tau, np.clip([-2.0, 1.5, -0.2], -TAU_MAX, TAU_MAX))
    assert diag["status"] == STATUS_FAILED and diag["fallback"] == FALLBACK_BRAKE
    assert ctl.failures == 1 and diag["solver_failures"] == 1

    hook.mode = "off"
    ctl.act(0.1, state)
    assert ctl.step_diagnostics()["status"] == STATUS_OK
    assert ctl.step_diagnostics()["fallback"] == FALLBACK_NONE
    plan_us = ctl._plan.us.copy()  # noqa: SLF001 - the plan is what the fallback must replay

    # The plan has 4 steps of 0.2 s = 8 control periods of 0.1 s; each failure replays the
    # control of the plan for that instant, then the controller brakes.
    hook.mode = "infeasible"
    replayed = []
    for age in range(1, 9):
        tau = ctl.act(0.1 + 0.1 * age, state)
        diag = ctl.step_diagnostics()
        assert diag["status"] == STATUS_FAILED
        if age < 8:
            assert diag["fallback"] == FALLBACK_PLAN
            replayed.append(tau)
        else:
            assert diag["fallback"] == FALLBACK_BRAKE
    np.testing.assert_allclose(replayed, plan_us[[0, 1, 1, 2, 2, 3, 3]], atol=0)
    assert ctl.failures == 9

    hook.mode = "raise"  # an exception inside the step is a failure, not a crash
    tau = ctl.act(1.1, state)
    assert np.all(np.abs(tau) <= TAU_MAX) and ctl.failures == 10


def test_max_iter_zero_is_a_counted_failure(scenario):
    spec = small_spec()
    solver = dataclasses.replace(spec.mpc.solver, max_iter=0, accept_max_iter=False)
    ctl = make_controller(spec, mpc=dataclasses.replace(spec.mpc, solver=solver))
    episode = run_episode(scenario, ctl, PlantConfig(max_time=0.5))
    assert episode.outcome == "timeout"
    np.testing.assert_array_equal(episode.diagnostics["fallback"], FALLBACK_BRAKE)
    assert ctl.failures == len(episode.tau) == 5


# ------------------------------------------------------------------- weights and registry


def test_weights_are_parameters(scenario):
    ctl = make_controller(small_spec())
    solver = ctl.solver
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    tau_a = ctl.act(0.0, state)
    ctl.set_weight("effort", 50.0)
    ctl.reset(scenario)
    tau_b = ctl.act(0.0, state)
    assert ctl.solver is solver  # no rebuild
    assert np.linalg.norm(tau_b) < np.linalg.norm(tau_a)
    with pytest.raises(ConfigurationError, match="no cost term"):
        ctl.set_weight("learned_reward", 1.0)
    with pytest.raises(ConfigurationError):
        ctl.set_weight("effort", -1.0)


def test_registry_builds_every_variant_with_model_option():
    names = controllers.names()
    assert {"mpc-learned", "mpc-handcrafted"} <= set(names)
    # mpc-handcrafted needs no reward model: a model path is accepted and ignored.
    ctl = controllers.build("mpc-handcrafted", model="/nonexistent/model.pt")
    assert ctl.reward_model is None
    with pytest.raises(ConfigurationError, match="no such model checkpoint"):
        controllers.build("mpc-learned", model="/nonexistent/model.pt")
    with pytest.raises(ConfigurationError, match="unknown controller option"):
        controllers.build("mpc-handcrafted", horizon=10)
    with pytest.raises(ConfigurationError, match="no cost term"):
        make_controller("mpc-handcrafted", weights={"learned_reward": 1.0})


def test_learned_variant_runs_the_map_pipeline(scenario):
    model = HandcraftedRewardModel(GridSpec(), horizon=20)
    ctl = make_controller(small_spec("mpc-learned", horizon=6), model=model, record_maps_every=0.2)
    episode = run_episode(scenario, ctl, PlantConfig(max_time=0.6))
    diag = episode.diagnostics
    assert episode.outcome == "timeout" and ctl.failures == 0
    assert np.all(diag["network_ms"] > 0) and np.all(diag["value_ms"] > 0)
    assert np.all(np.abs(episode.tau_cmd) <= TAU_MAX)
    assert len(ctl.map_snapshots) == 3
    t0, maps = ctl.map_snapshots[0]
    assert t0 == 0.0 and maps.reward.shape == (40, 40) and maps.value.shape == (40, 40)
    np.testing.assert_allclose(maps.centre, scenario.spawn[:2], atol=1e-9)


# -------------------------------------------------------------------------- closed loop


@pytest.mark.slow
def test_handcrafted_docks_without_collision(scenario):
    ctl = controllers.build("mpc-handcrafted")
    episode = run_episode(scenario, ctl, PlantConfig(max_time=40.0))
    assert episode.outcome == "docked", episode.message
    assert ctl.failures == 0
    assert np.all(np.abs(episode.tau) <= TAU_MAX + 1e-12)
    assert np.all(np.abs(episode.tau_cmd) <= TAU_MAX + 1e-12)  # the plan itself respects them
    assert max(episode.diagnostics["slack_max_m"]) < 1e-3


def test_learned_horizon_stays_inside_the_map_window():
    """At the speed limit, the 4 s horizon's reach is inside the spline window of the maps."""
    for name in ("mpc-learned", "mpc-learned-map-only", "mpc-learned-no-value"):
        cfg = VARIANTS[name].mpc
        reach = cfg.horizon * cfg.dt * max(cfg.constraints.speed_limits[:3])
        half_window = 0.5 * (GridSpec().extent - GridSpec().resolution)  # outer cell centres
        assert reach < half_window, name


def test_jit_without_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-here")
    spec = small_spec()
    solver = dataclasses.replace(spec.mpc.solver, jit=True)
    with pytest.raises(ConfigurationError, match="C compiler"):
        make_controller(spec, mpc=dataclasses.replace(spec.mpc, solver=solver))
