"""Demonstrations on the grid: padded cell chains, their visitation, actions and
log-likelihood under a policy."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from asv.errors import ConfigurationError
from irl.mdp.grid import (
    _OFFSET_TO_ACTION,
    STAY,
    PathsLike,
    _check_cells_in_grid,
    _check_discount,
    _check_grid_shape,
    _check_horizons,
    _check_log_pi,
)

__all__ = ["pad_paths", "demo_svf", "demo_actions", "demo_log_likelihood"]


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
