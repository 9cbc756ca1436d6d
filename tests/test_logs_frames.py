"""Frame conventions of logs (asv.logs.frames) against hand-made cases and the vessel model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.logs.frames import LogFrame, quaternion_yaw, yaw_quaternion
from asv.vessel import CYBERSHIP_II, vessel_model, wrap_angle


def test_project_body_frame_is_flu():
    # The claim the whole module rests on: positive sway v moves a vessel heading east (psi 0)
    # north, i.e. to its left (port), and positive r turns it counter-clockwise: FLU, z up.
    model = vessel_model(CYBERSHIP_II)
    sway = model.step([0, 0, 0, 0, 0.1, 0], np.zeros(3), 0.5)
    assert sway[1] > 0.01 and abs(sway[0]) < 1e-3
    yaw = model.step([0, 0, 0, 0, 0, 0.1], np.zeros(3), 0.5)
    assert yaw[2] > 0.01
    # Positive sway force pushes to port as well.
    push = model.step([0, 0, 0, 0, 0, 0], [0, 1.0, 0], 1.0)
    assert push[1] > 0


def test_enu_without_origin_is_identity():
    frame = LogFrame()
    out = frame.pose_to_world([1.0, -2.0], [3.0, 4.0], [0.5, 3.5])
    np.testing.assert_allclose(out, [[1, 3, 0.5], [-2, 4, wrap_angle(3.5)]])
    np.testing.assert_allclose(frame.body_to_project([[0.1, 0.2, 0.3]]), [[0.1, 0.2, 0.3]])


def test_origin_places_the_log_frame_in_the_harbour():
    # The log's odom frame sits at (10, 5) with its x axis pointing north.
    frame = LogFrame(origin=(10.0, 5.0, math.pi / 2))
    out = frame.pose_to_world([1.0, 0.0], [0.0, 2.0], [0.0, math.pi / 2])
    np.testing.assert_allclose(out, [[10, 6, math.pi / 2], [8, 5, math.pi]], atol=1e-12)
    # The body frame does not move with the world frame's origin.
    np.testing.assert_allclose(frame.body_to_project([[0.3, -0.1, 0.2]]), [[0.3, -0.1, 0.2]])


def test_ned_frd_log():
    # A vessel 3 m north and 1 m east of the origin heading north (NED yaw 0), moving to
    # starboard (v = +0.2 in FRD), turning clockwise (r = +0.1 about z down).
    frame = LogFrame("ned")
    np.testing.assert_allclose(frame.pose_to_world([3.0], [1.0], [0.0]), [[1, 3, math.pi / 2]])
    # East in NED is yaw pi/2: ENU yaw 0.
    np.testing.assert_allclose(frame.pose_to_world([0.0], [0.0], [math.pi / 2]), [[0, 0, 0]])
    np.testing.assert_allclose(frame.body_to_project([[0.5, 0.2, 0.1]]), [[0.5, -0.2, -0.1]])
    # A sway force to starboard and a clockwise moment: to port negative, yaw moment negative.
    np.testing.assert_allclose(frame.body_to_project([[1.0, 0.4, 0.2]]), [[1.0, -0.4, -0.2]])


@pytest.mark.parametrize("convention", ["enu", "ned"])
def test_world_to_log_inverts_pose_to_world(convention):
    rng = np.random.default_rng(3)
    frame = LogFrame(convention, origin=(-7.0, 12.0, 2.1))
    eta = np.column_stack(
        [rng.uniform(-20, 20, 50), rng.uniform(-20, 20, 50), rng.uniform(-3, 3, 50)]
    )
    log = frame.world_to_log(eta)
    back = frame.pose_to_world(log[:, 0], log[:, 1], log[:, 2])
    np.testing.assert_allclose(back[:, :2], eta[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - eta[:, 2]), 0, atol=1e-9)
    nu = rng.normal(size=(50, 3))
    np.testing.assert_allclose(frame.body_to_project(frame.project_to_body(nu)), nu)


def test_quaternion_yaw_hand_made():
    half = math.radians(15)
    assert quaternion_yaw([[0, 0, math.sin(half), math.cos(half)]])[0] == pytest.approx(
        math.radians(30)
    )
    # Not of unit length: the same rotation.
    assert quaternion_yaw([[0, 0, 2 * math.sin(half), 2 * math.cos(half)]])[0] == pytest.approx(
        math.radians(30)
    )
    # Roll 10 deg after a yaw of 30 deg (ZYX): the yaw is still 30 deg. q = q_yaw * q_roll.
    cy, sy, cr, sr = (
        math.cos(half),
        math.sin(half),
        math.cos(math.radians(5)),
        math.sin(math.radians(5)),
    )
    q = [cy * sr, sy * sr, sy * cr, cy * cr]  # (x, y, z, w) of q_z(30) * q_x(10)
    assert quaternion_yaw([q])[0] == pytest.approx(math.radians(30))


def test_yaw_quaternion_round_trip():
    yaw = np.linspace(-3.1, 3.1, 9)
    q = yaw_quaternion(yaw)
    np.testing.assert_allclose(q[:, :2], 0, atol=1e-15)
    np.testing.assert_allclose(quaternion_yaw(q), yaw, atol=1e-12)
    assert yaw_quaternion([]).shape == (0, 4)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"convention": "nwu"},
        {"origin": (0.0, 0.0)},
        {"origin": (math.nan, 0.0, 0.0)},
        {"origin": (5000.0, 0.0, 0.0)},
        {"origin": ("a", 0, 0)},
    ],
)
def test_bad_frames_are_refused(kwargs):
    with pytest.raises(ConfigurationError):
        LogFrame(**kwargs)
