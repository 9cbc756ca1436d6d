"""Tests of asv.recoveries: the velocity-against-next-move angle on hand-made trajectories
whose angles are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.recoveries import TurnStats, pooled, velocity_turn_angles

DT = 0.1


def straight(n=400, speed=0.2, heading=0.3, course=None):
    """A run along ``course`` (rad, default the heading) at ``speed``, the hull pointing along
    ``heading``: body velocity is the course seen from the hull."""
    course = heading if course is None else course
    t = np.arange(n + 1) * DT
    xy = np.outer(speed * t, [math.cos(course), math.sin(course)])
    eta = np.column_stack([xy, np.full(n + 1, heading)])
    rel = course - heading
    nu = np.tile([speed * math.cos(rel), speed * math.sin(rel), 0.0], (n + 1, 1))
    return eta, nu


def test_velocity_along_the_path_is_zero_degrees_whatever_the_heading():
    for heading, course in ((0.3, 0.3), (1.0, -2.0), (-3.0, 0.5)):
        eta, nu = straight(heading=heading, course=course)
        stats = velocity_turn_angles(eta, nu, DT)
        assert stats.samples == 14 and stats.at_rest == 0  # steps 0, 30, ..., 390
        np.testing.assert_allclose(stats.angles_deg, 0.0, atol=1e-5)
        assert stats.share_above(45.0) == 0.0


@pytest.mark.parametrize("turn_deg", [30.0, 60.0, 90.0, 180.0])
def test_velocity_against_a_path_that_goes_elsewhere(turn_deg):
    """The recorded velocity points ``turn_deg`` away from where the positions go (a vessel
    that is being pushed one way while the trajectory goes the other)."""
    eta, nu = straight(heading=0.0)
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    nu[:, :2] = nu[:, :2] @ np.array([[c, s], [-s, c]])
    stats = velocity_turn_angles(eta, nu, DT)
    np.testing.assert_allclose(stats.angles_deg, turn_deg, atol=1e-5)
    assert stats.share_above(45.0) == (1.0 if turn_deg > 45 else 0.0)


def test_the_next_move_is_the_chord_of_the_next_metre():
    """East for 2 m, then north, the velocity always east: 0.5 m before the corner the next
    metre's chord is (0.5, 0.5), 45 deg from the velocity (to the 1 cm sampling)."""
    east = np.column_stack([np.linspace(0, 2, 201), np.zeros(201)])
    north = np.column_stack([np.full(200, 2.0), np.linspace(0.01, 2, 200)])
    xy = np.vstack([east, north])
    eta = np.column_stack([xy, np.zeros(len(xy))])
    nu = np.zeros_like(eta)
    nu[:, 0] = 0.1
    # Samples at steps 0, 150 (1.5 m east) and 300 (on the northward leg, still "eastward").
    stats = velocity_turn_angles(eta, nu, DT, every_s=15.0)
    np.testing.assert_allclose(stats.angles_deg, [0.0, 45.0, 90.0], atol=1.0)


def test_samples_at_rest_and_at_the_end_are_left_out():
    eta, nu = straight(n=100)
    nu[:31] = 0.0  # at rest for the first two samples (steps 0 and 30)
    nu[31:] *= 1.0
    stats = velocity_turn_angles(eta, nu, DT, every_s=3.0, min_chord=0.5)
    # Steps 0 and 30 at rest; 60 and 90 are moving, but from step 90 only 0.2 m remains.
    assert stats.samples == 4 and stats.at_rest == 2 and len(stats.angles_deg) == 1


def test_pooled_and_empty():
    a = TurnStats(np.array([10.0, 80.0]), 1, 4)
    b = TurnStats(np.array([50.0]), 0, 2)
    p = pooled([a, b])
    assert p.samples == 6 and p.at_rest == 1 and p.share_above(45.0) == pytest.approx(2 / 3)
    assert math.isnan(TurnStats(np.zeros(0), 3, 3).share_above())


def test_bad_inputs_raise():
    eta, nu = straight(n=10)
    with pytest.raises(ConfigurationError, match="eta"):
        velocity_turn_angles(eta, nu[:-1], DT)
    with pytest.raises(ConfigurationError):
        velocity_turn_angles(eta, nu, 0.0)
