"""Rollouts of the soft policy (chains of cells), for the Hausdorff and likelihood
scores."""

from __future__ import annotations

import torch

from asv.errors import ConfigurationError
from irl.mdp.grid import ACTIONS, STAY, _check_horizons, _check_log_pi, _start_distribution

__all__ = ["sample_rollouts"]


def sample_rollouts(
    log_pi: torch.Tensor,
    start: torch.Tensor,
    horizons: torch.Tensor | int,
    n: int,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Sample cell chains from each sample's time-to-go policy (e.g. for Hausdorff metrics).

    Parameters
    ----------
    log_pi : torch.Tensor, shape (B, K + 1, A, H, W)
    start : torch.Tensor
        (B, 2) integer start cells, or a (B, H, W) float initial distribution (then each
        rollout draws its own start cell).
    horizons : torch.Tensor of shape (B,) long, or int
        Number of moves ``L_b <= K``.
    n : int
        Rollouts per sample.
    generator : torch.Generator, optional
        Source of randomness (seed it for reproducible rollouts).

    Returns
    -------
    torch.Tensor, long, shape (B, n, Lmax + 1, 2)
        ``(row, col)`` cells, ``Lmax = max(horizons)``; after its own ``L_b`` moves a chain
        repeats its last cell.
    """
    _check_log_pi(log_pi)
    batch, kp1, n_act, h, w = log_pi.shape
    n = int(n)
    if n < 1:
        raise ConfigurationError(f"n must be >= 1, got {n}")
    hor = _check_horizons(horizons, batch, kp1 - 1)
    dev = log_pi.device
    if start.is_floating_point():
        d0 = _start_distribution(start, batch, h, w, torch.float64)
        flat = torch.multinomial(d0.view(batch, -1), n, replacement=True, generator=generator)
        cur = torch.stack([flat // w, flat % w], -1)
    else:
        _start_distribution(start, batch, h, w, torch.float64)  # validates shape and range
        cur = start.long().view(batch, 1, 2).expand(batch, n, 2).clone()
    cur = cur.to(dev)
    offsets = torch.tensor(ACTIONS, dtype=torch.long, device=dev)
    bidx = torch.arange(batch, device=dev)[:, None].expand(batch, n)
    n_steps = int(hor.max())
    chain = [cur]
    hor = hor.to(dev)
    for t in range(n_steps):
        k = (hor - t).clamp(min=0)[:, None].expand(batch, n)
        probs = log_pi[bidx, k, :, cur[..., 0], cur[..., 1]].exp()  # (B, n, A)
        act = torch.multinomial(probs.reshape(-1, n_act), 1, generator=generator).view(batch, n)
        # Finished samples stay put (their step t is past their horizon).
        act = torch.where(k >= 1, act, STAY)
        cur = cur + offsets[act]
        chain.append(cur)
    return torch.stack(chain, 2)
