"""Distances between cell chains, in metres, batched.

Both take point sets given as padded chains: a chain shorter than the padding repeats its last
cell (as :func:`irl.mdp.pad_paths` and :func:`irl.mdp.sample_rollouts` produce), which changes
neither distance, since a repeated point adds nothing to a set.
"""

from __future__ import annotations

import torch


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
