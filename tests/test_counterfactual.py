"""The counterfactual velocity test (irl.counterfactual) on hand-made rewards.

Reference: a *velocity chaser* whose reward is ``k (v . p)`` (``p`` the cell's position, ``v``
the velocity channels) leads exactly along the velocity, so with the velocity at world angle
``phi``, the expert going at angle ``e`` and the velocity rotated by ``theta``, the turn is
``|wrap(phi + theta - e)|``. A *task follower* whose reward ignores the velocity turns by the
same angle whatever the rotation. Directions at multiples of 45 degrees make both exact up to
the grid's edge effects (the start cell (20, 20) is half a cell off the centre).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asv.errors import ConfigurationError
from asv.features import GridSpec
from irl.counterfactual import (
    CounterfactualConfig,
    counterfactual_turns,
    evaluate_counterfactual,
    expert_directions,
    rotate_velocity,
    turn_angles,
)
from irl.model import RewardModel
from irl.samples import SampleSet

GRID = GridSpec()
N = GRID.size


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


class VelocityChaser(RewardModel):
    """r = k (vx * x + vy * y), x, y the position channels: goes where the vessel goes."""

    def __init__(self, k: float = 3.0) -> None:
        super().__init__(GRID, horizon=30, discount=1.0)
        self.k = k

    def reward_maps(self, features):
        x = torch.as_tensor(np.asarray(features, dtype=np.float32))
        return self.k * (x[:, 4] * x[:, 7] + x[:, 5] * x[:, 8])


class TaskFollower(RewardModel):
    """r = k (cos a * x + sin a * y): leads at the fixed angle a, blind to the velocity."""

    def __init__(self, angle_deg: float, k: float = 3.0) -> None:
        super().__init__(GRID, horizon=30, discount=1.0)
        self.c, self.s, self.k = (
            math.cos(math.radians(angle_deg)),
            math.sin(math.radians(angle_deg)),
            k,
        )

    def reward_maps(self, features):
        x = torch.as_tensor(np.asarray(features, dtype=np.float32))
        return self.k * (self.c * x[:, 7] + self.s * x[:, 8])


def straight_chain(angle_deg: float, n_moves: int = 15) -> np.ndarray:
    """Cells (row, col) from (20, 20) along a multiple of 45 degrees (x = column, y = row)."""
    di = round(math.sin(math.radians(angle_deg)))
    dj = round(math.cos(math.radians(angle_deg)))
    steps = np.arange(n_moves + 1)[:, None]
    return (np.array([[20, 20]]) + steps * np.array([[di, dj]])).astype(np.int64)


def make_samples(velocity_deg: list[float], expert_deg: list[float], speed=0.5) -> SampleSet:
    n = len(velocity_deg)
    feats = np.zeros((n, 9, N, N), dtype=np.float32)
    enc = (np.arange(N) - (N - 1) / 2) / ((N - 1) / 2)
    feats[:, 7] = enc[None, None, :]
    feats[:, 8] = enc[None, :, None]
    for k, phi in enumerate(velocity_deg):
        feats[k, 4] = speed * math.cos(math.radians(phi))
        feats[k, 5] = speed * math.sin(math.radians(phi))
    paths = [straight_chain(e) for e in expert_deg]
    return SampleSet(feats, paths, np.arange(n), np.zeros(n, int), np.zeros((n, 2)))


def wrap_abs(deg: float) -> float:
    return abs((deg + 180.0) % 360.0 - 180.0)


CASES = [  # (velocity angle, expert angle)
    (0.0, 0.0),
    (45.0, 0.0),  # +90 and -90 differ: a sign error in the rotation swaps them
    (0.0, 90.0),  # expert along y: a swapped (row, col) axis reads it as x
    (135.0, -90.0),
    (-45.0, 180.0),
]


@pytest.mark.parametrize(("phi", "e"), CASES)
def test_chaser_turns_with_the_velocity(phi, e):
    turns = counterfactual_turns(VelocityChaser(), make_samples([phi], [e]))
    assert set(turns) == {0.0, 90.0, -90.0, 180.0}
    for theta, got in turns.items():
        assert got.shape == (1,)
        assert got[0] == pytest.approx(wrap_abs(phi + theta - e), abs=2.0), (theta, got)


@pytest.mark.parametrize("e", [0.0, 90.0, -135.0])
def test_task_follower_ignores_the_rotation(e):
    samples = make_samples([30.0, 100.0], [e, e])
    turns = counterfactual_turns(TaskFollower(e), samples)
    for got in turns.values():
        np.testing.assert_allclose(got, 0.0, atol=2.0)
    turns = counterfactual_turns(TaskFollower(e + 90.0), samples)
    for got in turns.values():
        np.testing.assert_allclose(got, 90.0, atol=2.0)


def test_summary_median_and_p90_over_samples():
    # Expert along +x; chaser velocities at 0, 45, 90, 135 and 180 degrees: factual turns
    # 0, 45, 90, 135, 180 -> median 90, p90 (linear interpolation) 162.
    samples = make_samples([0.0, 45.0, 90.0, 135.0, 180.0], [0.0] * 5)
    out = evaluate_counterfactual(VelocityChaser(), samples, CounterfactualConfig((0.0,)))
    assert out["n_samples"] == 5 and out["n_left_out"] == 0
    assert out["rotations"]["0"]["median_deg"] == pytest.approx(90.0, abs=2.0)
    assert out["rotations"]["0"]["p90_deg"] == pytest.approx(162.0, abs=2.0)


def test_samples_without_expert_motion_are_left_out():
    samples = make_samples([0.0, 0.0], [0.0, 0.0])
    samples.paths[1] = np.array([[20, 20], [20, 21], [20, 21], [20, 21]])  # 0.1 m, then stays
    out = evaluate_counterfactual(VelocityChaser(), samples)
    assert out["n_samples"] == 1 and out["n_left_out"] == 1


def test_slow_samples_are_left_out():
    samples = make_samples([0.0, 0.0, 0.0], [0.0] * 3)
    samples.features[1, 4:6] *= 0.09 / 0.5  # 0.09 m/s: under the default 0.1 m/s
    out = evaluate_counterfactual(VelocityChaser(), samples)
    assert out["n_samples"] == 2 and out["n_left_out"] == 1
    config = CounterfactualConfig(min_speed=0.0)
    assert evaluate_counterfactual(VelocityChaser(), samples, config)["n_samples"] == 3


def test_expert_direction_looks_one_metre_ahead():
    # 5 moves along +x, then 20 along +y: the cell 1 m of path ahead is 0.5 m x, 0.5 m y.
    path = np.concatenate([straight_chain(0.0, 5), straight_chain(90.0, 20)[1:] + [0, 5]])
    got = expert_directions([path], 0.1, 1.0)
    np.testing.assert_allclose(got, [[0.5, 0.5]], atol=1e-9)
    short = straight_chain(90.0, 3)  # shorter than 1 m: its last cell
    np.testing.assert_allclose(expert_directions([short], 0.1, 1.0), [[0.0, 0.3]], atol=1e-9)


def test_rotate_velocity_is_counter_clockwise_and_leaves_the_rest():
    feats = make_samples([0.0], [0.0]).features
    feats[:, 6] = 0.2
    out = rotate_velocity(feats, math.pi / 2)
    np.testing.assert_allclose(out[0, 4], 0.0, atol=1e-7)
    np.testing.assert_allclose(out[0, 5], 0.5, atol=1e-7)
    np.testing.assert_array_equal(np.delete(out, [4, 5], axis=1), np.delete(feats, [4, 5], axis=1))
    assert feats[0, 4, 0, 0] == pytest.approx(0.5)  # the input is not modified


def test_turn_angles_edge_cases():
    a = np.array([[1.0, 0.0], [0.0, 0.0], [-1.0, 1e-12], [1.0, 1.0]])
    b = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, -2.0]])
    np.testing.assert_allclose(turn_angles(a, b), [0.0, 90.0, 180.0, 135.0], atol=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"moves": 0},
        {"moves": 2.5},
        {"rotations_deg": ()},
        {"rotations_deg": (math.nan,)},
        {"lookahead_m": 0.0},
        {"min_expert_m": 2.0},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(ConfigurationError):
        CounterfactualConfig(**kwargs)
