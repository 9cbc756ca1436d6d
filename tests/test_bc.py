"""Tests of the behaviour-cloning baseline (irl.bc): its inputs against the feature maps they
pool, a fit that learns, checkpoints that round-trip and refuse what is not theirs, and the
registered controller."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asv import controllers
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.features import GridSpec, feature_maps
from asv.harbour import make_scenario
from asv.vessel import CYBERSHIP_II
from irl.bc import (
    BcController,
    BcNetwork,
    BcTrainConfig,
    load_policy,
    policy_inputs,
    save_policy,
    train_policy,
)

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


@pytest.fixture(scope="module")
def scenario():
    return make_scenario(scenario_seed(0, "test", 3))


def test_inputs_pool_the_feature_maps_and_measure_the_target(scenario):
    state = np.array([6.0, 1.0, 0.3, 0.2, -0.05, 0.01])
    maps, vector = policy_inputs(scenario, state[None])
    assert maps.shape == (1, 3, 20, 20) and vector.shape == (1, 9)
    full = feature_maps(scenario, state, None, GridSpec())
    # cell (i, j) of the pooled map is the mean of the 2 x 2 block it covers
    for channel, source in enumerate((0, 1, 2)):
        block = full[source, 4:6, 10:12]
        assert maps[0, channel, 2, 5] == pytest.approx(block.mean(), abs=1e-6)
    tx, ty, tpsi = scenario.target
    expected = [tx - 6.0, ty - 1.0, np.cos(0.3), np.sin(0.3), np.sin(tpsi - 0.3)]
    np.testing.assert_allclose(vector[0, :5], expected, rtol=1e-6)
    np.testing.assert_allclose(vector[0, 6:], state[3:], rtol=1e-6)


class _Demo:
    """A straight run east at 0.2 m/s pushed by a force that grows with y (a function of the
    state the policy sees), in the scenario's waterway."""

    def __init__(self, scenario, y0: float) -> None:
        n = 40
        x = np.linspace(3.0, 7.0, n + 1)
        self.eta = np.stack([x, np.full(n + 1, y0), np.zeros(n + 1)], axis=1)
        self.nu = np.tile([0.2, 0.0, 0.0], (n + 1, 1))
        self.tau = np.tile([2.0 * np.tanh(y0), 0.5 * y0 / 3, 0.0], (n, 1))
        self.tau_cmd = self.tau
        self.scenario = scenario
        self.outcome = "docked"


def test_the_fit_learns_what_the_state_predicts(scenario):
    train = [_Demo(scenario, y) for y in (-2.0, -1.0, 0.0, 1.0, 2.0)]
    val = [_Demo(scenario, y) for y in (-1.5, 0.5)]
    cfg = BcTrainConfig(epochs=60, lr=3e-3, weight_decay=0.0, batch=32, stride=2)
    net, record = train_policy(train, val, cfg)
    assert record["train_samples"] == 5 * 20 and record["val_samples"] == 2 * 20
    assert record["val_mse"] < 0.25 * record["val_mse_mean_action"]
    assert len(record["val_history"]) == 60


def test_a_checkpoint_round_trips(tmp_path, scenario):
    torch.manual_seed(1)
    net = BcNetwork()
    path = save_policy(net, tmp_path / "bc.pt", {"note": "test"})
    again = load_policy(path)
    maps, vector = policy_inputs(scenario, np.array([[6.0, 1.0, 0.3, 0.0, 0.0, 0.0]]))
    with torch.no_grad():
        a = net.eval()(torch.from_numpy(maps), torch.from_numpy(vector))
        b = again(torch.from_numpy(maps), torch.from_numpy(vector))
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_foreign_and_hostile_checkpoints_are_one_line(tmp_path):
    cases = {
        "text.pt": b"not a checkpoint",
        "missing.pt": None,
    }
    for name, content in cases.items():
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(ConfigurationError) as info:
            load_policy(path)
        assert "\n" not in str(info.value) and name in str(info.value)
    wide = BcNetwork(hidden=1024).state_dict()
    torch.save({"version": 1, "hidden": 64, "state": wide}, tmp_path / "wide.pt")
    with pytest.raises(ConfigurationError, match="wrong shape"):
        load_policy(tmp_path / "wide.pt")
    torch.save({"version": 1, "hidden": 10**9, "state": {}}, tmp_path / "huge.pt")
    with pytest.raises(ConfigurationError, match="hidden width"):
        load_policy(tmp_path / "huge.pt")
    torch.save({"version": 2, "hidden": 64, "state": {}}, tmp_path / "v2.pt")
    with pytest.raises(ConfigurationError, match="version 1"):
        load_policy(tmp_path / "v2.pt")


def test_the_registered_controller_stays_within_the_thrust_limits(scenario):
    ctl = controllers.build("bc")
    assert isinstance(ctl, BcController)
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.0, 0.0, 0.0])
    for k in range(5):
        tau = ctl.act(0.1 * k, state)
        assert tau.shape == (3,) and np.all(np.abs(tau) <= TAU_MAX + 1e-12)
    assert "step_ms" in ctl.step_diagnostics()
    np.testing.assert_array_equal(ctl.act(0.5, np.full(6, np.nan)), np.zeros(3))
    with pytest.raises(ConfigurationError, match="unknown bc option"):
        controllers.build("bc", horizon=3)


@pytest.mark.parametrize(
    "changes", [{"epochs": 0}, {"batch": 1.5}, {"lr": 2.0}, {"stride": True}, {"weight_decay": -1}]
)
def test_training_settings_are_checked(changes):
    with pytest.raises(ConfigurationError):
        BcTrainConfig(**changes)


@pytest.mark.parametrize(
    "argv",
    [
        ["--data", "/nonexistent", "--out", "x.pt"],
        ["--data", "/nonexistent", "--out", "x.pt", "--epochs", "0"],
        ["--data", ".", "--out", "/proc/none/x.pt"],
    ],
)
def test_the_training_command_refuses_in_one_line(argv, capsys):
    from irl.bc import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m irl.bc: error:") and err.count("\n") == 1
