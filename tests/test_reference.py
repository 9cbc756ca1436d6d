"""asv.reference on paths that put two stops closer than the arc-length sampling.

Two corners that admit no arc are stops; when they lie closer than ``sample_ds`` the interval
between them has zero speed at both ends. Its duration must be a physically sensible
rest-to-rest hop (accelerate, brake), not 2 ds / 1e-12 s (which asked numpy for terabytes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv.reference import ReferenceConfig, build_reference, round_corners
from asv.vessel import CYBERSHIP_II, vessel_model

MODEL = vessel_model(CYBERSHIP_II)
CFG = ReferenceConfig()


def rest_to_rest(distance: float, v_max: float, a_max: float) -> float:
    """Time to cover ``distance`` from rest to rest under speed and acceleration limits."""
    if distance >= v_max**2 / a_max:
        return distance / v_max + v_max / a_max
    return 2 * math.sqrt(distance / a_max)


def turn_time(angle: float) -> float:
    r, a = CFG.max_yaw_rate, CFG.max_yaw_accel
    return abs(angle) / r + r / a if abs(angle) >= r * r / a else 2 * math.sqrt(abs(angle) / a)


@pytest.mark.parametrize("gap", [0.005, 1e-6])
def test_two_stops_closer_than_sample_ds_give_a_short_finite_reference(gap):
    # 1 m east, a jog of `gap` north (two 90 degree corners with no room for an arc), 1 m east.
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, gap], [2.0, gap]])
    pieces = round_corners(points, None, CFG)
    assert [stop for _, _, stop in pieces] == [True, True, False]  # the case under test
    ref = build_reference(points, 0.0, MODEL, config=CFG)
    assert np.all(np.isfinite(ref.eta)) and np.all(np.isfinite(ref.tau_ff))
    # Independent account: two 1 m rest-to-rest legs, two turns on the spot, the hop across
    # the gap from rest to rest at max_accel, and the second of rest at each end.
    expected = (
        2 * rest_to_rest(1.0, CFG.max_speed, CFG.max_accel)
        + 2 * turn_time(math.pi / 2)
        + 2 * math.sqrt(gap / CFG.max_accel)
        + 2.0
    )
    assert ref.duration == pytest.approx(expected, abs=2 * CFG.dt)
    assert np.all(np.abs(ref.tau_ff) <= CFG.thrust_budget * np.asarray(MODEL.tau_max))
    # The hop moves the vessel across the gap without a jump.
    assert np.max(np.linalg.norm(np.diff(ref.eta[:, :2], axis=0), axis=1)) < 0.3 * CFG.dt
    assert ref.eta[-1, :2] == pytest.approx([2.0, gap], abs=1e-9)


def test_turning_on_the_way_sets_off_at_once():
    # A straight 4 m run east from a spawn heading north (90 degrees to turn).
    points = np.array([[0.0, 0.0], [4.0, 0.0]])
    spot = build_reference(points, math.pi / 2, MODEL, config=CFG)
    moving = build_reference(
        points, math.pi / 2, MODEL, config=ReferenceConfig(turn_while_moving=True)
    )
    # On the spot the vessel stays put for the whole turn (after the second of rest); on the
    # way it is moving before a quarter of that turn is over.
    turn = turn_time(math.pi / 2)
    still = spot.t[np.linalg.norm(spot.eta[:, :2] - spot.eta[0, :2], axis=1) < 1e-6]
    assert still[-1] >= 1.0 + 0.9 * turn
    started = moving.t[np.linalg.norm(moving.eta[:, :2] - moving.eta[0, :2], axis=1) > 1e-3]
    assert started[0] < 1.0 + 0.25 * turn
    for ref in (spot, moving):
        assert ref.eta[0, 2] == pytest.approx(math.pi / 2, abs=1e-3)
        assert ref.eta[-1, 2] == pytest.approx(0.0, abs=1e-3)
        assert np.max(np.abs(ref.tau_ff) / MODEL.tau_max) <= CFG.thrust_budget + 1e-9
    # Setting off sideways needs the sway force the budget has: here the thrust check slows
    # the whole reference, so it is longer (expert-rules builds both and flies the shorter).
    assert moving.config.max_speed < spot.config.max_speed
