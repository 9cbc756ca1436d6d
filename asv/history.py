"""The past-position window that the learned model's feature maps see (issue 19, point 2).

The reward network's trajectory-history channel is drawn from the vessel's positions over the
last ``history_s`` seconds (:attr:`asv.features.GridSpec.history_s`, 5 s), sampled once per
control period ``dt``: ``round(history_s / dt)`` past positions and the current one. The NMPC
(:mod:`mpc.controller`, and its real-time variant's predicted step), the Gymnasium env
(:mod:`asv.envs.docking`), the policy adapters (:mod:`asv.envs.adapters`), the IRL transitions
(:mod:`asv.transitions`) and the training samples (:mod:`irl.samples`) all use this one
definition, so a network sees in closed loop the window it was trained on.

Floor 1: it knows nothing of the grid, only the window's length in seconds.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["HistoryWindow", "window_steps"]


def window_steps(history_s: float, dt: float) -> int:
    """Past samples in a window of ``history_s`` s at one sample per ``dt`` s.

    Parameters
    ----------
    history_s : float
        Window length, s.
    dt : float
        Sample period, s; 0 or less (no period known) gives an empty past.

    Returns
    -------
    int
        ``round(history_s / dt)`` (Python's rounding: halves to even), or 0.
    """
    return int(round(history_s / dt)) if dt > 0 else 0


class HistoryWindow:
    """The last ``window_steps(history_s, dt) + 1`` positions, oldest first.

    Parameters
    ----------
    history_s : float
        Window length, s (0: only the current position is kept).
    dt : float
        Period of :meth:`push`, s.
    """

    def __init__(self, history_s: float, dt: float) -> None:
        self.n_back = window_steps(history_s, dt)
        self._points: deque[np.ndarray] = deque(maxlen=self.n_back + 1)

    @classmethod
    def current_only(cls) -> HistoryWindow:
        """A window of the current position alone (a controller without a learned model)."""
        return cls(0.0, 0.0)

    def clear(self) -> None:
        """Forget every position (a new episode)."""
        self._points.clear()

    def push(self, position: np.ndarray) -> None:
        """Add the newest position: the first two entries of ``position`` (x, y m), copied;
        the oldest one drops out of a full window."""
        self._points.append(np.array(position[:2], dtype=float, copy=True))

    def __len__(self) -> int:
        return len(self._points)

    def positions(self) -> np.ndarray:
        """The positions (K, 2), m, oldest first (an empty array before the first push)."""
        return np.array(self._points)

    def extended(self, position: np.ndarray) -> HistoryWindow:
        """A copy with ``position`` pushed; this window is unchanged (a predicted step)."""
        out = HistoryWindow.__new__(HistoryWindow)
        out.n_back = self.n_back
        out._points = deque(self._points, maxlen=self._points.maxlen)
        out.push(position)
        return out

    def of(self, positions: np.ndarray, k: int) -> np.ndarray:
        """The window ending at sample ``k`` of a recorded trajectory ``positions`` (N, >= 2):
        rows ``max(0, k - n_back) .. k``, columns x, y (a view, not a copy)."""
        return positions[max(0, k - self.n_back) : k + 1, :2]
