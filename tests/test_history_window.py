"""The one past-position window (asv.history) that the NMPC, the env, the adapters, the
transitions and the training samples share (issue 19, point 2)."""

from __future__ import annotations

import numpy as np
import pytest

from asv.history import HistoryWindow, window_steps


@pytest.mark.parametrize(
    ("history_s", "dt", "steps"),
    [(5.0, 0.1, 50), (4.5, 0.1, 45), (2.5, 1.0, 2), (3.5, 1.0, 4), (0.0, 0.1, 0), (5.0, 0.0, 0)],
)
def test_window_steps_round_the_window_to_whole_periods(history_s, dt, steps):
    # Python's round: 2.5 -> 2 and 3.5 -> 4 (halves to even), as the five copies had it.
    assert window_steps(history_s, dt) == steps


def test_the_window_keeps_the_newest_positions_oldest_first():
    window = HistoryWindow(0.3, 0.1)  # 3 past positions and the current one
    assert len(window) == 0 and window.positions().shape == (0,)
    states = [np.array([k, 10.0 + k, 0.5, 1.0, 0.0, 0.0]) for k in range(6)]
    for state in states:
        window.push(state)
    np.testing.assert_array_equal(window.positions(), [[k, 10.0 + k] for k in range(2, 6)])
    states[5][0] = 99.0  # a copy was kept, not the caller's array
    assert window.positions()[-1, 0] == 5.0


def test_extended_is_a_copy_with_one_more_position():
    window = HistoryWindow(0.2, 0.1)
    for k in range(3):
        window.push(np.array([k, 0.0]))
    more = window.extended(np.array([7.0, 8.0, 1.0]))
    np.testing.assert_array_equal(more.positions(), [[1.0, 0.0], [2.0, 0.0], [7.0, 8.0]])
    np.testing.assert_array_equal(window.positions(), [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert more.n_back == window.n_back == 2


def test_a_window_of_a_recording_is_the_pushed_window_at_every_step():
    """irl.samples slices a recorded trajectory; the env and the transitions push step by
    step: the two give the same positions at every step, the first ones included."""
    rng = np.random.default_rng(3)
    eta = rng.normal(size=(12, 3))
    window = HistoryWindow(0.4, 0.1)
    for k in range(len(eta)):
        window.push(eta[k])
        np.testing.assert_array_equal(window.of(eta, k), window.positions())
        np.testing.assert_array_equal(window.of(eta, k), eta[max(0, k - 4) : k + 1, :2])
