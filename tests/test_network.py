"""Tests of irl.network: shapes, receptive field, channel routing, registry, augmentation."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import torch

from irl.network import (
    NETWORKS,
    EnvOnlyRewardNet,
    LinearRewardNet,
    NetworkConfig,
    OneStageRewardNet,
    TwoStageRewardNet,
    build_network,
    count_parameters,
    drop_environment,
)

VARIANTS = ["two-stage", "env-only", "one-stage", "linear"]
N_ENV, N_KIN = 4, 5


def _net(variant: str, seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    # float64 so that "changed" vs "unchanged" comparisons are not blurred by rounding.
    return build_network(NetworkConfig(variant=variant)).double().eval()


def _features(b: int, h: int, w: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, N_ENV + N_KIN, h, w, generator=g, dtype=torch.float64)


# --- shapes -------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("hw", [(8, 8), (40, 40), (13, 29), (33, 9)])
def test_output_shape(variant: str, hw: tuple[int, int]) -> None:
    h, w = hw
    out = _net(variant)(_features(3, h, w))
    assert out.shape == (3, h, w)
    assert torch.isfinite(out).all()


def test_wrong_channel_count_and_too_small_grid_raise() -> None:
    net = _net("two-stage")
    with pytest.raises(ValueError, match=r"\(B, 9, H, W\).*\(2, 8, 10, 10\)"):
        net(torch.zeros(2, 8, 10, 10, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"H, W >= 6.*5 x 10"):
        net(torch.zeros(2, 9, 5, 10, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"\(9, 10, 10\)"):
        net(torch.zeros(9, 10, 10, dtype=torch.float64))


# --- receptive field ----------------------------------------------------------------------------


def _changed_cells(net: torch.nn.Module, h: int, w: int, i: int, j: int, channels: slice):
    x = _features(1, h, w)
    x2 = x.clone()
    x2[0, channels, i, j] += 1.0
    with torch.no_grad():
        diff = (net(x2) - net(x)).abs()[0]
    return (diff > 1e-12).numpy()


@pytest.mark.parametrize("variant", ["two-stage", "env-only", "one-stage"])
@pytest.mark.parametrize("seed", [0, 1])
def test_receptive_field_is_exactly_19x19(variant: str, seed: int) -> None:
    # 3x3 kernels with dilations 1, 2, 5, 1: 1 + 2 * (1 + 2 + 5 + 1) = 19 (hand-computed).
    assert NetworkConfig().receptive_field == 19
    h = w = 48
    i, j = 24, 23  # interior: the 19x19 window and its reflections stay clear of the edges
    changed = _changed_cells(_net(variant, seed), h, w, i, j, slice(0, N_ENV))
    expected = np.zeros((h, w), dtype=bool)
    expected[i - 9 : i + 10, j - 9 : j + 10] = True
    assert changed.sum() == 19 * 19
    np.testing.assert_array_equal(changed, expected)


def test_linear_receptive_field_is_one_cell() -> None:
    changed = _changed_cells(_net("linear"), 20, 20, 7, 11, slice(0, N_ENV + N_KIN))
    expected = np.zeros((20, 20), dtype=bool)
    expected[7, 11] = True
    np.testing.assert_array_equal(changed, expected)


# --- channel routing ----------------------------------------------------------------------------


def test_kinematic_channels_matter_for_two_stage_but_not_env_only() -> None:
    x = _features(2, 20, 24)
    x2 = x.clone()
    x2[:, N_ENV:] = torch.randn(2, N_KIN, 20, 24, dtype=torch.float64)
    with torch.no_grad():
        for variant in ["two-stage", "one-stage", "linear"]:
            net = _net(variant)
            assert not torch.allclose(net(x), net(x2)), variant
        env_only = _net("env-only")
        assert torch.equal(env_only(x), env_only(x2))


def test_linear_net_is_weighted_sum_of_channels_plus_bias() -> None:
    net = _net("linear")
    weights = np.array([0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.5, -2.0, 0.75])
    bias = -0.3
    with torch.no_grad():
        net.linear.weight.copy_(torch.tensor(weights).view(1, 9, 1, 1))
        net.linear.bias.fill_(bias)
    x = _features(2, 11, 7)
    xn = x.numpy()
    expected = np.full((2, 11, 7), bias)
    for c in range(9):
        expected += weights[c] * xn[:, c]
    with torch.no_grad():
        np.testing.assert_allclose(net(x).numpy(), expected, rtol=0, atol=1e-12)


# --- architecture, registry, config -------------------------------------------------------------


def test_parameter_counts_match_hand_computed_values() -> None:
    # stage 1 (env in): 4*64*9+64 + 2*(64*64*9+64) + 64*25*9+25 = 90649
    # head from 30:     30*64+64 + 2*(64*64+64) + 64+1           = 10369
    # head from 25:     25*64+64 + 2*(64*64+64) + 64+1           = 10049
    # stage 1 (all 9 in): 9*64*9+64 + 2*36928 + 14425            = 93529
    expected = {
        "two-stage": 90649 + 10369,
        "env-only": 90649 + 10049,
        "one-stage": 93529 + 10049,
        "linear": 9 + 1,
    }
    for variant, n in expected.items():
        assert count_parameters(build_network(NetworkConfig(variant=variant))) == n, variant


def test_checkpoint_is_small_and_round_trips() -> None:
    net = _net("two-stage")
    buffer = io.BytesIO()
    torch.save(net.float().state_dict(), buffer)
    assert buffer.tell() < 5 * 1024 * 1024
    buffer.seek(0)
    clone = build_network(net.config)
    clone.load_state_dict(torch.load(buffer, weights_only=True))
    x = _features(1, 16, 16).float()
    with torch.no_grad():
        assert torch.equal(net(x), clone(x))


def test_stage1_has_kaiming_init_and_zero_bias() -> None:
    torch.manual_seed(0)
    conv = TwoStageRewardNet().stage1.layers[4]  # second conv: 64 -> 64, dilation 2
    assert isinstance(conv, torch.nn.Conv2d) and conv.dilation == (2, 2)
    assert torch.all(conv.bias == 0)
    assert conv.weight.std().item() == pytest.approx(np.sqrt(2.0 / (64 * 9)), rel=0.05)


def test_registry_and_build_network() -> None:
    assert set(NETWORKS) == set(VARIANTS)
    classes = {
        "two-stage": TwoStageRewardNet,
        "env-only": EnvOnlyRewardNet,
        "one-stage": OneStageRewardNet,
        "linear": LinearRewardNet,
    }
    for variant, cls in classes.items():
        net = build_network(NetworkConfig(variant=variant))
        assert type(net) is cls
        assert net.config.variant == variant
    assert type(build_network()) is TwoStageRewardNet
    # A class built from a config naming another variant records its own name.
    assert LinearRewardNet(NetworkConfig()).config.variant == "linear"


def test_unknown_variant_lists_known_ones() -> None:
    with pytest.raises(ValueError, match="'bogus'") as info:
        NetworkConfig(variant="bogus")
    for name in VARIANTS:
        assert repr(name) in str(info.value)
    # build_network checks too, for a config mutated behind the frozen dataclass's back.
    config = NetworkConfig()
    object.__setattr__(config, "variant", "bogus")
    with pytest.raises(ValueError, match="'bogus'.*'two-stage'.*'linear'"):
        build_network(config)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_env_channels": 0}, "n_env_channels.*>= 1.*0"),
        ({"n_kin_channels": -1}, "n_kin_channels.*-1"),
        ({"n_env_channels": 2.5}, "n_env_channels.*2.5"),
        ({"stage1_widths": (64, 0, 64, 25)}, r"stage1_widths.*\(64, 0, 64, 25\)"),
        ({"stage1_dilations": (1, 2, 5)}, r"same length.*\(1, 2, 5\) \(length 3\)"),
        ({"stage1_widths": (), "stage1_dilations": ()}, "must not be empty"),
        ({"stage1_dilations": (1, 0, 5, 1)}, "stage1_dilations.*0"),
        ({"stage2_widths": (64, True)}, "stage2_widths.*True"),
        ({"stage2_widths": "64"}, "stage2_widths.*'64'"),
    ],
)
def test_invalid_config_raises_with_values(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        NetworkConfig(**kwargs)


def test_config_normalises_lists_and_is_frozen_and_hashable() -> None:
    config = NetworkConfig(stage1_widths=[8, 8], stage1_dilations=[1, 3], stage2_widths=[])
    assert config.stage1_widths == (8, 8) and config.stage2_widths == ()
    assert config.receptive_field == 1 + 2 * 4 and config.min_grid_size == 4
    hash(config)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.variant = "linear"  # type: ignore[misc]
    out = build_network(config)(torch.zeros(1, 9, 4, 5))
    assert out.shape == (1, 4, 5)


# --- drop_environment ---------------------------------------------------------------------------


def test_drop_environment_is_deterministic_given_a_generator() -> None:
    x = _features(64, 10, 12)
    a = drop_environment(x, N_ENV, 0.3, torch.Generator().manual_seed(7))
    b = drop_environment(x, N_ENV, 0.3, torch.Generator().manual_seed(7))
    c = drop_environment(x, N_ENV, 0.3, torch.Generator().manual_seed(8))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_drop_environment_replaces_env_by_spatial_means_and_keeps_kinematics() -> None:
    x = _features(400, 9, 11)
    x_before = x.clone()
    out = drop_environment(x, N_ENV, 0.3, torch.Generator().manual_seed(3))
    assert torch.equal(x, x_before), "input must not be modified"
    assert out.shape == x.shape
    assert torch.equal(out[:, N_ENV:], x[:, N_ENV:])
    xn, on = x.numpy(), out.numpy()
    means = xn[:, :N_ENV].mean(axis=(2, 3), keepdims=True)
    dropped = np.all(np.isclose(on[:, :N_ENV], means, rtol=0, atol=1e-12), axis=(1, 2, 3))
    kept = np.all(on[:, :N_ENV] == xn[:, :N_ENV], axis=(1, 2, 3))
    assert np.all(dropped ^ kept), "each sample is either dropped entirely or untouched"
    # Binomial(400, 0.3): mean 120, sd 9.2; 0.3 +- 0.08 is more than 3 sd either side.
    assert 0.22 < dropped.mean() < 0.38


def test_drop_environment_edge_probabilities_and_errors() -> None:
    x = _features(5, 8, 8)
    g = torch.Generator().manual_seed(0)
    assert torch.equal(drop_environment(x, N_ENV, 0.0, g), x)
    all_dropped = drop_environment(x, N_ENV, 1.0, g)
    expected = x[:, :N_ENV].mean(dim=(2, 3), keepdim=True).expand(-1, -1, 8, 8)
    assert torch.allclose(all_dropped[:, :N_ENV], expected)
    with pytest.raises(ValueError, match="p must be in"):
        drop_environment(x, N_ENV, 1.5)
    with pytest.raises(ValueError, match="n_env_channels.*10"):
        drop_environment(x, 10)
    with pytest.raises(ValueError, match=r"\(9, 8, 8\)"):
        drop_environment(x[0], N_ENV)


# --- training sanity ----------------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
def test_one_gradient_step_decreases_loss(variant: str) -> None:
    net = _net(variant).train()
    x = _features(2, 12, 12)
    target = torch.randn(2, 12, 12, generator=torch.Generator().manual_seed(5), dtype=x.dtype)
    optimiser = torch.optim.SGD(net.parameters(), lr=1e-3)

    def loss_fn() -> torch.Tensor:
        return torch.mean((net(x) - target) ** 2)

    loss0 = loss_fn()
    optimiser.zero_grad()
    loss0.backward()
    assert all(p.grad is not None for p in net.parameters())
    optimiser.step()
    with torch.no_grad():
        assert loss_fn().item() < loss0.item()
