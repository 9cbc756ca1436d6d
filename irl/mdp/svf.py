"""Expected state visitation frequency under the soft policy (log-space policy, torch)."""

from __future__ import annotations

import torch

from irl.mdp.grid import (
    _check_discount,
    _check_horizons,
    _check_log_pi,
    _push_mass,
    _start_distribution,
)

__all__ = ["expected_svf"]


def expected_svf(
    log_pi: torch.Tensor,
    start: torch.Tensor,
    horizons: torch.Tensor | int,
    discount: float = 1.0,
) -> torch.Tensor:
    """Expected (discounted) state visitation frequency of each sample's policy.

    Sample ``b`` starts from ``start[b]`` and makes ``horizons[b] = L`` moves, using
    ``pi_{L-t}`` at step ``t``; samples of different lengths share one pass (those already
    finished are masked, not looped over). Call it under ``torch.no_grad()`` in training (it is
    differentiable otherwise, but slower).

    Parameters
    ----------
    log_pi : torch.Tensor, shape (B, K + 1, A, H, W)
        From ``soft_value_iteration``.
    start : torch.Tensor
        Either (B, 2) integer ``(row, col)`` start cells or a (B, H, W) float initial
        distribution (non-negative, sums to 1).
    horizons : torch.Tensor of shape (B,) long, or int
        Number of moves ``L_b``, each in ``[0, K]``.
    discount : float
        ``gamma`` in (0, 1]; must be the one used in the value iteration.

    Returns
    -------
    torch.Tensor, shape (B, H, W), dtype of ``log_pi``
        ``sum_{t=0}^{L_b} gamma^t D_t``; each map sums to ``sum_{t=0}^{L_b} gamma^t``.
    """
    _check_log_pi(log_pi)
    discount = _check_discount(discount)
    batch, kp1, _, h, w = log_pi.shape
    hor = _check_horizons(horizons, batch, kp1 - 1).to(log_pi.device)
    d = _start_distribution(start, batch, h, w, log_pi.dtype).to(log_pi.device)
    mu = d.clone()
    differentiable = torch.is_grad_enabled() and log_pi.requires_grad
    bidx = torch.arange(batch, device=log_pi.device)
    n_steps = int(hor.max()) if batch else 0
    for t in range(n_steps):
        k = hor - t  # time-to-go of each sample at step t
        active = (k >= 1).view(batch, 1, 1)
        lp = log_pi[bidx, k.clamp(min=0)]  # (B, A, H, W), a copy
        if differentiable:
            flow = lp.exp() * d.unsqueeze(1)
        else:  # in place on the copy; exp(-inf) = 0 exactly
            flow = lp.exp_().mul_(d.unsqueeze(1))
        d = torch.where(active, _push_mass(flow), d)
        # Finished samples keep their last D but add nothing more to mu.
        weight = active.to(d.dtype) * discount ** (t + 1)
        mu = mu + d * weight if differentiable else mu.add_(d * weight)
    return mu
