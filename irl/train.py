"""MEDIRL training and evaluation of reward models on the demonstration dataset.

Training (Wulfmeier et al. 2015; Zhang et al. 2018): for a batch of samples the network gives
reward maps r; soft value iteration gives the maximum-entropy policy; the expected state
visitation E[mu] from each sample's start cell over its demonstration's horizon is compared
with the demonstration's own visitation mu_D, and ``r.backward(-(mu_D - E[mu]))`` sends the
MEDIRL gradient into the network (the gradient of the demonstrations' negative
log-likelihood). Adam with weight decay. The training demonstrations are split by
demonstration into a fitting part and a validation part; the checkpoint kept is the one with
the best validation NLL per step. The test split is only ever used by :func:`evaluate`.

Evaluation: NLL per step of the held-out chains under each model's policy, and the Hausdorff
and modified Hausdorff distances (m) between policy rollouts from the start cell and the
demonstration chain, averaged over rollouts and samples.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from asv.errors import ConfigurationError
from asv.features import (
    FeatureNormaliser,
    GridSpec,
    channel_names,
    check_kinematic_frame,
    encode_kinematics,
    rotate_velocity,
    to_network_order,
)
from irl.mdp import (
    demo_log_likelihood,
    demo_log_likelihood_exp,
    demo_svf,
    expected_svf_exp,
    pad_paths,
    sample_rollouts,
    soft_value_iteration,
    soft_values_exp,
)
from irl.metrics import hausdorff, modified_hausdorff
from irl.model import HandcraftedRewardModel, HandcraftedWeights, LearnedRewardModel, RewardModel
from irl.network import NetworkConfig, build_network, drop_environment
from irl.samples import SampleConfig, SampleSet


@dataclass(frozen=True)
class TrainConfig:
    """MEDIRL training settings (defaults: the shipped model)."""

    network: NetworkConfig = NetworkConfig(
        stage1_widths=(32, 32, 32, 16), stage2_widths=(32, 32)
    )  # half Zhang's widths: 3x faster on a 2-core CPU (see docs/irl.md)
    grid: GridSpec = GridSpec()
    samples: SampleConfig = SampleConfig(every_s=3.0)
    epochs: int = 4
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    drop_env_p: float = 0.3  # Zhang's augmentation: environment channels replaced by constants
    # How the network sees the velocity (asv.features.encode_kinematics), stored in the model.
    kinematic_frame: str = "world"
    # Velocity augmentations against "keep going" (the target stays the expert's own path):
    # the velocity of a sample rotated by a uniform random angle, or set to zero (at rest).
    rotate_velocity_p: float = 0.0
    drop_kinematics_p: float = 0.0
    val_fraction: float = 0.1  # of the training demonstrations, held out for model selection
    discount: float = 1.0
    seed: int = 0
    val_every: int = 0  # batches between validations; 0 = once per epoch
    # Read the traffic channels (asv.features.TRAFFIC_CHANNEL_NAMES): network.n_env_channels
    # then counts them too (7).
    traffic_channels: bool = False

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "val_every", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigurationError(f"TrainConfig.{name} must be an integer, got {value!r}")
        if self.val_every < 0 or self.seed < 0:
            raise ConfigurationError(
                f"TrainConfig.val_every and seed must be >= 0, got {self.val_every}, {self.seed}"
            )
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.weight_decay < 0:
            raise ConfigurationError(
                f"epochs, batch_size, lr must be positive and weight_decay >= 0; got "
                f"{self.epochs}, {self.batch_size}, {self.lr}, {self.weight_decay}"
            )
        if not 0 < self.val_fraction < 1 or not 0 <= self.drop_env_p <= 1:
            raise ConfigurationError("val_fraction must be in (0, 1) and drop_env_p in [0, 1]")
        for name in ("rotate_velocity_p", "drop_kinematics_p"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ConfigurationError(f"TrainConfig.{name} must be in [0, 1], got {value!r}")
        check_kinematic_frame(self.kinematic_frame)
        channels = len(channel_names(self.traffic_channels))
        if self.network.n_channels != channels:
            raise ConfigurationError(
                f"the network takes {self.network.n_channels} channels, the features with"
                f"{'' if self.traffic_channels else 'out'} traffic are {channels}"
            )


@dataclass(frozen=True)
class Batch:
    features: np.ndarray  # (B, C, H, W) raw (world frame, not normalised)
    paths: torch.Tensor  # (B, Lmax + 1, 2) long
    lengths: torch.Tensor  # (B,) long


def split_by_demo(samples: SampleSet, fraction: float, seed: int) -> tuple[SampleSet, SampleSet]:
    """(fit, validation) parts holding whole demonstrations, drawn with ``seed``."""
    demos = np.unique(samples.demo_index)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(fraction * len(demos))))
    val_demos = set(rng.choice(demos, n_val, replace=False).tolist())
    is_val = np.array([d in val_demos for d in samples.demo_index])
    return samples.subset(~is_val), samples.subset(is_val)


def make_batches(samples: SampleSet, batch_size: int, order: np.ndarray):
    """Yield :class:`Batch` objects over ``samples`` in ``order``."""
    for start in range(0, len(order), batch_size):
        idx = order[start : start + batch_size]
        paths, lengths = pad_paths([samples.paths[i] for i in idx])
        yield Batch(samples.features[idx], paths, lengths)


def augment_kinematics(
    features: np.ndarray, config: TrainConfig, rng: np.random.Generator
) -> np.ndarray:
    """Raw features (B, C, H, W) with the velocity augmentations of ``config`` applied.

    With probability ``rotate_velocity_p`` a sample's velocity (vx, vy) is rotated by an angle
    uniform in [0, 2 pi); with probability ``drop_kinematics_p`` its velocity and yaw rate are
    set to zero. Both keep the sample's target, the expert's own path, so the network learns
    that the vessel's momentum alone does not say where to go. Nothing is drawn for a
    probability of 0, so the default settings leave ``rng`` (and the training) as before.
    """
    batch = len(features)
    if config.rotate_velocity_p > 0:
        turn = rng.random(batch) < config.rotate_velocity_p
        angle = np.where(turn, rng.uniform(0.0, 2 * np.pi, batch), 0.0)
        features = rotate_velocity(features, angle)
    if config.drop_kinematics_p > 0:
        drop = rng.random(batch) < config.drop_kinematics_p
        features = np.array(features, dtype=np.float32, copy=True)
        features[drop, 4:7] = 0.0
    return features


def batch_nll(reward: torch.Tensor, batch: Batch, discount: float) -> torch.Tensor:
    """NLL per step of each sample's chain, (B,), float64 (exp-space values)."""
    values = soft_values_exp(reward, int(batch.lengths.max()), discount)
    ll = demo_log_likelihood_exp(values, reward, batch.paths, batch.lengths)
    return -ll / batch.lengths.clamp_min(1)


def train(
    fit: SampleSet,
    val: SampleSet,
    config: TrainConfig,
    progress: bool = True,
) -> tuple[LearnedRewardModel, dict]:
    """Train a reward network by MEDIRL; returns the best-on-validation model and a history.

    Parameters
    ----------
    fit, val : SampleSet
        Samples to fit on and to select the checkpoint by (whole demonstrations apart).
    config : TrainConfig
    progress : bool
        Show a tqdm bar over batches.
    """
    from tqdm import tqdm

    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    aug_rng = np.random.default_rng([config.seed, 1])  # apart from the batch order's stream
    normaliser = FeatureNormaliser.fit(
        encode_kinematics(fit.features, config.grid, config.kinematic_frame)
    )
    network = build_network(config.network)
    model = LearnedRewardModel(
        network,
        normaliser,
        config.grid,
        config.samples.max_horizon,
        config.discount,
        kinematic_frame=config.kinematic_frame,
    )
    opt = torch.optim.Adam(network.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    history: dict[str, list] = {"epoch": [], "batch": [], "train_nll": [], "val_nll": []}
    best = (math.inf, None, -1)
    n_batches = math.ceil(len(fit) / config.batch_size)
    val_every = config.val_every or n_batches
    start = time.perf_counter()
    bar = tqdm(
        total=config.epochs * n_batches,
        desc=f"MEDIRL {config.network.variant}",
        unit="batch",
        disable=not progress,
    )
    step = 0
    running = []
    for epoch in range(config.epochs):
        network.train()
        order = rng.permutation(len(fit))
        for batch in make_batches(fit, config.batch_size, order):
            running.append(_medirl_step(network, normaliser, batch, config, opt, aug_rng, gen))
            step += 1
            bar.update()
            if step % val_every == 0 or step == config.epochs * n_batches:
                val_nll = mean_nll(model, val)
                history["epoch"].append(epoch)
                history["batch"].append(step)
                history["train_nll"].append(float(np.mean(running)))
                history["val_nll"].append(val_nll)
                running = []
                bar.set_postfix(val_nll=f"{val_nll:.3f}")
                if val_nll < best[0]:
                    state = {k: v.detach().clone() for k, v in network.state_dict().items()}
                    best = (val_nll, state, step)
                network.train()
    bar.close()
    network.load_state_dict(best[1])
    info = {
        "train_config": _config_dict(config),
        "best_val_nll": best[0],
        "best_batch": best[2],
        "history": history,
        "train_seconds": time.perf_counter() - start,
        "n_fit_samples": len(fit),
        "n_val_samples": len(val),
    }
    model.network.eval()
    model.info = info
    return model, info


def _medirl_step(network, normaliser, batch, config: TrainConfig, opt, aug_rng, gen) -> float:
    """One MaxEnt IRL gradient step on ``batch``: the reward's gradient is the demonstrated
    minus the expected state visitation; returns the batch's mean NLL per step."""
    raw = augment_kinematics(batch.features, config, aug_rng)
    raw = encode_kinematics(raw, config.grid, config.kinematic_frame)
    x = torch.from_numpy(to_network_order(normaliser.apply(raw)))
    if config.drop_env_p > 0:
        x = drop_environment(x, config.network.n_env_channels, config.drop_env_p, gen)
    reward = network(x)
    with torch.no_grad():
        # The exp-space form of the soft value and SVF (docs/irl.md, "Speed"): the same
        # recursion as soft_value_iteration + expected_svf, several times faster.
        values = soft_values_exp(reward, int(batch.lengths.max()), config.discount)
        mu_e = expected_svf_exp(values, batch.paths[:, 0], batch.lengths).to(reward.dtype)
        mu_d = demo_svf(batch.paths, reward.shape[1:], config.discount, batch.lengths)
        nll = -demo_log_likelihood_exp(values, reward, batch.paths, batch.lengths)
    opt.zero_grad()
    reward.backward(-(mu_d - mu_e) / len(batch.lengths))
    opt.step()
    return float((nll / batch.lengths).mean())


@torch.no_grad()
def mean_nll(model: LearnedRewardModel, samples: SampleSet) -> float:
    """Mean NLL per step of ``samples`` under the model's policy (puts it in eval mode)."""
    model.network.eval()
    total, count = 0.0, 0
    order = np.arange(len(samples))
    for batch in make_batches(samples, 64, order):
        nll = batch_nll(model.reward_maps(batch.features), batch, model.discount)
        total += float(nll.sum())
        count += len(nll)
    return total / max(count, 1)


def _config_dict(config: TrainConfig) -> dict:
    return dataclasses.asdict(config)


# ---------------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class EvalConfig:
    rollouts: int = 20  # policy rollouts per sample for the Hausdorff distances
    batch_size: int = 64
    seed: int = 0


#: The per-sample scores of :func:`sample_scores`, lower is better for each.
SCORES = ("nll_per_step", "hausdorff_m", "modified_hausdorff_m")


@torch.no_grad()
def sample_scores(
    model: RewardModel, samples: SampleSet, config: EvalConfig | None = None
) -> dict[str, np.ndarray]:
    """NLL per step, Hausdorff and modified Hausdorff distance (m) of every sample.

    Distances compare each sampled rollout (same start cell and horizon as the demonstration)
    with the demonstration chain, using cell centres, averaged over the rollouts.

    Returns
    -------
    dict of (N,) float64 arrays: ``nll_per_step``, ``hausdorff_m``, ``modified_hausdorff_m``.
    """
    config = config or EvalConfig()
    gen = torch.Generator().manual_seed(config.seed)
    res = model.grid.resolution
    nll_all, hd_all, mhd_all = [], [], []
    for start in range(0, len(samples), config.batch_size):
        idx = np.arange(start, min(start + config.batch_size, len(samples)))
        paths, lengths = pad_paths([samples.paths[i] for i in idx])
        reward = model.reward_maps(samples.features[idx]).to(torch.float64)
        _, log_pi = soft_value_iteration(reward, int(lengths.max()), model.discount)
        ll = demo_log_likelihood(log_pi, paths, lengths)
        nll_all.append((-ll / lengths).numpy())
        rollouts = sample_rollouts(log_pi, paths[:, 0], lengths, config.rollouts, gen)
        demo_pts = (paths.to(torch.float64) * res)[:, None]  # (B, 1, L+1, 2), metres
        roll_pts = rollouts.to(torch.float64) * res  # (B, n, L+1, 2)
        hd_all.append(hausdorff(roll_pts, demo_pts).mean(-1).numpy())
        mhd_all.append(modified_hausdorff(roll_pts, demo_pts).mean(-1).numpy())
    return {
        name: np.concatenate(v).astype(np.float64)
        for name, v in zip(SCORES, (nll_all, hd_all, mhd_all), strict=True)
    }


def evaluate_model(
    model: RewardModel, samples: SampleSet, config: EvalConfig | None = None
) -> dict[str, float]:
    """Means over ``samples`` of :func:`sample_scores` (NLL per step, Hausdorff distances, m)."""
    return score_means(sample_scores(model, samples, config))


def score_means(scores: dict[str, np.ndarray]) -> dict[str, float]:
    """The table row of per-sample ``scores``: each score's mean, and ``n_samples``."""
    n = len(scores[SCORES[0]])
    return {name: float(scores[name].mean()) for name in SCORES} | {"n_samples": n}


def tune_handcrafted(
    samples: SampleSet, grid: GridSpec, horizon: int, discount: float = 1.0
) -> tuple[HandcraftedRewardModel, dict]:
    """Pick the hand-crafted reward's weights by NLL on ``samples`` (a validation part).

    A coarse grid over the goal and obstacle weights; the same selection rule the learned
    models get (best validation NLL), so the comparison is fair.
    """
    best = (math.inf, None)
    table = []
    for goal, obstacle in itertools.product((1.0, 3.0, 10.0, 30.0), (0.0, 3.0, 10.0, 30.0)):
        model = HandcraftedRewardModel(grid, horizon, discount, HandcraftedWeights(goal, obstacle))
        nll = evaluate_model(model, samples, EvalConfig(rollouts=1))["nll_per_step"]
        table.append({"goal": goal, "obstacle": obstacle, "val_nll": nll})
        if nll < best[0]:
            best = (nll, model)
    return best[1], {"grid_search": table, "best_val_nll": best[0]}
