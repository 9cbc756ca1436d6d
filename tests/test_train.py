"""MEDIRL training on a synthetic task with a known answer, checkpoints and evaluation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from asv.features import GridSpec
from irl.mdp import valid_action_mask
from irl.model import HandcraftedRewardModel, load_model, save_checkpoint
from irl.network import NetworkConfig
from irl.samples import SampleConfig, SampleSet
from irl.train import EvalConfig, TrainConfig, evaluate_model, split_by_demo, train

GRID = GridSpec(size=12, resolution=0.1)


def _synthetic(n: int, seed: int) -> SampleSet:
    """Chains that walk straight towards a goal cell marked by the goal-proximity channel."""
    rng = np.random.default_rng(seed)
    size = GRID.size
    feats = np.zeros((n, 9, size, size), dtype=np.float32)
    paths = []
    ii, jj = np.mgrid[0:size, 0:size]
    for k in range(n):
        goal = rng.integers(0, size, 2)
        start = rng.integers(0, size, 2)
        d = np.hypot(ii - goal[0], jj - goal[1]) * GRID.resolution
        feats[k, 1] = np.exp(-d / GRID.goal_scale)
        cells = [start.copy()]
        while not np.array_equal(cells[-1], goal):
            cells.append(cells[-1] + np.sign(goal - cells[-1]))
        cells += [goal] * 3  # stays at the goal, like a docked vessel
        paths.append(np.array(cells, dtype=np.int64))
    return SampleSet(feats, paths, np.arange(n) // 4, np.zeros(n, int), np.zeros((n, 2)))


CONFIG = TrainConfig(
    network=NetworkConfig(variant="linear"),
    grid=GRID,
    samples=SampleConfig(max_horizon=40),
    epochs=6,
    batch_size=8,
    lr=0.05,
    drop_env_p=0.0,
)


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    samples = _synthetic(160, 0)
    fit, val = split_by_demo(samples, 0.2, 0)
    model, info = train(fit, val, CONFIG, progress=False)
    return model, info, _synthetic(60, 1)


def _uniform_nll(samples: SampleSet) -> float:
    """NLL per step of a policy uniform over the valid moves, computed independently."""
    mask = valid_action_mask((GRID.size, GRID.size)).reshape(GRID.size, GRID.size, 9)
    total = []
    for path in samples.paths:
        steps = [math.log(mask[i, j].sum()) for i, j in path[:-1]]
        total.append(np.mean(steps))
    return float(np.mean(total))


def test_training_learns_the_goal_channel(trained):
    model, info, test = trained
    result = evaluate_model(model, test, EvalConfig(rollouts=4))
    # The answer is known: reward grows with goal proximity. A uniform policy scores
    # log(#valid moves) per step; the learned one must be far better.
    assert result["nll_per_step"] < 0.6 * _uniform_nll(test)
    weight = model.network.linear.weight.detach()[0, :, 0, 0]
    normalised = weight / torch.tensor(model.normaliser.std, dtype=weight.dtype)
    assert normalised[1] > 0 and normalised[1] == normalised.abs().max()
    assert info["best_val_nll"] == min(info["history"]["val_nll"])


def test_validation_selects_the_best_checkpoint(trained):
    _, info, _ = trained
    hist = info["history"]
    assert len(hist["val_nll"]) == CONFIG.epochs
    assert hist["val_nll"][-1] <= hist["val_nll"][0]


def test_split_keeps_demonstrations_whole():
    samples = _synthetic(40, 3)
    fit, val = split_by_demo(samples, 0.3, 0)
    assert not set(fit.demo_index) & set(val.demo_index)
    assert len(fit) + len(val) == len(samples)


def test_checkpoint_round_trip_and_feature_mismatch(trained, tmp_path):
    model, _, test = trained
    path = tmp_path / "m.pt"
    save_checkpoint(path, model)
    again = load_model(path)
    x = test.features[:4]
    assert torch.equal(model.reward_maps(x), again.reward_maps(x))
    from asv.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="trained on"):
        load_model(path, grid=dataclasses.replace(GRID, size=16))


def test_evaluation_keys_and_handcrafted_baseline(trained):
    _, _, test = trained
    hc = HandcraftedRewardModel(GRID, 40)
    result = evaluate_model(hc, test, EvalConfig(rollouts=2))
    assert set(result) == {"nll_per_step", "hausdorff_m", "modified_hausdorff_m", "n_samples"}
    assert result["n_samples"] == len(test)
    assert 0 <= result["modified_hausdorff_m"] <= result["hausdorff_m"]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"epochs": 0},
        {"epochs": -2},
        {"epochs": 1.5},
        {"epochs": True},
        {"batch_size": 0},
        {"val_every": -1},
        {"seed": -1},
        {"lr": 0.0},
        {"val_fraction": 1.0},
    ],
)
def test_train_config_refuses_what_cannot_train(kwargs):
    from asv.errors import ConfigurationError

    with pytest.raises(ConfigurationError):
        TrainConfig(**kwargs)


# ------------------------------------------------------------------ velocity augmentations
def _moving_features(n: int = 64) -> np.ndarray:
    feats = np.zeros((n, 9, 4, 4), dtype=np.float32)
    feats[:, 4], feats[:, 5], feats[:, 6] = 0.3, -0.4, 0.1  # 0.5 m/s
    feats[:, 1] = 0.7
    return feats


def test_default_augmentation_changes_nothing_and_draws_nothing():
    from irl.train import augment_kinematics

    feats = _moving_features()
    rng = np.random.default_rng(0)
    out = augment_kinematics(feats, TrainConfig(), rng)
    np.testing.assert_array_equal(out, feats)
    assert rng.random() == np.random.default_rng(0).random()


def test_rotation_keeps_the_speed_and_turns_about_the_share_asked_for():
    from irl.train import augment_kinematics

    feats = _moving_features(400)
    cfg = dataclasses.replace(CONFIG, rotate_velocity_p=0.5)
    out = augment_kinematics(feats, cfg, np.random.default_rng(0))
    np.testing.assert_allclose(np.hypot(out[:, 4], out[:, 5]), 0.5, rtol=1e-5)
    turned = ~np.isclose(out[:, 4, 0, 0], 0.3, atol=1e-4)
    assert 0.4 < turned.mean() < 0.6
    np.testing.assert_array_equal(out[:, [0, 1, 2, 3, 6, 7, 8]], feats[:, [0, 1, 2, 3, 6, 7, 8]])
    # Uniform angles: the rotated velocities' mean direction cancels out.
    assert abs(out[turned, 4, 0, 0].mean()) < 0.1 and abs(out[turned, 5, 0, 0].mean()) < 0.1


def test_kinematic_dropout_zeroes_velocity_and_yaw_rate_only():
    from irl.train import augment_kinematics

    feats = _moving_features()
    cfg = dataclasses.replace(CONFIG, drop_kinematics_p=1.0)
    out = augment_kinematics(feats, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(out[:, 4:7], 0.0)
    np.testing.assert_array_equal(out[:, :4], feats[:, :4])
    assert feats[0, 4, 0, 0] == pytest.approx(0.3)  # the input is not modified


@pytest.mark.parametrize(
    "kwargs",
    [{"rotate_velocity_p": 1.5}, {"drop_kinematics_p": -0.1}, {"kinematic_frame": "body"}],
)
def test_train_config_refuses_bad_kinematic_options(kwargs):
    from asv.errors import ConfigurationError

    with pytest.raises(ConfigurationError):
        TrainConfig(**kwargs)


def test_goal_frame_model_trains_and_keeps_its_frame(tmp_path):
    samples = _synthetic(48, 5)
    fit, val = split_by_demo(samples, 0.25, 0)
    cfg = dataclasses.replace(CONFIG, epochs=1, kinematic_frame="goal", rotate_velocity_p=0.5)
    model, _ = train(fit, val, cfg, progress=False)
    assert model.kinematic_frame == "goal"
    save_checkpoint(tmp_path / "g.pt", model)
    assert load_model(tmp_path / "g.pt").kinematic_frame == "goal"
