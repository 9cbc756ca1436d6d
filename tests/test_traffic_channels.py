"""The learned reward's traffic channels: the maps, the tracker replayed on recorded traffic,
the channel order the network sees, training, checkpoints and the NMPC's boxes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from asv.errors import ConfigurationError
from asv.features import (
    CHANNEL_NAMES,
    TRAFFIC_CHANNEL_NAMES,
    TRAFFIC_LEADS_S,
    GridSpec,
    channel_names,
    feature_maps,
    to_network_order,
    traffic_maps,
)
from asv.harbour import make_scenario
from asv.traffic import TrafficState, TrafficVessel
from asv.traffic_tracker import replayed_predictions
from irl.model import load_model, save_checkpoint
from irl.network import NetworkConfig
from irl.samples import SampleConfig, SampleSet
from irl.train import TrainConfig, split_by_demo, train

GRID = GridSpec()  # 40 x 40 cells of 0.1 m


def test_a_box_on_whole_cells_fills_exactly_those_cells_at_each_lead():
    # 0.6 m x 0.4 m, axis-aligned, its edges on cell edges (the grid centre is a cell corner).
    still = np.array([0.3, 0.2, 0.3, 0.2, 0.0])
    moved = still + [1.0, 0.0, 0.0, 0.0, 0.0]  # where it is 2 s later at 0.5 m/s
    boxes = np.stack([[still], [moved], [[99.0, 99.0, 0.3, 0.2, 0.0]]])  # the last off the grid
    maps = traffic_maps(boxes, (0.0, 0.0), GRID)
    assert maps.shape == (3, 40, 40) and maps.dtype == np.float32
    expected = np.zeros((40, 40))
    expected[20:24, 20:26] = 1.0  # rows along y from 0 to 0.4 m, columns along x 0 to 0.6 m
    np.testing.assert_allclose(maps[0], expected)
    np.testing.assert_allclose(maps[1], np.roll(expected, 10, axis=1))
    assert not maps[2].any()


def test_a_turned_box_covers_its_area_and_no_boxes_cover_nothing():
    box = np.array([[[0.05, -0.1, 0.8, 0.3, 0.7]]])  # 1.6 m x 0.6 m, turned 40 deg
    covered = traffic_maps(box, (0.0, 0.0), GRID)[0].sum() * GRID.resolution**2
    assert covered == pytest.approx(1.6 * 0.6, rel=0.05)
    assert not traffic_maps(np.zeros((3, 0, 5)), (0.0, 0.0), GRID).any()
    with pytest.raises(ConfigurationError, match=r"\(L, K, 5\)"):
        traffic_maps(np.zeros((3, 5)), (0.0, 0.0), GRID)


def test_the_stack_gains_the_traffic_channels_only_when_asked():
    scenario = make_scenario(0)
    state = np.array([*scenario.spawn, 0.1, 0.0, 0.0])
    plain = feature_maps(scenario, state, None, GRID)
    boxes = np.array([[[state[0] + 0.5, state[1], 0.9, 0.35, 0.0]]] * 3)
    busy = feature_maps(scenario, state, None, GRID, boxes)
    assert plain.shape[0] == len(CHANNEL_NAMES) and busy.shape[0] == 12
    np.testing.assert_array_equal(busy[:9], plain)
    assert busy[9:].any()


def test_the_network_sees_every_environment_channel_before_the_kinematic_ones():
    names = np.array(channel_names(True))[:, None, None]
    order = [str(n) for n in to_network_order(names)[:, 0, 0]]
    assert order == [*CHANNEL_NAMES[:4], *TRAFFIC_CHANNEL_NAMES, *CHANNEL_NAMES[4:]]
    nine = np.zeros((2, 9, 3, 3))
    assert to_network_order(nine) is nine
    t = torch.arange(12.0)[None, :, None, None]
    assert to_network_order(t)[0, :, 0, 0].tolist() == [0, 1, 2, 3, 9, 10, 11, 4, 5, 6, 7, 8]
    with pytest.raises(ConfigurationError, match="9 or 12"):
        to_network_order(np.zeros((10, 2, 2)))


def test_the_replayed_tracker_predicts_a_constant_velocity_vessel_ahead():
    vessel = TrafficVessel("transit", ((0.0, 0.0), (20.0, 0.0)), 0.3, length=2.0, beam=0.8)
    state, poses, times = TrafficState((vessel,)), [], []
    for _ in range(61):
        poses.append(state.poses()[:, :3].copy())
        times.append(state.t)
        state.step(0.1)
    poses, times = np.array(poses), np.array(times)  # (61, 1, 3)
    poses[:5] = np.nan  # not seen at first: present from step 5 on
    out = replayed_predictions(poses, np.array([[2.0, 0.8]]), times, np.array([2, 60]), (0.0, 4.0))
    assert out[2].shape == (2, 0, 5)  # nothing seen yet
    now, ahead = out[60][:, 0]
    assert now[0] == pytest.approx(poses[60, 0, 0], abs=0.01)
    assert ahead[0] == pytest.approx(poses[60, 0, 0] + 4 * 0.3, abs=0.05)
    np.testing.assert_allclose(ahead[2:4], [1.0, 0.4])


def _synthetic(n: int, seed: int, grid: GridSpec) -> SampleSet:
    """Chains that walk to a cell marked only by the +2 s traffic channel (11 of 12)."""
    rng = np.random.default_rng(seed)
    size = grid.size
    feats = np.zeros((n, 12, size, size), dtype=np.float32)
    ii, jj = np.mgrid[0:size, 0:size]
    paths = []
    for k in range(n):
        goal, start = rng.integers(0, size, 2), rng.integers(0, size, 2)
        feats[k, 10] = np.exp(-np.hypot(ii - goal[0], jj - goal[1]) * grid.resolution / 0.5)
        cells = [start.copy()]
        while not np.array_equal(cells[-1], goal):
            cells.append(cells[-1] + np.sign(goal - cells[-1]))
        paths.append(np.array(cells + [goal] * 3, dtype=np.int64))
    return SampleSet(feats, paths, np.arange(n) // 4, np.zeros(n, int), np.zeros((n, 2)))


def test_a_model_with_traffic_channels_learns_from_them_and_keeps_them(tmp_path):
    grid = GridSpec(size=12)
    network = NetworkConfig(
        stage1_widths=(8,), stage1_dilations=(1,), stage2_widths=(8,), n_env_channels=7
    )
    config = TrainConfig(
        network=network,
        grid=grid,
        samples=SampleConfig(max_horizon=40),
        epochs=4,
        batch_size=8,
        lr=0.02,
        drop_env_p=0.0,
        traffic_channels=True,
    )
    torch.manual_seed(0)
    fit, val = split_by_demo(_synthetic(96, 0, grid), 0.25, 0)
    model, info = train(fit, val, config, progress=False)
    assert model.traffic_channels
    uniform = np.mean([math.log(8 + 1) for _ in range(3)])  # 8 moves and staying
    assert info["best_val_nll"] < 0.8 * uniform  # it found the cell the traffic channel marks
    save_checkpoint(tmp_path / "t.pt", model)
    again = load_model(tmp_path / "t.pt")
    assert again.traffic_channels and again.network.config.n_env_channels == 7
    x = val.features[:3]
    assert torch.equal(model.reward_maps(x), again.reward_maps(x))
    # Its features have the traffic channels, zero without traffic.
    scenario = make_scenario(0)
    feats = again.features(scenario, np.array([*scenario.spawn, 0.0, 0.0, 0.0]), None)
    assert feats.shape[0] == 12 and not feats[9:].any()


def test_a_model_without_them_reads_the_first_nine_of_a_longer_stack():
    model = load_model(None)
    assert not model.traffic_channels
    x = np.random.default_rng(0).random((2, 12, 40, 40)).astype(np.float32)
    assert torch.equal(model.reward_maps(x), model.reward_maps(x[:, :9]))


def test_a_checkpoint_whose_channels_and_network_disagree_is_refused(tmp_path):
    model = load_model(None)
    path = tmp_path / "m.pt"
    save_checkpoint(path, model)
    payload = torch.load(path, weights_only=True)
    payload["channels"] = list(channel_names(True))  # 12 names, a 9-input network
    torch.save(payload, path)
    with pytest.raises(ConfigurationError, match="do not agree"):
        load_model(path)
    payload["channels"] = ["environment", "something else"]
    torch.save(payload, path)
    with pytest.raises(ConfigurationError, match="feature channels"):
        load_model(path)


def test_train_config_refuses_a_network_that_does_not_take_the_channels():
    with pytest.raises(ConfigurationError, match="12"):
        TrainConfig(traffic_channels=True)  # the default network takes 9
    with pytest.raises(ConfigurationError, match="9"):
        TrainConfig(network=dataclasses.replace(TrainConfig().network, n_env_channels=7))


def test_the_nmpc_gives_a_traffic_model_the_tracked_boxes_and_others_none():
    from mpc.controller import make_controller

    controller = make_controller("mpc-learned")
    assert controller._traffic_boxes(0.0) is None  # the shipped model reads no traffic
    controller.reward_model.traffic_channels = True  # as a model with the channels would
    vessel = TrafficVessel("transit", ((0.0, 0.0), (9.0, 0.0)), 0.25)
    state = TrafficState((vessel,))
    for _ in range(30):
        controller.observe_traffic(state.observe())
        state.step(0.1)
    boxes = controller._traffic_boxes(state.t)
    assert boxes.shape == (len(TRAFFIC_LEADS_S), 1, 5)
    np.testing.assert_allclose(np.diff(boxes[:, 0, 0]), [0.5, 0.5], atol=0.02)  # 0.25 m/s x 2 s
