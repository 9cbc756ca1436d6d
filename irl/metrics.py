"""Distances between cell chains, in metres, batched; paired differences of two models' scores.

The distances take point sets given as padded chains: a chain shorter than the padding repeats
its last cell (as :func:`irl.mdp.pad_paths` and :func:`irl.mdp.sample_rollouts` produce), which
changes neither distance, since a repeated point adds nothing to a set.
"""

from __future__ import annotations

import numpy as np
import torch

from asv.errors import ConfigurationError


def _pairwise(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.cdist(a.to(torch.float64), b.to(torch.float64))


def hausdorff(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Hausdorff distance max(max_a min_b d, max_b min_a d).

    Parameters
    ----------
    a : (..., Na, 2) tensor
    b : (..., Nb, 2) tensor, broadcastable batch dimensions

    Returns
    -------
    (...,) tensor, in the units of the points.
    """
    d = _pairwise(a, b)
    return torch.maximum(d.min(dim=-1).values.amax(dim=-1), d.min(dim=-2).values.amax(dim=-1))


def modified_hausdorff(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Modified Hausdorff distance of Dubuisson and Jain (1994):
    max(mean_a min_b d, mean_b min_a d).

    A trailing run of repeats of a chain's last point (padding, or stays at the end) counts
    once in the means, so padding does not weigh the last cell more than the others; repeats
    elsewhere in a chain count as often as they occur.
    """
    d = _pairwise(a, b)
    return torch.maximum(
        _mean_over_distinct(d.min(dim=-1).values, a),
        _mean_over_distinct(d.min(dim=-2).values, b),
    )


def _mean_over_distinct(values: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    # A padded tail repeats the last point: count each of those once.
    repeat = torch.zeros(values.shape, dtype=torch.bool)
    # equal[k]: point k equals the last point, for k = 0..N-2. The trailing run of those (read
    # backwards from the end) repeats the last point; the last point itself always counts.
    equal = torch.all(points[..., :-1, :] == points[..., -1:, :], dim=-1)
    run = torch.flip(torch.cumprod(torch.flip(equal.to(torch.int64), [-1]), -1), [-1]).bool()
    repeat[..., :-1] = run
    weights = (~repeat).to(values.dtype)
    return (values * weights).sum(-1) / weights.sum(-1)


def paired_difference(
    a: np.ndarray,
    b: np.ndarray,
    groups: np.ndarray,
    n_boot: int = 4000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Mean of ``a - b`` over paired samples, with a bootstrap interval over groups.

    The samples of one demonstration are strongly correlated (consecutive states of one path),
    so the interval resamples whole groups with replacement (a cluster bootstrap) and takes
    the pooled mean of each draw; resampling single samples would make it several times too
    narrow.

    Parameters
    ----------
    a, b : (N,) arrays
        Two models' scores of the same samples (for example NLL per step), finite.
    groups : (N,) array
        Group of each sample (the demonstration it came from); at least two distinct ones.
    n_boot : int, default 4000
        Bootstrap draws.
    level : float, default 0.95
        Coverage of the central interval, in (0, 1).
    seed : int, default 0

    Returns
    -------
    (mean, low, high) : floats, in the scores' units; mean is ``(a - b).mean()``.
    """
    a, b, groups = np.asarray(a, np.float64), np.asarray(b, np.float64), np.asarray(groups)
    if a.ndim != 1 or a.shape != b.shape or groups.shape != a.shape:
        raise ConfigurationError(
            f"paired_difference wants three (N,) arrays, got {a.shape}, {b.shape}, {groups.shape}"
        )
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ConfigurationError("paired_difference got non-finite scores")
    if n_boot < 1 or not 0 < level < 1:
        raise ConfigurationError(f"n_boot must be >= 1 and level in (0, 1), got {n_boot}, {level}")
    ids, inverse = np.unique(groups, return_inverse=True)
    if len(ids) < 2:
        raise ConfigurationError("paired_difference needs samples of at least two groups")
    diff = a - b
    sums = np.bincount(inverse, weights=diff)
    counts = np.bincount(inverse).astype(np.float64)
    picks = np.random.default_rng(seed).integers(0, len(ids), (n_boot, len(ids)))
    boot = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    low, high = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return float(diff.mean()), float(low), float(high)
