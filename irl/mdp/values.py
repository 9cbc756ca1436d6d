"""Soft value iteration in log space: the policy's backup (torch, batched, differentiable)
and ``V_K`` alone (numpy, exp space) for the NMPC's value map."""

from __future__ import annotations

import numpy as np
import torch

from asv.errors import ConfigurationError
from irl.mdp.grid import (
    _EXP_FLOOR,
    N_ACTIONS,
    _check_discount,
    _check_value_inputs,
    _neighbour_values,
    _valid_mask_hw,
)

__all__ = ["soft_value_iteration", "soft_value_last"]


def _soft_backup(
    v_prev: torch.Tensor, r_a: torch.Tensor, neg_mask: torch.Tensor, discount: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The log-space soft backup, written once: ``Q_k = r + gamma V_{k-1}(s'(s, a))`` (+ the
    0 / -inf mask of invalid moves), (B, A, H, W), and ``V_k = logsumexp_a Q_k``, (B, H, W).

    Out of place when autograd records it; in place on the fresh neighbour tensor otherwise
    (the same sums: IEEE addition commutes), which saves most temporaries.
    """
    q = _neighbour_values(v_prev)
    if torch.is_grad_enabled() and q.requires_grad:
        q = discount * q + r_a + neg_mask
    else:
        if discount != 1.0:
            q.mul_(discount)
        q.add_(r_a).add_(neg_mask)
    return q, torch.logsumexp(q, dim=1)


def soft_value_iteration(
    reward: torch.Tensor, max_horizon: int, discount: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Finite-horizon soft (maximum causal entropy) value iteration, indexed by time-to-go.

    Differentiable in ``reward`` (autograd works), though MEDIRL training does not need it.

    Parameters
    ----------
    reward : torch.Tensor, shape (B, H, W), float
        State reward ``r(s)`` received at the current state.
    max_horizon : int
        ``K >= 0``, the largest number of moves any sample will use.
    discount : float
        ``gamma`` in (0, 1].

    Returns
    -------
    V : torch.Tensor, shape (B, K + 1, H, W)
        Soft values ``V_k`` for time-to-go ``k = 0..K``; ``V_0 = r``.
    log_pi : torch.Tensor, shape (B, K + 1, A, H, W)
        ``log pi_k(a | i, j)``; ``-inf`` for off-grid actions; ``log_pi[:, 0]`` is uniform over
        the valid actions.

    Examples
    --------
    >>> r = torch.zeros(1, 3, 3)
    >>> V, log_pi = soft_value_iteration(r, max_horizon=2)
    >>> V.shape, log_pi.shape
    (torch.Size([1, 3, 3, 3]), torch.Size([1, 3, 9, 3, 3]))
    """
    max_horizon, discount = _check_value_inputs(reward, max_horizon, discount)
    _, h, w = reward.shape
    valid = _valid_mask_hw(h, w, reward.device)
    # Additive 0 / -inf mask: -inf drops the move from the log-sum-exp, and autograd sends it
    # no gradient (its softmax weight is exactly 0), so no NaN can appear.
    neg_mask = torch.zeros(valid.shape, dtype=reward.dtype, device=reward.device)
    neg_mask.masked_fill_(~valid, float("-inf"))
    n_valid = valid.sum(0).to(reward.dtype)
    log_pi0 = (neg_mask - torch.log(n_valid)).expand(reward.shape[0], -1, -1, -1)

    batch = reward.shape[0]
    r_a = reward.unsqueeze(1)
    if torch.is_grad_enabled() and reward.requires_grad:
        # Autograd path: out-of-place ops, stacked at the end.
        values = [reward]
        log_pis = [log_pi0]
        for _ in range(max_horizon):
            q, v = _soft_backup(values[-1], r_a, neg_mask, discount)
            values.append(v)
            log_pis.append(q - v.unsqueeze(1))
        return torch.stack(values, 1), torch.stack(log_pis, 1)
    # No-grad path (the training case): write into preallocated outputs, in place, which
    # saves the final stack copy and most temporaries (about 20 % faster).
    values_out = reward.new_empty(batch, max_horizon + 1, h, w)
    log_pi_out = reward.new_empty(batch, max_horizon + 1, N_ACTIONS, h, w)
    values_out[:, 0] = reward
    log_pi_out[:, 0] = log_pi0
    for k in range(1, max_horizon + 1):
        q, v = _soft_backup(values_out[:, k - 1], r_a, neg_mask, discount)
        values_out[:, k] = v
        torch.sub(q, v.unsqueeze(1), out=log_pi_out[:, k])
    return values_out, log_pi_out


def soft_value_last(reward: np.ndarray, horizon: int, discount: float = 1.0) -> np.ndarray:
    """``V_K`` of :func:`soft_value_iteration` alone, without the policy, in numpy.

    Same backup (``V_0 = r``, ``V_k = r + log sum_a exp(gamma V_{k-1}(s'(s, a)))`` over the
    stay move and the 8 neighbours that stay on the grid), computed in exp space: with
    ``Z = exp(V - c)`` the sum over a 3 x 3 neighbourhood is the separable box sum
    ``T_H Z T_W`` (``T`` tridiagonal ones; the truncated band at the edges is exactly
    "off-grid moves are invalid"), so one backup is two small matrix products. About 8 times
    faster than :func:`soft_value_iteration` for K = 60 on 40 x 40.

    One code path for both precisions: ``Z`` is rescaled to a maximum of 1 after every
    backup (the scale goes into ``c``, float64 per map), so ``Z`` stays in ``(0, 9]`` and
    neither precision overflows, whatever ``K`` and the reward's magnitude. ``Z`` is floored
    at 1e-300 (float64) or 1e-37 (float32): a cell whose value is more than about 690 nats
    (float64) or 85 nats (float32) below the best cell of its map gets the floor instead of
    its exact, lower value; every other cell is exact to the precision (each backup includes
    the cell's own stay move, so a floored neighbour adds at most 8 times the floor). The
    shipped model's value maps span up to about 660 nats (K = 60), so the NMPC needs float64;
    float32 suits maps whose values span less than 85 nats.

    Parameters
    ----------
    reward : (..., H, W) array
        One map or a stack of maps (each map is rescaled on its own). float32 input runs in
        float32; anything else runs in float64.
    horizon : int
        K >= 0 moves to go.
    discount : float
        gamma in (0, 1].

    Returns
    -------
    (..., H, W) array, float32 or float64 as the computation

    Examples
    --------
    >>> v = soft_value_last(np.zeros((3, 3)), 1)  # centre: log 9, corners: log 4
    >>> bool(np.isclose(v[1, 1], np.log(9.0))), bool(np.isclose(v[0, 0], np.log(4.0)))
    (True, True)
    """
    arr = np.asarray(reward)
    dtype = np.float32 if arr.dtype == np.float32 else np.float64
    r = arr.astype(dtype, copy=False)
    if r.ndim < 2 or 0 in r.shape or not np.all(np.isfinite(r)):
        raise ConfigurationError(
            f"reward must be a finite (..., H, W) map, got shape {r.shape}"
            + ("" if r.ndim < 2 or 0 in r.shape else " with NaN or infinite values")
        )
    horizon = int(horizon)
    if horizon < 0:
        raise ConfigurationError(f"horizon must be >= 0, got {horizon}")
    discount = _check_discount(discount)
    h, w = r.shape[-2:]
    t_h = (np.eye(h) + np.eye(h, k=1) + np.eye(h, k=-1)).astype(dtype)
    t_w = (np.eye(w) + np.eye(w, k=1) + np.eye(w, k=-1)).astype(dtype)
    floor = _EXP_FLOOR[dtype]
    # Per-map scales (float64 whatever the precision): V = log(Z) + c.
    r_max = r.max(axis=(-2, -1), keepdims=True).astype(np.float64)
    e = np.exp(r - r_max.astype(dtype))
    z, c = e.copy(), r_max.copy()
    for _ in range(horizon):
        if discount == 1.0:
            s, c_in = t_h @ z @ t_w, c
        else:
            s, c_in = t_h @ (z**discount) @ t_w, discount * c
        z = e * s
        m = z.max(axis=(-2, -1), keepdims=True)
        z *= 1.0 / m
        np.maximum(z, floor, out=z)
        c = r_max + c_in + np.log(m.astype(np.float64))
    return (np.log(z) + c).astype(dtype, copy=False)
