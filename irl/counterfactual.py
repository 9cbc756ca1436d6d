"""Counterfactual velocity test: does a reward model follow the task or the vessel's own motion?

On held-out states (samples of demonstrations), the vessel's velocity is rotated by a fixed
angle, everything else kept, and we measure how far the direction in which the model's soft
value leads away from the vessel turns from the direction the expert actually went. A reward
that learned the task leads where the expert goes whatever the vessel's velocity; one that
learned "keep going" turns with the velocity (today's shipped model turns by about the rotation).

Definitions (all directions in the grid's world-aligned frame, x = column, y = row, metres):

* **Ascent direction** of the soft value at the vessel: the mean displacement of the model's
  maximum-entropy policy over its first ``moves`` moves from the vessel's cell, i.e. the centroid
  of the expected visitation ``sum_{t=0}^{n} D_t`` minus the start cell, with ``pi_{K-t}`` at
  step t (``K`` the model's horizon, the value the NMPC uses as cost-to-go). The policy is
  ``pi_k(a|s) ~ exp(r(s) + V_{k-1}(s'))``, so this is the soft-greedy ascent of the value: a
  finite-difference gradient of ``V`` would use two cells per axis and the value's arbitrary
  scale, whereas the policy weighs all eight neighbours by how much better they are, and
  ``moves`` > 1 averages over ripples of one cell. With ``moves = 10`` it looks as far ahead
  (about 1 m) as the expert direction below.
* **Expert direction**: from the sample's first chain cell to the first cell of its
  demonstration chain whose path length along the chain reaches ``lookahead_m`` (or the chain's
  last cell when it is shorter). Samples whose expert displacement is under ``min_expert_m``
  (docked, or about to stop) have no direction and are left out (counted), and so are samples
  whose speed is under ``min_speed`` (m/s, default 0.1): rotating a velocity of nearly zero
  tests nothing, and more than half of the demonstration states are that slow (median speed
  0.07 m/s on the paper family's test split: at the spawn, braking, in the bay), which would
  hide the effect in the median.
* **Turn**: the unsigned angle between the two, in degrees, ``[0, 180]``; 90 (no information)
  where the policy does not move on average.
* **Rotation**: the world-frame velocity ``(vx, vy)`` (feature channels 4 and 5) rotated
  counter-clockwise by the angle; the yaw rate is kept. Models see the rotated velocity through
  their own kinematic encoding, so the test means the same for every feature frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from asv.errors import ConfigurationError
from asv.features import rotate_velocity
from irl.mdp import expected_svf, pad_paths, soft_value_iteration
from irl.samples import SampleSet

#: Feature channels of the world-frame velocity (vx, vy), as made by asv.features.feature_maps.
VX, VY = 4, 5
__all__ = [
    "CounterfactualConfig",
    "rotate_velocity",
    "expert_directions",
    "ascent_directions",
    "turn_angles",
    "counterfactual_turns",
    "summarise_turns",
    "evaluate_counterfactual",
]


@dataclass(frozen=True)
class CounterfactualConfig:
    """Settings of the counterfactual velocity test (see the module docstring)."""

    rotations_deg: tuple[float, ...] = (0.0, 90.0, -90.0, 180.0)
    moves: int = 10  # policy moves averaged for the ascent direction (about 1 m)
    lookahead_m: float = 1.0  # path length ahead that gives the expert's direction
    min_expert_m: float = 0.3  # samples whose expert moves less than this are left out
    min_speed: float = 0.1  # m/s; slower samples are left out (a rotation changes little)
    batch_size: int = 64

    def __post_init__(self) -> None:
        if isinstance(self.moves, bool) or not isinstance(self.moves, int) or self.moves < 1:
            raise ConfigurationError(f"moves must be an integer >= 1, got {self.moves!r}")
        if not self.rotations_deg or not all(math.isfinite(a) for a in self.rotations_deg):
            raise ConfigurationError(f"rotations_deg must be finite angles: {self.rotations_deg}")
        if not (self.lookahead_m > 0 and 0 <= self.min_expert_m <= self.lookahead_m):
            raise ConfigurationError(
                f"need lookahead_m > 0 and 0 <= min_expert_m <= lookahead_m, got "
                f"{self.lookahead_m}, {self.min_expert_m}"
            )
        if not (math.isfinite(self.min_speed) and self.min_speed >= 0):
            raise ConfigurationError(f"min_speed must be >= 0 m/s, got {self.min_speed!r}")


def cells_to_xy(cells: np.ndarray, resolution: float) -> np.ndarray:
    """(..., 2) (row, col) cells to (..., 2) (x, y) metres on the world-aligned grid."""
    cells = np.asarray(cells, dtype=np.float64)
    return cells[..., ::-1] * resolution


def expert_directions(paths: list[np.ndarray], resolution: float, lookahead_m: float) -> np.ndarray:
    """Displacement (N, 2) (x, y) m from each chain's first cell to its cell ``lookahead_m``
    of path length ahead (the last cell when the chain is shorter)."""
    out = np.zeros((len(paths), 2))
    for n, path in enumerate(paths):
        xy = cells_to_xy(np.asarray(path), resolution)
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        reach = np.flatnonzero(along >= lookahead_m - 1e-9)
        k = int(reach[0]) if len(reach) else len(xy) - 1
        out[n] = xy[k] - xy[0]
    return out


def ascent_directions(
    reward: torch.Tensor, start: torch.Tensor, horizon: int, moves: int, discount: float
) -> np.ndarray:
    """Mean displacement (B, 2) in cells (x = column, y = row) of the soft-optimal policy over
    its first ``moves`` moves from ``start`` (B, 2) (row, col), using ``pi_{K-t}`` at step t.

    The value iteration runs to the full ``horizon`` K so the first move sees the value the
    model uses as cost-to-go; the slice ``log_pi[:, K - moves:]`` re-indexes time-to-go so that
    :func:`irl.mdp.expected_svf` with ``moves`` steps uses ``pi_K, pi_{K-1}, ...``.
    """
    moves = min(moves, horizon)
    _, log_pi = soft_value_iteration(reward, horizon, discount)
    svf = expected_svf(log_pi[:, horizon - moves :], start, moves, discount)
    h, w = reward.shape[-2:]
    rows = torch.arange(h, dtype=svf.dtype)[:, None]
    cols = torch.arange(w, dtype=svf.dtype)[None, :]
    mass = svf.sum((1, 2))
    mean_row = (svf * rows).sum((1, 2)) / mass
    mean_col = (svf * cols).sum((1, 2)) / mass
    d = torch.stack([mean_col - start[:, 1], mean_row - start[:, 0]], dim=1)
    return d.numpy().astype(np.float64)


def turn_angles(a: np.ndarray, b: np.ndarray, tiny: float = 1e-9) -> np.ndarray:
    """Unsigned angle (N,) in degrees between (N, 2) vectors; 90 where ``a`` is (near) zero."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = np.sum(a * b, axis=1)
    angle = np.degrees(np.arctan2(np.abs(cross), dot))
    return np.where(np.linalg.norm(a, axis=1) > tiny, angle, 90.0)


@torch.no_grad()
def counterfactual_turns(
    model, samples: SampleSet, config: CounterfactualConfig | None = None
) -> dict[float, np.ndarray]:
    """Turn (degrees) of each usable sample for every rotation of ``config``.

    Parameters
    ----------
    model : irl.model.RewardModel
        Anything with ``grid``, ``horizon``, ``discount`` and ``reward_maps(raw features)``.
    samples : SampleSet
    config : CounterfactualConfig, optional

    Returns
    -------
    {rotation_deg: (M,) array}, M the samples whose expert moves at least ``min_expert_m`` and
    whose speed is at least ``min_speed``.
    """
    config = config or CounterfactualConfig()
    res = model.grid.resolution
    expert = expert_directions(samples.paths, res, config.lookahead_m)
    # The velocity channels are uniform over the grid: one cell gives the vessel's velocity.
    speed = np.hypot(samples.features[:, VX, 0, 0], samples.features[:, VY, 0, 0])
    moving = np.linalg.norm(expert, axis=1) >= config.min_expert_m
    keep = np.flatnonzero(moving & (speed >= config.min_speed))
    turns: dict[float, list[np.ndarray]] = {float(a): [] for a in config.rotations_deg}
    for start in range(0, len(keep), config.batch_size):
        idx = keep[start : start + config.batch_size]
        cells, _ = pad_paths([samples.paths[i] for i in idx])
        start_cells = cells[:, 0]
        for angle in turns:
            feats = rotate_velocity(samples.features[idx], math.radians(angle))
            reward = model.reward_maps(feats).to(torch.float64)
            ascent = ascent_directions(
                reward, start_cells, model.horizon, config.moves, model.discount
            )
            turns[angle].append(turn_angles(ascent, expert[idx]))
    return {a: np.concatenate(v) if v else np.zeros(0) for a, v in turns.items()}


def summarise_turns(turns: dict[float, np.ndarray], n_samples: int) -> dict:
    """Median and 90th percentile (degrees) per rotation, plus sample counts (JSON-ready)."""
    out: dict = {"rotations": {}}
    n_used = 0
    for angle, values in turns.items():
        n_used = len(values)
        med, p90 = np.percentile(values, [50, 90]) if len(values) else (math.nan, math.nan)
        out["rotations"][f"{angle:g}"] = {"median_deg": float(med), "p90_deg": float(p90)}
    out["n_samples"] = n_used
    out["n_left_out"] = n_samples - n_used
    return out


def evaluate_counterfactual(
    model, samples: SampleSet, config: CounterfactualConfig | None = None
) -> dict:
    """:func:`counterfactual_turns` summarised by :func:`summarise_turns`."""
    return summarise_turns(counterfactual_turns(model, samples, config), len(samples))
