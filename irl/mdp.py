"""Grid MDP of the vessel-centred map: soft value iteration and state visitation, batched.

This module holds pure array functions (no optimiser, no state), in the manner of the
``imitation`` library's ``mce_partition_fh`` / ``mce_occupancy_measures``; ``irl.train`` owns
the loops. Everything works on a batch of B reward maps at once in torch (CPU), with loops over
time only, never over cells or samples.

Grid and actions
----------------
* An ``H x W`` grid (default in the project: 40 x 40 cells of 0.1 m). A cell is ``(i, j)``:
  row ``i`` along the grid's y axis, column ``j`` along its x axis. The flattened state is
  ``s = i * W + j``.
* Nine deterministic actions, ``ACTIONS[a] = (di, dj)``: index 0 is *stay*, then the eight
  neighbours in row-major order. Action ``a`` moves ``(i, j)`` to ``(i + di, j + dj)``.
* **A move that would leave the grid is invalid**: it is masked with ``-inf`` in the
  log-sum-exp and the policy gives it probability exactly 0. There is no "bounce back" (as in
  Zhang et al., where off-edge moves stay put): demonstration chains end at the edge of the map
  (the vessel leaves the local window), so the agent never needs an off-grid move, and counting
  a bounce as extra *stay* probability would bias the edge cells. *Stay* is always valid, so
  every state has at least one valid action and no value is ``-inf``.
* ``transition_matrix`` gives the dense ``(S, A, S)`` matrix for small grids: an invalid
  ``(s, a)`` is a row of zeros, and ``valid_action_mask`` says which ``(s, a)`` are valid. The
  batched code uses the same mask, as an additive ``0 / -inf`` term on Q.

Conventions (maximum causal entropy, finite horizon)
----------------------------------------------------
* State-only reward ``r(s)``, received at the **current** state (never ``r(s')``).
* Finite horizon, soft (log-sum-exp) backups, never a hard max.
* Discount ``gamma`` in (0, 1]; default ``gamma = 1.0``. With a finite horizon and a stay action
  the undiscounted problem is well defined, and with ``gamma = 1`` the policy is exactly the
  maximum-entropy path distribution ``P(c_0..c_L) ~ exp(sum_t r(c_t))`` (Zhang et al. used 0.9,
  but with a hard max). Any ``gamma`` in (0, 1] is supported.
* Value iteration is indexed by **time-to-go** ``k`` so that one pass serves demonstrations of
  every length up to ``K = max_horizon``::

      V_0(s)    = r(s)                                   (last state: no move left)
      Q_k(s, a) = r(s) + gamma * V_{k-1}(s'(s, a))       valid a, k >= 1; -inf if invalid
      V_k(s)    = logsumexp_a Q_k(s, a)
      pi_k(a|s) = exp(Q_k(s, a) - V_k(s))                pi_0 uniform over the valid actions

  ``pi_0`` is never used to move (the last state of a chain takes no action); it is uniform by
  the ``imitation`` library's convention for its last step.
* A sample with horizon ``L`` (the number of moves, so ``L + 1`` states) uses ``pi_{L-t}`` at
  step ``t = 0..L-1``. Expected state visitation frequency (SVF)::

      D_0     = one-hot start cell (or a given initial distribution)
      D_{t+1} = sum_a D_t(s) pi_{L-t}(a|s), moved by a,      t = 0..L-1
      E[mu]   = sum_{t=0}^{L} gamma^t D_t                    (sums to L + 1 when gamma = 1)

  The demonstration SVF of a chain ``c_0..c_L`` is ``mu_D = sum_t gamma^t onehot(c_t)``,
  normalised the same way (same total ``sum_{t=0}^{L} gamma^t``).
* Mapping to ``imitation``'s ``mce_partition_fh`` for a horizon ``H = L + 1``: its time index
  is ``t = H - 1 - k``; its ``Q[H-1] = r`` and ``Q[t] = r + gamma * T @ V[t+1]`` are our
  ``Q_0`` and ``Q_k``, its ``D[0..L]`` are our ``D_0..D_L``. One deliberate difference: it sets
  ``V[H-1] = logsumexp_a r = r + log(A)``, whereas here ``V_0 = r``. With every action always
  valid the difference is a constant and the policies agree; with edge masking ``log(n_valid)``
  would vary by cell and make edge cells look worse, and it would add the entropy of a final
  move that is never taken. ``V_0 = r`` keeps the value equal to the log-partition function of
  the ``L + 1`` visited states whose visitation ``E[mu]`` counts.
* Consequence: ``V_L(c_0)`` is differentiable in ``r`` with ``dV_L(c_0)/dr = E[mu]`` for any
  gamma, and for ``gamma = 1`` the demonstration log-likelihood is
  ``sum_t log pi_{L-t}(a_t|c_t) = sum_t r(c_t) - V_L(c_0)``.

MEDIRL gradient
---------------
The MEDIRL loss (negative demonstration log-likelihood) has gradient ``-(mu_D - E[mu])`` with
respect to the reward map, so a trainer computes ``E[mu]`` under ``torch.no_grad()`` and calls
``reward.backward(-(mu_D - mu_E))``, which backpropagates into the reward network without
differentiating through value iteration.

Tensor layouts
--------------
* reward ``(B, H, W)``; values ``V`` ``(B, K + 1, H, W)``;
* ``log_pi`` ``(B, K + 1, A, H, W)``: the action axis before the spatial axes, so that every
  neighbour shift is a slice of a contiguous ``(H, W)`` plane and one time-to-go ``k`` of all
  samples is one gather. ``-inf`` for invalid actions, never NaN;
* cells ``(..., 2)`` long tensors of ``(row i, col j)``.

Everything is float32 by default and follows the reward's dtype (float64 works).

:func:`soft_value_last` is the one exception to "batched torch": the NMPC needs only ``V_K`` of
one map per control step, and computes it in numpy in exp space (two small matrix products per
backup), in float64 (or float32, for maps of a small value range).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from asv.errors import ConfigurationError

__all__ = [
    "ACTIONS",
    "N_ACTIONS",
    "STAY",
    "transition_matrix",
    "valid_action_mask",
    "soft_value_iteration",
    "soft_value_last",
    "ExpValues",
    "soft_values_exp",
    "expected_svf_exp",
    "demo_log_likelihood_exp",
    "expected_svf",
    "pad_paths",
    "demo_svf",
    "demo_actions",
    "demo_log_likelihood",
    "sample_rollouts",
]

#: The nine actions as (di, dj) cell offsets: stay, then the 8 neighbours in row-major order.
ACTIONS: tuple[tuple[int, int], ...] = (
    (0, 0),
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
)
N_ACTIONS = len(ACTIONS)
#: Index of the stay action in ``ACTIONS``.
STAY = 0

# (di + 1) * 3 + (dj + 1) -> action index, to turn a demo's cell differences into actions.
_OFFSET_TO_ACTION = torch.full((9,), -1, dtype=torch.long)
for _a, (_di, _dj) in enumerate(ACTIONS):
    _OFFSET_TO_ACTION[(_di + 1) * 3 + (_dj + 1)] = _a

PathsLike = torch.Tensor | Sequence[np.ndarray | torch.Tensor]


# --------------------------------------------------------------------------------------------
# Grid structure
# --------------------------------------------------------------------------------------------


def _check_grid_shape(grid_shape: Sequence[int]) -> tuple[int, int]:
    if len(grid_shape) != 2 or int(grid_shape[0]) < 1 or int(grid_shape[1]) < 1:
        raise ConfigurationError(f"grid_shape must be (H, W) with H, W >= 1, got {grid_shape!r}")
    return int(grid_shape[0]), int(grid_shape[1])


def _check_value_inputs(
    reward: torch.Tensor, max_horizon: int, discount: float
) -> tuple[int, float]:
    """Check a (B, H, W) float reward batch, the horizon and the discount; both iterations'
    inputs. Returns the horizon as an int and the checked discount."""
    if reward.ndim != 3 or not reward.is_floating_point():
        raise ConfigurationError(
            f"reward must be a float tensor of shape (B, H, W), got {tuple(reward.shape)} "
            f"{reward.dtype}"
        )
    max_horizon = int(max_horizon)
    if max_horizon < 0:
        raise ConfigurationError(f"max_horizon must be >= 0, got {max_horizon}")
    if not bool(torch.isfinite(reward).all()):
        raise ConfigurationError("reward contains NaN or infinite values")
    return max_horizon, _check_discount(discount)


def _check_discount(discount: float) -> float:
    discount = float(discount)
    if not 0.0 < discount <= 1.0:
        raise ConfigurationError(f"discount must be in (0, 1], got {discount}")
    return discount


def valid_action_mask(grid_shape: Sequence[int]) -> np.ndarray:
    """Which (state, action) pairs stay on the grid.

    Parameters
    ----------
    grid_shape : (H, W)

    Returns
    -------
    np.ndarray, bool, shape (S, A)
        ``mask[s, a]`` is True when action ``ACTIONS[a]`` from ``s = i * W + j`` lands on the
        grid. Column ``STAY`` is all True.
    """
    return _valid_mask_hw(*_check_grid_shape(grid_shape)).reshape(N_ACTIONS, -1).T.numpy().copy()


def transition_matrix(grid_shape: Sequence[int]) -> np.ndarray:
    """Dense deterministic transition matrix, for small grids and reference computations.

    Parameters
    ----------
    grid_shape : (H, W)

    Returns
    -------
    np.ndarray, float64, shape (S, A, S)
        ``T[s, a, s'] = 1`` when action ``a`` moves ``s`` to ``s'``. An invalid (off-grid) move
        is a row of zeros; ``valid_action_mask`` marks the valid rows.
    """
    h, w = _check_grid_shape(grid_shape)
    s = h * w
    ii, jj = np.divmod(np.arange(s), w)
    trans = np.zeros((s, N_ACTIONS, s))
    for a, (di, dj) in enumerate(ACTIONS):
        ni, nj = ii + di, jj + dj
        ok = (ni >= 0) & (ni < h) & (nj >= 0) & (nj < w)
        trans[np.arange(s)[ok], a, (ni * w + nj)[ok]] = 1.0
    return trans


def _valid_mask_hw(h: int, w: int, device: torch.device | None = None) -> torch.Tensor:
    """Valid-action mask as (A, H, W) bool: the layout of ``log_pi``."""
    ii = torch.arange(h, device=device)[:, None]
    jj = torch.arange(w, device=device)[None, :]
    planes = []
    for di, dj in ACTIONS:
        ni, nj = ii + di, jj + dj
        planes.append((ni >= 0) & (ni < h) & (nj >= 0) & (nj < w))
    return torch.stack(planes)


def _neighbour_values(v: torch.Tensor) -> torch.Tensor:
    """``out[:, a, i, j] = v[:, i + di, j + dj]`` (0 off the grid, masked by the caller).

    v : (B, H, W) -> (B, A, H, W)
    """
    h, w = v.shape[-2:]
    vp = F.pad(v, (1, 1, 1, 1))
    return torch.stack([vp[:, 1 + di : 1 + di + h, 1 + dj : 1 + dj + w] for di, dj in ACTIONS], 1)


def _push_mass(p: torch.Tensor) -> torch.Tensor:
    """Move probability mass along the actions: ``out[:, i, j] = sum_a p[:, a, i-di, j-dj]``.

    p : (B, A, H, W) -> (B, H, W). Mass on off-grid moves is dropped, which is exact because
    the policy gives those moves probability 0.
    """
    h, w = p.shape[-2:]
    out = p[:, STAY].clone()
    for a, (di, dj) in enumerate(ACTIONS):
        if a != STAY:
            # Source cells whose move stays on the grid, and their destinations.
            i0, i1, j0, j1 = max(0, -di), h - max(0, di), max(0, -dj), w - max(0, dj)
            out[:, i0 + di : i1 + di, j0 + dj : j1 + dj] += p[:, a, i0:i1, j0:j1]
    return out


# --------------------------------------------------------------------------------------------
# Soft value iteration and expected state visitation
# --------------------------------------------------------------------------------------------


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
            q = r_a + discount * _neighbour_values(values[-1]) + neg_mask
            v = torch.logsumexp(q, dim=1)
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
        q = _neighbour_values(values_out[:, k - 1])
        if discount != 1.0:
            q.mul_(discount)
        q.add_(r_a).add_(neg_mask)
        v = torch.logsumexp(q, dim=1)
        values_out[:, k] = v
        torch.sub(q, v.unsqueeze(1), out=log_pi_out[:, k])
    return values_out, log_pi_out


#: Floors of ``exp(V - max V)`` in :func:`soft_value_last`, near each precision's smallest normal
#: number (1e-300 is what the NMPC has always used).
_EXP_FLOOR = {np.float64: 1e-300, np.float32: 1e-37}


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


def _check_horizons(horizons: torch.Tensor | int, batch: int, max_k: int) -> torch.Tensor:
    hor = torch.as_tensor(horizons, dtype=torch.long)
    if hor.ndim == 0:
        hor = hor.expand(batch)
    if hor.shape != (batch,):
        raise ConfigurationError(f"horizons must have shape ({batch},), got {tuple(hor.shape)}")
    bad = ((hor < 0) | (hor > max_k)).nonzero()
    if len(bad):
        b = int(bad[0, 0])
        raise ConfigurationError(
            f"horizon of sample {b} is {int(hor[b])}; it must be in [0, {max_k}] (the "
            f"max_horizon of the value iteration)"
        )
    return hor


def _start_distribution(
    start: torch.Tensor, batch: int, h: int, w: int, dtype: torch.dtype
) -> torch.Tensor:
    """(B, 2) cells or (B, H, W) distributions -> (B, H, W) distributions."""
    if start.ndim == 2 and start.shape == (batch, 2) and not start.is_floating_point():
        cells = start.long()
        _check_cells_in_grid(cells.unsqueeze(1), h, w, "start")
        d0 = torch.zeros(batch, h * w, dtype=dtype)
        d0[torch.arange(batch), cells[:, 0] * w + cells[:, 1]] = 1.0
        return d0.view(batch, h, w)
    if start.shape == (batch, h, w) and start.is_floating_point():
        if bool((start < 0).any()) or not bool(
            torch.allclose(start.sum((1, 2)).double(), torch.ones(batch, dtype=torch.float64))
        ):
            raise ConfigurationError("start distributions must be non-negative and sum to 1")
        return start.to(dtype)
    raise ConfigurationError(
        f"start must be (B, 2) integer cells or a (B, H, W) float distribution with B={batch}, "
        f"H={h}, W={w}; got {tuple(start.shape)} {start.dtype}"
    )


def _check_cells_in_grid(cells: torch.Tensor, h: int, w: int, what: str) -> None:
    """cells (B, T, 2); raise naming the first sample with a cell off the grid."""
    bad = (cells[..., 0] < 0) | (cells[..., 0] >= h) | (cells[..., 1] < 0) | (cells[..., 1] >= w)
    idx = bad.nonzero()
    if len(idx):
        b, t = int(idx[0, 0]), int(idx[0, 1])
        raise ConfigurationError(
            f"{what}: sample {b}, step {t}: cell {tuple(cells[b, t].tolist())} is outside the "
            f"{h} x {w} grid"
        )


def _check_log_pi(log_pi: torch.Tensor) -> None:
    if log_pi.ndim != 5 or log_pi.shape[2] != N_ACTIONS:
        raise ConfigurationError(
            f"log_pi must have shape (B, K+1, {N_ACTIONS}, H, W), got {tuple(log_pi.shape)}"
        )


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


# --------------------------------------------------------------------------------------------
# The same recursion in exp space (the training path)
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Demonstrations
# --------------------------------------------------------------------------------------------


def pad_paths(paths: Sequence[np.ndarray | torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack cell chains of different lengths into one padded tensor.

    Parameters
    ----------
    paths : sequence of B arrays, each (L_b + 1, 2) integer ``(row, col)`` cells

    Returns
    -------
    padded : torch.Tensor, long, shape (B, Lmax + 1, 2)
        Each chain followed by repetitions of its last cell.
    lengths : torch.Tensor, long, shape (B,)
        ``L_b``, the number of moves of each chain.
    """
    if len(paths) == 0:
        raise ConfigurationError("paths is empty")
    chains = []
    for b, p in enumerate(paths):
        c = torch.as_tensor(np.asarray(p) if not isinstance(p, torch.Tensor) else p)
        if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1 or c.is_floating_point():
            raise ConfigurationError(
                f"path of sample {b} must be an (L+1, 2) integer array of cells, got "
                f"{tuple(c.shape)} {c.dtype}"
            )
        chains.append(c.long())
    lengths = torch.tensor([len(c) - 1 for c in chains], dtype=torch.long)
    lmax = int(lengths.max())
    padded = torch.stack([torch.cat([c, c[-1:].expand(lmax + 1 - len(c), 2)]) for c in chains])
    return padded, lengths


def _as_padded(
    paths: PathsLike, lengths: torch.Tensor | None, grid_shape: tuple[int, int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalise and validate demo chains; returns (B, Lmax+1, 2) long cells and (B,) lengths."""
    if isinstance(paths, torch.Tensor):
        if paths.ndim != 3 or paths.shape[2] != 2 or paths.is_floating_point():
            raise ConfigurationError(
                f"paths must be a (B, Lmax+1, 2) integer tensor, got {tuple(paths.shape)} "
                f"{paths.dtype}"
            )
        cells = paths.long()
        if lengths is None:
            lengths = torch.full((cells.shape[0],), cells.shape[1] - 1, dtype=torch.long)
        lengths = torch.as_tensor(lengths, dtype=torch.long)
        if lengths.shape != (cells.shape[0],):
            raise ConfigurationError(
                f"lengths must have shape ({cells.shape[0]},), got {tuple(lengths.shape)}"
            )
        bad = ((lengths < 0) | (lengths > cells.shape[1] - 1)).nonzero()
        if len(bad):
            b = int(bad[0, 0])
            raise ConfigurationError(
                f"length of sample {b} is {int(lengths[b])}; it must be in "
                f"[0, {cells.shape[1] - 1}] for paths of {cells.shape[1]} cells"
            )
    else:
        if lengths is not None:
            raise ConfigurationError("lengths must be None when paths is a list of chains")
        cells, lengths = pad_paths(paths)
    h, w = grid_shape
    t_idx = torch.arange(cells.shape[1])
    in_chain = t_idx[None, :] <= lengths[:, None]  # (B, Lmax+1)
    # Validate only the real part of each chain: padding may hold anything.
    _check_cells_in_grid(torch.where(in_chain[..., None], cells, 0), h, w, "paths")
    step = (cells[:, 1:] - cells[:, :-1]).abs().amax(-1)  # Chebyshev distance of each move
    bad = ((step > 1) & in_chain[:, 1:]).nonzero()
    if len(bad):
        b, t = int(bad[0, 0]), int(bad[0, 1])
        raise ConfigurationError(
            f"paths: sample {b}, step {t}: move from {tuple(cells[b, t].tolist())} to "
            f"{tuple(cells[b, t + 1].tolist())} is not to an 8-neighbour or the same cell"
        )
    return cells, lengths


def demo_svf(
    paths: PathsLike,
    grid_shape: Sequence[int],
    discount: float = 1.0,
    lengths: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Discounted state visitation of demonstration chains, normalised like ``expected_svf``.

    Parameters
    ----------
    paths : torch.Tensor (B, Lmax + 1, 2) long, or a sequence of B (L_b + 1, 2) integer arrays
        Cell chains ``c_0..c_L`` of ``(row, col)``; consecutive cells must be equal or
        8-neighbours. Cells past a chain's length are ignored.
    grid_shape : (H, W)
    discount : float
        ``gamma`` in (0, 1].
    lengths : torch.Tensor (B,) long, optional
        Number of moves of each padded chain; default all ``Lmax``. Must be None for a list.
    dtype : torch.dtype
        Output dtype.

    Returns
    -------
    torch.Tensor, shape (B, H, W)
        ``mu_D = sum_{t=0}^{L_b} gamma^t onehot(c_t)``.

    Raises
    ------
    asv.errors.ConfigurationError (a ValueError)
        Naming the sample and step of a cell off the grid or of a jump longer than one cell.
    """
    h, w = _check_grid_shape(grid_shape)
    discount = _check_discount(discount)
    cells, lengths = _as_padded(paths, lengths, (h, w))
    batch, tp1, _ = cells.shape
    t_idx = torch.arange(tp1)
    weight = torch.where(
        t_idx[None, :] <= lengths[:, None],
        torch.tensor(discount, dtype=dtype) ** t_idx.to(dtype),
        torch.zeros((), dtype=dtype),
    )
    flat = (cells[..., 0] * w + cells[..., 1]).clamp(0, h * w - 1)
    mu = torch.zeros(batch, h * w, dtype=dtype)
    mu.scatter_add_(1, flat, weight)
    return mu.view(batch, h, w)


def _cells_to_actions(cells: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """(B, Lmax+1, 2) validated cells -> (B, Lmax) action indices, STAY past each end."""
    diff = (cells[:, 1:] - cells[:, :-1]).clamp(-1, 1)
    act = _OFFSET_TO_ACTION[(diff[..., 0] + 1) * 3 + (diff[..., 1] + 1)]
    in_move = torch.arange(act.shape[1])[None, :] < lengths[:, None]
    return torch.where(in_move, act, STAY)


def demo_actions(
    paths: PathsLike, grid_shape: Sequence[int], lengths: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Action indices of the demonstrations' moves.

    Parameters
    ----------
    paths, lengths
        As in ``demo_svf``.
    grid_shape : (H, W)

    Returns
    -------
    actions : torch.Tensor, long, shape (B, Lmax)
        ``ACTIONS`` index of the move ``c_t -> c_{t+1}``; ``STAY`` past each chain's end.
    lengths : torch.Tensor, long, shape (B,)
    """
    cells, lengths = _as_padded(paths, lengths, _check_grid_shape(grid_shape))
    return _cells_to_actions(cells, lengths), lengths


def demo_log_likelihood(
    log_pi: torch.Tensor, paths: PathsLike, lengths: torch.Tensor | None = None
) -> torch.Tensor:
    """Log-likelihood of each demonstration's moves under the time-to-go policy.

    ``sum_{t=0}^{L-1} log pi_{L-t}(a_t | c_t)``; the NLL per step is ``-that / L``.
    Differentiable in ``log_pi``.

    Parameters
    ----------
    log_pi : torch.Tensor, shape (B, K + 1, A, H, W)
    paths, lengths
        As in ``demo_svf``; every ``L_b <= K``.

    Returns
    -------
    torch.Tensor, shape (B,), dtype of ``log_pi``
        0 for a chain without moves.
    """
    _check_log_pi(log_pi)
    batch, kp1, _, h, w = log_pi.shape
    cells, lengths = _as_padded(paths, lengths, (h, w))
    if cells.shape[0] != batch:
        raise ConfigurationError(f"{cells.shape[0]} paths for a log_pi batch of {batch}")
    _check_horizons(lengths, batch, kp1 - 1)
    actions = _cells_to_actions(cells, lengths)
    dev = log_pi.device
    lmax = actions.shape[1]
    t_idx = torch.arange(lmax)
    in_move = (t_idx[None, :] < lengths[:, None]).to(dev)
    k = (lengths[:, None] - t_idx[None, :]).clamp(min=0).to(dev)
    bidx = torch.arange(batch, device=dev)[:, None].expand(-1, lmax)
    src = cells[:, :lmax].to(dev)
    lp = log_pi[bidx, k, actions.to(dev), src[..., 0], src[..., 1]]
    # where, not multiply: padding may gather -inf, and 0 * -inf would be NaN.
    return torch.where(in_move, lp, torch.zeros((), dtype=lp.dtype, device=dev)).sum(1)


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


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
