"""Reward models behind one prediction API, and their checkpoints.

``predict(scenario, state, history)`` gives, on the vessel-centred grid: the reward map, the
soft value map ``V_K`` (time-to-go ``K = horizon``) and the expected state visitation from the
vessel's cell over ``K`` moves, with the grid's world coordinates. The NMPC builds its cost
field from ``reward`` and its terminal cost from ``value``.

Two kinds share the API: :class:`LearnedRewardModel` (a network from :mod:`irl.network` with
the training split's feature normalisation) and :class:`HandcraftedRewardModel` (goal distance
plus an obstacle penalty, no learning), which is the baseline put through the same MDP.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import re
from collections.abc import Generator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from asv.atomic import atomic_write
from asv.errors import ConfigurationError
from asv.features import (
    CHANNEL_NAMES,
    TRAFFIC_CHANNEL_NAMES,
    FeatureNormaliser,
    GridSpec,
    channel_names,
    check_kinematic_frame,
    encode_kinematics,
    feature_maps,
    to_network_order,
)
from asv.harbour import Scenario
from irl.mdp import expected_svf, soft_value_iteration, soft_value_last
from irl.network import NetworkConfig, build_network

CHECKPOINT_FORMAT = "asv-docking-reward-model"
CHECKPOINT_VERSION = 1
DEFAULT_MODEL = "default.pt"

# Limits of what a checkpoint may declare, checked before anything is built from it: a small
# file (the weights of a small network) can declare a network, grid or horizon that would take
# gigabytes or hours to build or run. Listed in the README's "Bad input" paragraph.
MAX_CHECKPOINT_BYTES = 512 * 1024**2
"""Largest checkpoint file, bytes (the shipped ones are about 110 kB)."""
MAX_LAYER_WIDTH = 1024
"""Largest channel count of a layer, and of the input channel counts (the shipped: 32)."""
MAX_LAYERS = 32
"""Most layers per stage of the network (the shipped: 4 and 2)."""
MAX_DILATION = 64
"""Largest dilation of a convolution (the shipped: 5)."""
MAX_PARAMETERS = 20_000_000
"""Most weights the declared network may have (80 MB of float32; the shipped: 26 097)."""
MAX_GRID_SIZE = 256
"""Most cells per side of the feature grid (the shipped: 40)."""
MAX_GRID_SUBSAMPLES = 16
"""Most rasterising points per cell side (the shipped: 2)."""
MAX_HISTORY_S = 600.0
"""Longest past trajectory drawn in the features, s (the shipped: 5)."""
MAX_HORIZON = 1000
"""Most MDP moves of soft value iteration (the shipped: 60)."""


@dataclass(frozen=True)
class RewardPrediction:
    """What a reward model says about one state."""

    reward: np.ndarray  # (H, W) reward per cell (row i = y)
    value: np.ndarray  # (H, W) soft value V_K, K = horizon moves to go
    svf: np.ndarray | None  # (H, W) expected visitation from the vessel's cell (sum of gamma^t)
    x_centres: np.ndarray  # (W,) world x of the columns, m
    y_centres: np.ndarray  # (H,) world y of the rows, m
    horizon: int


def run_parts(parts: Generator[str, None, Any]) -> Any:
    """What a generator of parts (it yields each part's name, returns the result) returns,
    run to its end."""
    while True:
        try:
            next(parts)
        except StopIteration as done:
            return done.value


@dataclass(frozen=True)
class RewardMaps:
    """A reward model's maps of one state (:meth:`RewardModel.map_parts`)."""

    features: np.ndarray  # (C, H, W) raw feature maps
    reward: np.ndarray  # (H, W) reward per cell, float64
    value: np.ndarray | None  # (H, W) soft value V_K (irl.mdp.soft_value_last), or None


class RewardModel:
    """Common part: features, the MDP and :meth:`predict`. Subclasses give reward maps.

    The one way from a state to its maps is :meth:`map_parts` (features, network, soft
    value); :meth:`maps` runs it whole, the NMPC's field pipeline part by part
    (:class:`mpc.reward_field.RewardFieldSource`), and :meth:`predict` adds the policy and
    the visitation. ``features`` and ``reward_maps`` are what floor 1 uses directly
    (:class:`asv.reward_models.MapRewardModel`: the env's observation and reward).
    """

    def __init__(self, grid: GridSpec, horizon: int, discount: float) -> None:
        if horizon < 1 or not 0 < discount <= 1:
            raise ConfigurationError(
                f"horizon >= 1 and discount in (0, 1] needed, got {horizon}, {discount}"
            )
        self.grid, self.horizon, self.discount = grid, int(horizon), float(discount)

    def reward_maps(self, features: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Reward maps (N, H, W) for raw (not normalised) features (N, C, H, W)."""
        raise NotImplementedError

    #: Whether the model reads the traffic channels (asv.features.TRAFFIC_CHANNEL_NAMES).
    traffic_channels: bool = False

    def features(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        traffic: np.ndarray | None = None,
    ):
        """The feature stack the model reads. ``traffic``: the boxes (3, K, 5) predicted at
        :data:`asv.features.TRAFFIC_LEADS_S`, read only by a model with traffic channels
        (None there: no traffic)."""
        if not self.traffic_channels:
            return feature_maps(scenario, state, history, self.grid)
        boxes = np.zeros((len(TRAFFIC_CHANNEL_NAMES), 0, 5)) if traffic is None else traffic
        return feature_maps(scenario, state, history, self.grid, boxes)

    def map_parts(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        value_horizon: int | None = None,
        traffic: np.ndarray | None = None,
    ) -> Generator[str, None, RewardMaps]:
        """The maps of ``state`` (6,) with past positions ``history`` (K, 2) m, in parts: a
        generator that yields ``"features"`` and ``"network"`` once each is done and returns
        the :class:`RewardMaps` after the soft value (``value_horizon`` moves to go; none
        when None), so that a caller can time the parts or spread them over several steps.
        ``traffic``: as in :meth:`features`."""
        feats = self.features(scenario, state, history, traffic)
        yield "features"
        with torch.no_grad():
            reward = torch.as_tensor(self.reward_maps(feats[None]))[0].to(torch.float64).numpy()
        yield "network"
        value = None
        if value_horizon is not None:
            value = soft_value_last(reward, value_horizon, self.discount)
        return RewardMaps(features=feats, reward=reward, value=value)

    def maps(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        value_horizon: int | None = None,
    ) -> RewardMaps:
        """:meth:`map_parts` run whole."""
        return run_parts(self.map_parts(scenario, state, history, value_horizon))

    @torch.no_grad()
    def predict(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None = None,
        with_svf: bool = True,
    ) -> RewardPrediction:
        """Reward, soft value and (optionally) expected SVF for one state.

        Parameters
        ----------
        scenario : Scenario
        state : (6,) array, [x, y, psi, u, v, r]
        history : (K, 2) array, optional
            Past positions, oldest first (the past trajectory map).
        with_svf : bool
            The SVF costs one more pass over the horizon; the NMPC does not need it.
        """
        reward = torch.from_numpy(self.maps(scenario, state, history).reward)[None]
        values, log_pi = soft_value_iteration(reward, self.horizon, self.discount)
        svf = None
        if with_svf:
            start = torch.as_tensor(self.grid.world_to_cell(np.asarray(state[:2])[None], state[:2]))
            svf = expected_svf(log_pi, start, self.horizon, self.discount)[0].numpy()
        xs, ys = self.grid.cell_centres((state[0], state[1]))
        return RewardPrediction(
            reward=reward[0].numpy(),
            value=values[0, self.horizon].numpy(),
            svf=svf,
            x_centres=xs,
            y_centres=ys,
            horizon=self.horizon,
        )


class LearnedRewardModel(RewardModel):
    """A trained reward network with its feature normalisation.

    ``kinematic_frame`` says how the network sees the velocity channels
    (:func:`asv.features.encode_kinematics`; ``"world"``, the raw channels, for checkpoints
    written before the option existed); the normaliser's statistics are those of the encoded
    features. The model reads the traffic channels when its normaliser has 12 channels.
    """

    def __init__(
        self,
        network: torch.nn.Module,
        normaliser: FeatureNormaliser,
        grid: GridSpec,
        horizon: int,
        discount: float = 1.0,
        info: dict | None = None,
        kinematic_frame: str = "world",
    ) -> None:
        super().__init__(grid, horizon, discount)
        self.network = network.eval()
        self.normaliser = normaliser
        self.info = dict(info or {})
        self.kinematic_frame = check_kinematic_frame(kinematic_frame)
        self.traffic_channels = len(normaliser.mean) == len(channel_names(True))

    def reward_maps(self, features):
        # A stack may hold more channels than the model reads: the traffic ones come last.
        raw = np.asarray(features)[:, : len(self.normaliser.mean)]
        raw = encode_kinematics(raw, self.grid, self.kinematic_frame)
        x = torch.as_tensor(to_network_order(self.normaliser.apply(raw)))
        return self.network(x)


@dataclass(frozen=True)
class HandcraftedWeights:
    """r = -goal * d_goal / goal_scale - obstacle * near_obstacle (see HandcraftedRewardModel)."""

    goal: float = 1.0
    obstacle: float = 5.0
    obstacle_radius: float = 0.5  # m, how far the obstacle penalty reaches


class HandcraftedRewardModel(RewardModel):
    """Goal distance plus obstacle penalty, no learning.

    ``d_goal`` is the distance (m) from each cell to the docking target (recovered from the
    goal proximity channel) and ``near_obstacle`` the fraction of obstacle within
    ``obstacle_radius`` of the cell (a box average of the environment channel).
    """

    def __init__(
        self,
        grid: GridSpec,
        horizon: int,
        discount: float = 1.0,
        weights: HandcraftedWeights | None = None,
    ) -> None:
        super().__init__(grid, horizon, discount)
        self.weights = weights or HandcraftedWeights()

    def reward_maps(self, features):
        x = torch.as_tensor(np.asarray(features, dtype=np.float32))
        w = self.weights
        d_goal = -torch.log(x[:, 1].clamp_min(1e-12))  # in units of goal_scale
        k = 2 * max(1, int(round(w.obstacle_radius / self.grid.resolution))) + 1
        near = F.avg_pool2d(x[:, :1], k, stride=1, padding=k // 2, count_include_pad=False)
        return -w.goal * d_goal - w.obstacle * near[:, 0]


# ---------------------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | Path, model: LearnedRewardModel) -> None:
    """Write ``model`` atomically: weights, configs, normalisation, versions, training info."""
    cfg = model.network.config
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "network": dataclasses.asdict(cfg),
        "grid": dataclasses.asdict(model.grid),
        "channels": list(channel_names(model.traffic_channels)),
        "horizon": model.horizon,
        "discount": model.discount,
        "kinematic_frame": model.kinematic_frame,
        "normaliser": {"mean": list(model.normaliser.mean), "std": list(model.normaliser.std)},
        "state_dict": {k: v.detach().cpu() for k, v in model.network.state_dict().items()},
        "versions": {"torch": str(torch.__version__), "asv-docking": _package_version()},
        # Plain JSON types only, so the file loads with weights_only=True (no pickled objects).
        "info": _plain(model.info),
    }
    atomic_write(path, lambda f: torch.save(payload, f))


def reward_model(spec: str | Path | RewardModel | None = None) -> RewardModel:
    """The reward model ``spec`` names: irl's one factory, for every caller.

    Parameters
    ----------
    spec : RewardModel, str, Path or None
        A reward model (returned as it is); None or ``"default"``: the shipped checkpoint
        (:func:`load_model`); ``"handcrafted"``: :class:`HandcraftedRewardModel` on the
        default grid, horizon 60; ``"random"``: an untrained network (seed 0, identity
        normalisation: plumbing and speed only); anything else: a checkpoint path.

    Raises
    ------
    ConfigurationError
        Not a reward model, keyword or readable checkpoint (see :func:`load_model`).
    """
    if spec is not None and not isinstance(spec, str | Path):
        if not (hasattr(spec, "map_parts") and hasattr(spec, "grid")):
            raise ConfigurationError(
                f"model must be a reward model (irl.model.RewardModel) or a path, got {spec!r}"
            )
        return spec
    key = "default" if spec is None else str(spec)
    if key == "default":
        return load_model(None)
    if key == "handcrafted":
        return HandcraftedRewardModel(GridSpec(), horizon=60)
    if key == "random":
        torch.manual_seed(0)
        net = build_network(NetworkConfig())
        return LearnedRewardModel(net, FeatureNormaliser((0.0,) * 9, (1.0,) * 9), GridSpec(), 60)
    return load_model(key)


def default_model_path() -> Path:
    """The checkpoint shipped inside the package (``irl/models/default.pt``)."""
    return Path(str(resources.files("irl") / "models" / DEFAULT_MODEL))


def load_model(path: str | Path | None = None, grid: GridSpec | None = None) -> LearnedRewardModel:
    """Load a reward model checkpoint (the shipped default when ``path`` is None).

    Parameters
    ----------
    path : path, optional
    grid : GridSpec, optional
        The feature configuration the caller will use; a checkpoint trained on another one is
        rejected instead of silently giving wrong rewards.

    Raises
    ------
    ConfigurationError
        Missing, unreadable or foreign file, unknown version, or a feature configuration that
        does not match (grid, channels).
    """
    path = Path(path) if path is not None else default_model_path()
    if not path.is_file():
        raise ConfigurationError(f"{path}: no such model checkpoint")
    if path.stat().st_size > MAX_CHECKPOINT_BYTES:
        raise ConfigurationError(
            f"{path}: {path.stat().st_size} bytes, larger than a reward model checkpoint can be "
            f"({MAX_CHECKPOINT_BYTES} bytes)"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file
        # torch's text runs over many lines with terminal colour codes, and for a file that
        # is not plain tensors it suggests loading untrusted pickles: say what it means.
        if isinstance(exc, pickle.UnpicklingError):
            why = "not a torch file of tensors and plain data"
        else:
            why = f"{type(exc).__name__}: {_one_line(exc)}"
        raise ConfigurationError(
            f"{path}: not a readable reward model checkpoint ({why}); pass a file written by "
            "asvdock train"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigurationError(f"{path}: not an asv-docking reward model")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ConfigurationError(f"{path}: checkpoint version {payload.get('version')!r} unknown")
    try:
        return _from_payload(payload, path, grid)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ConfigurationError):
            raise
        raise ConfigurationError(
            f"{path}: malformed checkpoint ({type(exc).__name__}: {exc})"
        ) from exc


def _bounded(path: Path, what: str, value: object, low: float, high: float, kind=int) -> None:
    """Raise unless ``value`` is a ``kind`` (int: not a bool; float: a finite int or float) in
    ``[low, high]``."""
    if kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        ok = ok and math.isfinite(value)
    if not ok or not low <= value <= high:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise ConfigurationError(
            f"{path}: declares {what} = {shown}; a checkpoint may declare {low:g} to {high:g}"
        )


def _check_declared_sizes(payload: dict, path: Path) -> None:
    """Check every size the checkpoint declares against the limits above, before building."""
    net, grid = payload["network"], payload["grid"]
    if not isinstance(net, dict) or not isinstance(grid, dict):
        raise ConfigurationError(f"{path}: malformed checkpoint (network and grid must be tables)")
    layers = {}
    for key, limit in (
        ("stage1_widths", MAX_LAYER_WIDTH),
        ("stage1_dilations", MAX_DILATION),
        ("stage2_widths", MAX_LAYER_WIDTH),
    ):
        value = net.get(key, ())
        if not isinstance(value, list | tuple):
            raise ConfigurationError(f"{path}: network {key} must be a list of integers")
        _bounded(path, f"the number of network {key}", len(value), 0, MAX_LAYERS)
        for item in value:
            _bounded(path, f"network {key} entry", item, 1, limit)
        layers[key] = list(value)
    n_in = 0
    for key in ("n_env_channels", "n_kin_channels"):
        value = net.get(key, 0)
        _bounded(path, f"network {key}", value, 0, MAX_LAYER_WIDTH)
        n_in += value
    # An upper bound for every variant: 3x3 convolutions from all the input channels through
    # stage 1, then 1x1 ones from stage 1's output and the kinematics through stage 2 to one.
    stage1 = [n_in, *layers["stage1_widths"]]
    stage2 = [(stage1[-1] + net.get("n_kin_channels", 0)), *layers["stage2_widths"], 1]
    weights = sum(9 * a * b + b for a, b in zip(stage1, stage1[1:], strict=False))
    weights += sum(a * b + b for a, b in zip(stage2, stage2[1:], strict=False))
    _bounded(path, "network weights (an upper bound)", weights, 0, MAX_PARAMETERS)
    _bounded(path, "grid size", grid.get("size"), 1, MAX_GRID_SIZE)
    _bounded(path, "grid subsamples", grid.get("subsamples", 1), 1, MAX_GRID_SUBSAMPLES)
    _bounded(path, "grid history_s", grid.get("history_s", 0.0), 0, MAX_HISTORY_S, float)
    _bounded(path, "horizon", payload["horizon"], 1, MAX_HORIZON)
    _bounded(path, "discount", payload["discount"], 0, 1, float)


def _from_payload(payload: dict, path: Path, grid: GridSpec | None) -> LearnedRewardModel:
    _check_declared_sizes(payload, path)
    channels = tuple(payload["channels"])
    if channels not in (channel_names(False), channel_names(True)):
        raise ConfigurationError(
            f"{path}: trained on feature channels {payload['channels']}, this code makes "
            f"{list(CHANNEL_NAMES)}, optionally followed by {list(TRAFFIC_CHANNEL_NAMES)}"
        )
    saved_grid = GridSpec(**payload["grid"])
    if grid is not None and grid != saved_grid:
        raise ConfigurationError(f"{path}: trained on {saved_grid}, asked to run on {grid}")
    net_cfg = payload["network"]
    for key in ("stage1_widths", "stage1_dilations", "stage2_widths"):
        net_cfg[key] = tuple(net_cfg[key])
    network = build_network(NetworkConfig(**net_cfg))
    try:
        network.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise ConfigurationError(
            f"{path}: weights do not fit the network ({_one_line(exc)})"
        ) from exc
    stats = payload["normaliser"]
    norm = FeatureNormaliser(tuple(stats["mean"]), tuple(stats["std"]))
    inputs = network.config.n_env_channels + network.config.n_kin_channels
    if not len(norm.mean) == len(norm.std) == len(channels) == inputs:
        raise ConfigurationError(
            f"{path}: {len(channels)} feature channels, a normaliser of {len(norm.mean)} and "
            f"{len(norm.std)} and a network of {inputs} inputs do not agree"
        )
    return LearnedRewardModel(
        network,
        norm,
        saved_grid,
        int(payload["horizon"]),
        float(payload["discount"]),
        payload.get("info"),
        # Checkpoints from before the option saw the world frame.
        str(payload.get("kinematic_frame", "world")),
    )


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _one_line(exc: BaseException, limit: int = 240) -> str:
    """``exc``'s text as one line without ANSI escape codes, cut to ``limit`` characters."""
    text = " ".join(_ANSI.sub("", str(exc)).split()) or "no message"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _plain(info: dict) -> dict:
    try:
        return json.loads(json.dumps(info, default=_json_default))
    except TypeError as exc:
        raise ConfigurationError(f"checkpoint info must be plain data: {exc}") from exc


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"not JSON-serialisable in a checkpoint's info: {type(value).__name__}")


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("asv-docking")
    except Exception:  # noqa: BLE001
        return "unknown"
