"""Reward networks for Maximum Entropy Deep IRL (MEDIRL) on the vessel-centred grid.

The main model follows the "hybrid dilated" two-stage network of Zhang et al. 2018
("Integrating kinematics and environment context into deep inverse reinforcement learning for
predicting off-road vehicle trajectories", CoRL 2018), which the docking paper reuses:

* stage 1 sees the environment channels only (obstacle map, goal proximity, goal region, past
  trajectory) through four reflection-padded 3x3 convolutions with dilations 1, 2, 5, 1, giving
  a 19 x 19 cell receptive field;
* stage 2 concatenates those 25 feature maps with the kinematic channels (vx, vy, yaw rate and
  two position-encoding maps) and maps every cell to a scalar reward with 1x1 convolutions.

Ablations from the same line of work are provided behind one registry so that a training script
can swap them by name: environment only, one stage (everything through the dilated block) and a
linear map (classic linear MaxEnt IRL).

Every model takes ONE tensor ``x`` of shape ``(B, C_env + C_kin, H, W)``, environment channels
first, and returns the reward map of shape ``(B, H, W)``. Any ``H, W`` larger than the largest
dilation works (the default dilations need ``H, W >= 6``; the project uses 40 x 40).

Examples
--------
>>> import torch
>>> from irl.network import NetworkConfig, build_network
>>> net = build_network(NetworkConfig())
>>> net(torch.zeros(2, 9, 40, 40)).shape
torch.Size([2, 40, 40])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor, nn

from asv.errors import ConfigurationError

__all__ = [
    "NETWORKS",
    "DilatedConvBlock",
    "EnvOnlyRewardNet",
    "LinearRewardNet",
    "NetworkConfig",
    "OneStageRewardNet",
    "PointwiseHead",
    "RewardNet",
    "TwoStageRewardNet",
    "build_network",
    "count_parameters",
    "drop_environment",
]


def _known_variants() -> str:
    return ", ".join(repr(name) for name in NETWORKS)


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture of a reward network; validated on construction.

    Parameters
    ----------
    n_env_channels : int
        Number of environment channels, which come first in the input (default 4: environment
        map, goal proximity map, goal region map, past trajectory map). At least 1.
    n_kin_channels : int
        Number of kinematic channels, after the environment ones (default 5: vx, vy, yaw rate,
        x and y position encodings). At least 0.
    stage1_widths : tuple of int
        Output channels of each 3x3 convolution of the dilated block (Zhang: 64, 64, 64, 25).
    stage1_dilations : tuple of int
        Dilation of each 3x3 convolution, same length as ``stage1_widths`` (Zhang: 1, 2, 5, 1).
    stage2_widths : tuple of int
        Hidden widths of the 1x1 head; a final 1x1 convolution to one channel is always added
        (Zhang: 64, 64, 64). May be empty (the head is then one 1x1 convolution).
    variant : str
        Registry name of the model, one of the keys of `NETWORKS`.

    Raises
    ------
    ConfigurationError
        (a ``ValueError``) naming the offending field and value.
    """

    n_env_channels: int = 4
    n_kin_channels: int = 5
    stage1_widths: tuple[int, ...] = (64, 64, 64, 25)
    stage1_dilations: tuple[int, ...] = (1, 2, 5, 1)
    stage2_widths: tuple[int, ...] = (64, 64, 64)
    variant: str = "two-stage"

    def __post_init__(self) -> None:
        _check_int("n_env_channels", self.n_env_channels, minimum=1)
        _check_int("n_kin_channels", self.n_kin_channels, minimum=0)
        # Lists are accepted for convenience but stored as tuples so the config stays hashable.
        for name in ("stage1_widths", "stage1_dilations", "stage2_widths"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                raise ConfigurationError(
                    f"NetworkConfig.{name} must be a sequence of ints, got {value!r}"
                )
            value = tuple(value)
            for item in value:
                _check_int(name, item, minimum=1, whole=value)
            object.__setattr__(self, name, value)
        if len(self.stage1_widths) == 0:
            raise ConfigurationError("NetworkConfig.stage1_widths must not be empty, got ()")
        if len(self.stage1_widths) != len(self.stage1_dilations):
            raise ConfigurationError(
                "NetworkConfig.stage1_widths and stage1_dilations must have the same length, got "
                f"{self.stage1_widths} (length {len(self.stage1_widths)}) and "
                f"{self.stage1_dilations} (length {len(self.stage1_dilations)})"
            )
        if self.variant not in NETWORKS:
            raise ConfigurationError(
                f"NetworkConfig.variant {self.variant!r} is unknown; known variants: "
                f"{_known_variants()}"
            )

    @property
    def n_channels(self) -> int:
        """Total number of input channels, ``n_env_channels + n_kin_channels``."""
        return self.n_env_channels + self.n_kin_channels

    @property
    def receptive_field(self) -> int:
        """Side, in cells, of the square receptive field of the dilated block.

        Each 3x3 convolution of dilation ``d`` widens it by ``2 d``: ``1 + 2 (1 + 2 + 5 + 1) = 19``
        for the defaults. The 1x1 head does not widen it.
        """
        return 1 + 2 * sum(self.stage1_dilations)

    @property
    def min_grid_size(self) -> int:
        """Smallest ``H`` and ``W`` the dilated block accepts.

        Reflection padding by ``d`` needs more than ``d`` cells along each axis.
        """
        return max(self.stage1_dilations) + 1


def _check_int(name: str, value: object, *, minimum: int, whole: object = None) -> None:
    # bool is an int subclass; True as a width is always a bug.
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        shown = f"{whole!r} (element {value!r})" if whole is not None else repr(value)
        raise ConfigurationError(f"NetworkConfig.{name} must be int(s) >= {minimum}, got {shown}")


class DilatedConvBlock(nn.Module):
    """Reflection-padded 3x3 convolutions with ReLU after each; keeps ``H x W``.

    Parameters
    ----------
    in_channels : int
        Input channels ``C_in``.
    widths : sequence of int
        Output channels of each convolution; the block outputs ``widths[-1]`` channels.
    dilations : sequence of int
        Dilation ``d`` of each convolution; the input is reflection-padded by ``d`` first, which
        keeps the spatial size without the zero border that would read as "free water" or
        "obstacle" depending on the channel.

    Notes
    -----
    Weights are Kaiming-normal (fan-in, ReLU gain) and biases zero, as in Zhang's code, so the
    activation scale survives four ReLU layers at initialisation.

    Shapes: input ``(B, C_in, H, W)``, output ``(B, widths[-1], H, W)``, with
    ``H, W > max(dilations)``.
    """

    def __init__(self, in_channels: int, widths: Sequence[int], dilations: Sequence[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = in_channels
        for width, dilation in zip(widths, dilations, strict=True):
            conv = nn.Conv2d(channels, width, kernel_size=3, dilation=dilation, padding=0)
            nn.init.kaiming_normal_(conv.weight, mode="fan_in", nonlinearity="relu")
            nn.init.zeros_(conv.bias)
            layers += [nn.ReflectionPad2d(dilation), conv, nn.ReLU()]
            channels = width
        self.layers = nn.Sequential(*layers)
        self.out_channels = channels

    def forward(self, x: Tensor) -> Tensor:
        """Map ``(B, C_in, H, W)`` to ``(B, widths[-1], H, W)``."""
        return self.layers(x)


class PointwiseHead(nn.Module):
    """Per-cell MLP as 1x1 convolutions: ``C_in -> widths... -> 1``, ReLU between, linear output.

    The output has no activation because a MaxEnt reward is unbounded in sign: the soft value
    iteration only needs differences between cells.

    Parameters
    ----------
    in_channels : int
        Input channels ``C_in``.
    widths : sequence of int
        Hidden widths; may be empty.

    Notes
    -----
    PyTorch's default initialisation is kept here (Zhang only re-initialises stage 1); it gives a
    small output scale, i.e. a nearly flat initial reward.

    Shapes: input ``(B, C_in, H, W)``, output ``(B, 1, H, W)``.
    """

    def __init__(self, in_channels: int, widths: Sequence[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = in_channels
        for width in widths:
            layers += [nn.Conv2d(channels, width, kernel_size=1), nn.ReLU()]
            channels = width
        layers.append(nn.Conv2d(channels, 1, kernel_size=1))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        """Map ``(B, C_in, H, W)`` to ``(B, 1, H, W)``."""
        return self.layers(x)


class RewardNet(nn.Module):
    """Common base of the reward networks: configuration, input checks, output squeeze.

    Parameters
    ----------
    config : NetworkConfig, optional
        Architecture; defaults to ``NetworkConfig()``. Its ``variant`` is overwritten with the
        class's own, so that ``build_network(model.config)`` rebuilds the same architecture
        (checkpoints store the config).

    Attributes
    ----------
    config : NetworkConfig
    receptive_field : int
        Side, in cells, of the square input neighbourhood that one output cell depends on.
    """

    variant: ClassVar[str]

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__()
        config = NetworkConfig() if config is None else config
        if not isinstance(config, NetworkConfig):
            raise ConfigurationError(
                f"{type(self).__name__} expects a NetworkConfig, got {type(config).__name__}"
            )
        self.config = dataclasses.replace(config, variant=self.variant)
        self.receptive_field = self.config.receptive_field

    def _check_input(self, x: Tensor, min_size: int) -> None:
        if x.ndim != 4 or x.shape[1] != self.config.n_channels:
            raise ConfigurationError(
                f"{type(self).__name__} expects x of shape (B, {self.config.n_channels}, H, W) "
                f"({self.config.n_env_channels} environment + {self.config.n_kin_channels} "
                f"kinematic channels), got {tuple(x.shape)}"
            )
        if min(x.shape[-2:]) < min_size:
            raise ConfigurationError(
                f"{type(self).__name__} needs H, W >= {min_size} (reflection padding by the "
                f"largest dilation {min_size - 1}), got H x W = {x.shape[-2]} x {x.shape[-1]}"
            )

    def _split(self, x: Tensor) -> tuple[Tensor, Tensor]:
        n_env = self.config.n_env_channels
        return x[:, :n_env], x[:, n_env:]


class TwoStageRewardNet(RewardNet):
    """Zhang et al.'s hybrid dilated two-stage reward network (the paper's model).

    Stage 1, `DilatedConvBlock` on the environment channels only (19 x 19 receptive field with the
    defaults); stage 2, `PointwiseHead` on the concatenation of those features with the raw
    kinematic channels. Kinematics thus modulate the reward of each cell without being blurred
    by the convolutions, and the position encodings let the head learn direction-dependent
    rewards from the velocity.

    Parameters
    ----------
    config : NetworkConfig, optional
        Architecture; defaults to ``NetworkConfig()``.

    Notes
    -----
    Forward shapes: ``x`` ``(B, C_env + C_kin, H, W)`` -> reward ``(B, H, W)``.
    Defaults: 101,018 parameters (stage 1: 90,649; stage 2: 10,369).
    """

    variant = "two-stage"

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.stage1 = DilatedConvBlock(c.n_env_channels, c.stage1_widths, c.stage1_dilations)
        self.head = PointwiseHead(self.stage1.out_channels + c.n_kin_channels, c.stage2_widths)

    def forward(self, x: Tensor) -> Tensor:
        """Reward map of shape ``(B, H, W)`` from features ``(B, C_env + C_kin, H, W)``."""
        self._check_input(x, self.config.min_grid_size)
        env, kin = self._split(x)
        features = torch.cat([self.stage1(env), kin], dim=1)
        return self.head(features).squeeze(1)


class EnvOnlyRewardNet(RewardNet):
    """Ablation: stage 1 plus the 1x1 head, kinematic channels ignored.

    Accepts the same full input as the other variants (so data pipelines need not change) and
    discards the kinematic channels.

    Parameters
    ----------
    config : NetworkConfig, optional
        Architecture; defaults to ``NetworkConfig()``.

    Notes
    -----
    Forward shapes: ``x`` ``(B, C_env + C_kin, H, W)`` -> reward ``(B, H, W)``.
    Defaults: 100,698 parameters.
    """

    variant = "env-only"

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.stage1 = DilatedConvBlock(c.n_env_channels, c.stage1_widths, c.stage1_dilations)
        self.head = PointwiseHead(self.stage1.out_channels, c.stage2_widths)

    def forward(self, x: Tensor) -> Tensor:
        """Reward map of shape ``(B, H, W)`` from features ``(B, C_env + C_kin, H, W)``."""
        self._check_input(x, self.config.min_grid_size)
        env, _ = self._split(x)
        return self.head(self.stage1(env)).squeeze(1)


class OneStageRewardNet(RewardNet):
    """Ablation: all channels through the dilated block, then the 1x1 head.

    Parameters
    ----------
    config : NetworkConfig, optional
        Architecture; defaults to ``NetworkConfig()``.

    Notes
    -----
    Forward shapes: ``x`` ``(B, C_env + C_kin, H, W)`` -> reward ``(B, H, W)``.
    Defaults: 103,578 parameters.
    """

    variant = "one-stage"

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.stage1 = DilatedConvBlock(c.n_channels, c.stage1_widths, c.stage1_dilations)
        self.head = PointwiseHead(self.stage1.out_channels, c.stage2_widths)

    def forward(self, x: Tensor) -> Tensor:
        """Reward map of shape ``(B, H, W)`` from features ``(B, C_env + C_kin, H, W)``."""
        self._check_input(x, self.config.min_grid_size)
        return self.head(self.stage1(x)).squeeze(1)


class LinearRewardNet(RewardNet):
    """Ablation: linear MaxEnt IRL, ``r(s) = w . phi(s) + b`` as one 1x1 convolution.

    ``stage1_*`` and ``stage2_widths`` of the config are unused; the receptive field is 1 cell.

    Parameters
    ----------
    config : NetworkConfig, optional
        Channel counts; defaults to ``NetworkConfig()``.

    Attributes
    ----------
    linear : torch.nn.Conv2d
        Weight of shape ``(1, C_env + C_kin, 1, 1)`` and bias of shape ``(1,)``.

    Notes
    -----
    Forward shapes: ``x`` ``(B, C_env + C_kin, H, W)`` -> reward ``(B, H, W)``, any ``H, W >= 1``.
    Defaults: 10 parameters.
    """

    variant = "linear"

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__(config)
        self.receptive_field = 1
        self.linear = nn.Conv2d(self.config.n_channels, 1, kernel_size=1)

    def forward(self, x: Tensor) -> Tensor:
        """Reward map of shape ``(B, H, W)`` from features ``(B, C_env + C_kin, H, W)``."""
        self._check_input(x, 1)
        return self.linear(x).squeeze(1)


NETWORKS: dict[str, type[RewardNet]] = {
    "two-stage": TwoStageRewardNet,
    "env-only": EnvOnlyRewardNet,
    "one-stage": OneStageRewardNet,
    "linear": LinearRewardNet,
}
"""Reward network classes by variant name (the values of `NetworkConfig.variant`)."""


def build_network(config: NetworkConfig | None = None) -> nn.Module:
    """Instantiate the reward network named by ``config.variant``.

    Parameters
    ----------
    config : NetworkConfig, optional
        Architecture; defaults to ``NetworkConfig()`` (the two-stage net).

    Returns
    -------
    torch.nn.Module
        A `RewardNet` mapping ``(B, C_env + C_kin, H, W)`` to ``(B, H, W)``.

    Raises
    ------
    ConfigurationError
        (a ``ValueError``) if the variant is unknown; the message lists the known ones.

    Examples
    --------
    >>> build_network(NetworkConfig(variant="linear")).receptive_field
    1
    """
    config = NetworkConfig() if config is None else config
    try:
        cls = NETWORKS[config.variant]
    except KeyError:
        raise ConfigurationError(
            f"unknown network variant {config.variant!r}; known variants: {_known_variants()}"
        ) from None
    return cls(config)


def drop_environment(
    x: Tensor,
    n_env_channels: int,
    p: float = 0.3,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Zhang's augmentation: blank the environment channels of random samples.

    With probability ``p``, independently per sample, each environment channel is replaced by
    its own spatial mean (a constant map). The network then cannot rely on the environment
    alone and has to learn from the kinematic channels, which are left untouched.

    Parameters
    ----------
    x : torch.Tensor
        Features, shape ``(B, C, H, W)``, the first ``n_env_channels`` being environment ones.
    n_env_channels : int
        Number of leading environment channels, ``0 <= n_env_channels <= C``.
    p : float, default 0.3
        Probability that a sample's environment is dropped, in ``[0, 1]``.
    generator : torch.Generator, optional
        Source of randomness; the same generator state gives the same result. Without one,
        torch's global generator is used. Exactly ``B`` uniforms are drawn whatever ``p`` is,
        so the generator's stream does not depend on ``p``.

    Returns
    -------
    torch.Tensor
        A new tensor of shape ``(B, C, H, W)``; ``x`` is not modified.

    Raises
    ------
    ValueError
        If the shape, ``n_env_channels`` or ``p`` is out of range.

    Examples
    --------
    >>> g = torch.Generator().manual_seed(0)
    >>> drop_environment(torch.rand(16, 9, 40, 40), 4, p=0.3, generator=g).shape
    torch.Size([16, 9, 40, 40])
    """
    if x.ndim != 4:
        raise ValueError(f"drop_environment expects x of shape (B, C, H, W), got {tuple(x.shape)}")
    if isinstance(n_env_channels, bool) or not 0 <= n_env_channels <= x.shape[1]:
        raise ValueError(
            f"n_env_channels must be in [0, {x.shape[1]}] for x of shape {tuple(x.shape)}, "
            f"got {n_env_channels!r}"
        )
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p!r}")
    batch = x.shape[0]
    device = generator.device if generator is not None else x.device
    # torch.rand is in [0, 1): p = 0 never drops and p = 1 always does.
    drop = torch.rand(batch, generator=generator, device=device).to(x.device) < p
    env, kin = x[:, :n_env_channels], x[:, n_env_channels:]
    constant = env.mean(dim=(-2, -1), keepdim=True).expand_as(env)
    env = torch.where(drop.view(batch, 1, 1, 1), constant, env)
    return torch.cat([env, kin], dim=1)


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of scalar parameters of ``model``.

    Parameters
    ----------
    model : torch.nn.Module
    trainable_only : bool, default False
        Count only parameters with ``requires_grad``.

    Returns
    -------
    int

    Examples
    --------
    >>> count_parameters(build_network(NetworkConfig()))
    101018
    """
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
