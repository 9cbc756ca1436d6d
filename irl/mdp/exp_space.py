"""The same recursion in exp space (the training path): values, expected visitation and
the demonstration log-likelihood, several times faster than the log-space form."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from asv.errors import ConfigurationError
from irl.mdp.demonstrations import _as_padded
from irl.mdp.grid import (
    _EXP_FLOOR,
    PathsLike,
    _check_horizons,
    _check_value_inputs,
    _start_distribution,
)

__all__ = ["ExpValues", "soft_values_exp", "expected_svf_exp", "demo_log_likelihood_exp"]


@dataclass(frozen=True)
class ExpValues:
    """Soft values of :func:`soft_value_iteration` in exp space, float64.

    ``V_k = log(z[:, k]) + log_scale[:, k]``, with ``z`` rescaled to a maximum of 1 for every
    map and time-to-go. ``e = exp(r - max r)`` and ``step_max[:, k]`` (the maximum of the
    unscaled backup ``e * box(z_{k-1}^gamma)``, 1 for ``k = 0``) are what the policy needs:
    ``pi_k(a|s) = e(s) z_{k-1}(s')^gamma / (z_k(s) step_max_k)``.
    """

    z: torch.Tensor  # (B, K + 1, H, W) float64, in [floor, 1]
    log_scale: torch.Tensor  # (B, K + 1) float64
    step_max: torch.Tensor  # (B, K + 1) float64
    e: torch.Tensor  # (B, H, W) float64, exp(r - max r)
    discount: float

    def values(self) -> torch.Tensor:
        """``V`` (B, K + 1, H, W), float64, as :func:`soft_value_iteration`'s first output."""
        return torch.log(self.z) + self.log_scale[..., None, None]


def _band(n: int) -> torch.Tensor:
    """(n, n) float64 tridiagonal ones: the 3-cell box sum along one axis, truncated at the
    edges, which is exactly "a move off the grid is invalid"."""
    idx = torch.arange(n)
    return ((idx[:, None] - idx[None, :]).abs() <= 1).to(torch.float64)


def soft_values_exp(reward: torch.Tensor, max_horizon: int, discount: float = 1.0) -> ExpValues:
    """:func:`soft_value_iteration`'s values in exp space: two small matrix products a backup.

    With ``Z = exp(V - c)`` the log-sum-exp over the stay move and the 8 neighbours is the
    separable box sum ``T_H Z T_W`` (``T`` tridiagonal ones), as in :func:`soft_value_last`;
    after every backup each map is rescaled to a maximum of 1 (the scale goes to
    ``log_scale``), and ``Z`` is floored at 1e-300, so nothing overflows whatever ``K`` and the
    reward's magnitude. The computation runs in float64: a cell more than about 690 nats below
    the best cell of its map gets the floor (in float32 the limit would be 85 nats, less than
    the trained models' value maps span). No gradient (MEDIRL does not differentiate through
    the value iteration).

    Parameters
    ----------
    reward : (B, H, W) float tensor
    max_horizon : int
        ``K >= 0``.
    discount : float
        ``gamma`` in (0, 1].

    Returns
    -------
    ExpValues
    """
    max_horizon, discount = _check_value_inputs(reward, max_horizon, discount)
    r = reward.detach().to(torch.float64)
    batch, h, w = r.shape
    t_h, t_w = _band(h), _band(w)
    r_max = r.amax((1, 2))
    e = torch.exp(r - r_max[:, None, None])
    z = r.new_empty(batch, max_horizon + 1, h, w)
    log_scale = r.new_empty(batch, max_horizon + 1)
    step_max = r.new_ones(batch, max_horizon + 1)
    z[:, 0], log_scale[:, 0] = e, r_max
    floor = _EXP_FLOOR[np.float64]
    for k in range(1, max_horizon + 1):
        prev = z[:, k - 1] if discount == 1.0 else z[:, k - 1] ** discount
        u = e * (t_h @ prev @ t_w)
        m = u.amax((1, 2))
        z[:, k] = (u / m[:, None, None]).clamp_(min=floor)
        step_max[:, k] = m
        log_scale[:, k] = r_max + discount * log_scale[:, k - 1] + torch.log(m)
    return ExpValues(z, log_scale, step_max, e, discount)


def expected_svf_exp(
    ev: ExpValues, start: torch.Tensor, horizons: torch.Tensor | int
) -> torch.Tensor:
    """:func:`expected_svf` from :func:`soft_values_exp`, without the (B, K+1, A, H, W) policy.

    One step moves the mass ``D`` with the box sum as well::

        D_{t+1} = z_{k-1}^gamma * (T_H (D * e / z_k) T_W) / step_max_k,     k = L - t

    which is ``sum_a D(s) pi_k(a|s)`` moved by ``a`` (the box is symmetric: ``s'`` is a
    neighbour of ``s`` exactly when ``s`` is one of ``s'``).

    Parameters
    ----------
    ev : ExpValues
    start : (B, 2) integer cells or (B, H, W) distributions
    horizons : (B,) long tensor or int, each in ``[0, K]``

    Returns
    -------
    (B, H, W) float64 tensor: ``sum_{t=0}^{L_b} gamma^t D_t``.
    """
    batch, kp1, h, w = ev.z.shape
    hor = _check_horizons(horizons, batch, kp1 - 1)
    d = _start_distribution(start, batch, h, w, torch.float64)
    mu = d.clone()
    t_h, t_w = _band(h), _band(w)
    bidx = torch.arange(batch)
    for t in range(int(hor.max()) if batch else 0):
        k = (hor - t).clamp(min=1)
        active = (hor - t >= 1).view(batch, 1, 1)
        nxt = ev.z[bidx, k - 1]
        if ev.discount != 1.0:
            nxt = nxt**ev.discount
        moved = nxt * (t_h @ (d * ev.e / ev.z[bidx, k]) @ t_w)
        d = torch.where(active, moved / ev.step_max[bidx, k].view(batch, 1, 1), d)
        mu += d * (active.to(d.dtype) * ev.discount ** (t + 1))
    return mu


def demo_log_likelihood_exp(
    ev: ExpValues, reward: torch.Tensor, paths: PathsLike, lengths: torch.Tensor | None = None
) -> torch.Tensor:
    """:func:`demo_log_likelihood` from the values alone (float64):
    ``log pi_k(a_t|c_t) = r(c_t) + gamma V_{k-1}(c_{t+1}) - V_k(c_t)``, ``k = L - t``."""
    batch, kp1, h, w = ev.z.shape
    cells, lengths = _as_padded(paths, lengths, (h, w))
    if cells.shape[0] != batch:
        raise ConfigurationError(f"{cells.shape[0]} paths for a value batch of {batch}")
    _check_horizons(lengths, batch, kp1 - 1)
    lmax = cells.shape[1] - 1
    t_idx = torch.arange(lmax)
    in_move = t_idx[None, :] < lengths[:, None]
    k = (lengths[:, None] - t_idx[None, :]).clamp(min=1)
    bidx = torch.arange(batch)[:, None].expand(-1, lmax)
    src, dst = cells[:, :-1], cells[:, 1:]
    values = ev.values()
    r = reward.detach().to(torch.float64)[bidx, src[..., 0], src[..., 1]]
    v_here = values[bidx, k, src[..., 0], src[..., 1]]
    v_next = values[bidx, k - 1, dst[..., 0], dst[..., 1]]
    lp = r + ev.discount * v_next - v_here
    return torch.where(in_move, lp, torch.zeros((), dtype=lp.dtype)).sum(1)
