"""Tests of the PPO baselines (irl.ppo): the policy input against geometry, a short training
that runs for both rewards, checkpoints that round-trip and refuse what is not theirs, and the
registered controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from asv.vessel import CYBERSHIP_II

pytest.importorskip("stable_baselines3")

from irl.ppo import PpoConfig, PpoController, egocentric, load_ppo, save_ppo, train_ppo  # noqa: E402

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


def test_the_input_is_the_target_seen_from_the_vessel():
    # Facing north (psi = pi/2) with the target 5 m north and 2.5 m east of the vessel:
    # 1 ahead (5 m per 5 m) and -0.5 on the body y axis (port positive; east is starboard).
    obs = np.array([1.0, 2.0, math.pi / 2, 0.3, -0.1, 0.05, 3.5, 7.0, 0.0])
    out = egocentric(obs)
    np.testing.assert_allclose(out[:2], [1.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(
        out[2:4], [math.sin(-math.pi / 2), math.cos(-math.pi / 2)], atol=1e-6
    )
    np.testing.assert_allclose(out[4:], [0.3, -0.1, 0.05], rtol=1e-6)
    assert np.all(np.isfinite(egocentric(np.full(9, np.nan))))
    assert np.all(np.isfinite(egocentric(np.array([0, 0, np.inf, 0, 0, 0, 1, 1, 0]))))


@pytest.mark.parametrize("reward", ["shaped", "learned"])
def test_a_short_training_runs_and_round_trips(tmp_path, reward):
    config = PpoConfig(reward=reward, timesteps=64, n_envs=2, n_steps=32, max_time=2.0)
    model, record = train_ppo(config)
    assert record["timesteps"] >= 64
    path = save_ppo(model.policy, tmp_path / "p.pt", config, record)
    policy, saved_reward = load_ppo(path)
    assert saved_reward == reward
    obs = egocentric(np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 4.0, -3.0, 1.0]))
    a, _ = model.policy.predict(obs, deterministic=True)
    b, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b)


def test_foreign_and_hostile_checkpoints_are_one_line(tmp_path):
    path = tmp_path / "bad.pt"
    path.write_bytes(b"zip? no")
    with pytest.raises(ConfigurationError, match="not a ppo checkpoint"):
        load_ppo(path)
    torch.save({"version": 1, "hidden": [10**6, 64], "state": {}}, tmp_path / "wide.pt")
    with pytest.raises(ConfigurationError, match="hidden"):
        load_ppo(tmp_path / "wide.pt")
    torch.save({"version": 1, "hidden": [64, 64], "state": {"x": torch.zeros(3)}}, path)
    with pytest.raises(ConfigurationError, match="not those of a ppo network"):
        load_ppo(path)


@pytest.mark.parametrize("name", ["ppo-shaped", "ppo-learned"])
def test_the_shipped_policies_act_within_the_thrust_limits(name):
    scenario = make_scenario(scenario_seed(0, "test", 3))
    ctl = controllers.build(name)
    assert isinstance(ctl, PpoController)
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    for k in range(3):
        tau = ctl.act(0.1 * k, state)
        assert tau.shape == (3,) and np.all(np.abs(tau) <= TAU_MAX + 1e-12)
    assert np.all(np.isfinite(ctl.act(0.3, np.full(6, np.nan))))


@pytest.mark.parametrize(
    "changes",
    [{"reward": "sparse"}, {"timesteps": 0}, {"n_envs": 1000}, {"hidden": (4, 4)}, {"max_time": 0}],
)
def test_training_settings_are_checked(changes):
    with pytest.raises(ConfigurationError):
        PpoConfig(**changes)


@pytest.mark.parametrize(
    "argv",
    [
        ["--out", "x.pt", "--timesteps", "0"],
        ["--out", "x.pt", "--n-envs", "100000"],
        ["--out", "/proc/none/x.pt"],
    ],
)
def test_the_training_command_refuses_in_one_line_before_training(argv, capsys):
    from irl.ppo import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m irl.ppo: error:") and err.count("\n") == 1
