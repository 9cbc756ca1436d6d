"""The grid MDP's structure: actions, valid moves, neighbour shifts, and the input checks
every part of :mod:`irl.mdp` shares (conventions in the package docstring)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from asv.errors import ConfigurationError

__all__ = ["ACTIONS", "N_ACTIONS", "STAY", "PathsLike", "valid_action_mask", "transition_matrix"]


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


#: Floors of ``exp(V - max V)`` in :func:`soft_value_last`, near each precision's smallest normal
#: number (1e-300 is what the NMPC has always used).
_EXP_FLOOR = {np.float64: 1e-300, np.float32: 1e-37}
