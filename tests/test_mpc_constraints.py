"""Tests of the NMPC's collision geometry and bounds against shapely and hand computation."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from asv.errors import ConfigurationError
from asv.harbour import hull_polygon, make_scenario
from asv.vessel import CYBERSHIP_II
from mpc.constraints import (
    FAR_BOX,
    CollisionAvoidance,
    RateLimits,
    SpeedLimits,
    disc_centres_expr,
    disc_centres_numpy,
    hull_discs,
    nearest_boxes,
    obstacle_boxes,
    separating_halfplanes,
)
from mpc.model import StepInputs

L, B = CYBERSHIP_II.length, CYBERSHIP_II.beam
RNG = np.random.default_rng(3)


def test_hull_discs_by_hand_and_cover_the_hull():
    offsets, radius = hull_discs(L, B, 3)
    assert offsets == pytest.approx((-L / 3, 0.0, L / 3))
    assert radius == pytest.approx(math.hypot(L / 6, B / 2))
    for pose in [(0, 0, 0), (3.0, -1.0, 1.1), (-2, 4, -2.5)]:
        hull = hull_polygon(L, B, pose)
        centres = disc_centres_numpy(np.array([pose]), offsets)[0]
        # Dense points of the hull (boundary and interior) all lie in some disc.
        x0, y0, x1, y1 = hull.bounds
        xx, yy = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
        inside = shapely.contains_xy(hull, xx, yy)
        ring = np.array(
            [
                hull.exterior.interpolate(t, normalized=True).coords[0]
                for t in np.linspace(0, 1, 400)
            ]
        )
        pts = np.vstack([np.column_stack([xx[inside], yy[inside]]), ring])
        d = np.linalg.norm(pts[:, None, :] - centres[None], axis=-1).min(axis=1)
        assert d.max() <= radius + 1e-12
    with pytest.raises(ConfigurationError):
        hull_discs(L, B, 0)


def test_disc_centres_symbolic_matches_numeric():
    offsets, _ = hull_discs(L, B, 3)
    x = ca.SX.sym("x", 6)
    f = ca.Function(
        "c", [x], [ca.vertcat(*[ca.vertcat(*c) for c in disc_centres_expr(x, offsets)])]
    )
    pose = np.array([1.0, 2.0, 0.7, 0, 0, 0])
    np.testing.assert_allclose(
        np.asarray(f(pose)).reshape(3, 2), disc_centres_numpy(pose[None], offsets)[0], atol=1e-14
    )


def test_obstacle_boxes_cover_every_obstacle():
    scenario = make_scenario(11)
    boxes = obstacle_boxes(scenario)
    assert boxes.shape == (len(scenario.obstacles), 4)
    for ob, (cx, cy, hx, hy) in zip(scenario.obstacles, boxes, strict=True):
        bx = box(cx - hx, cy - hy, cx + hx, cy + hy)
        assert bx.buffer(1e-9).contains(ob.polygon)
        if ob.kind != "moored":  # piers and walls are exactly their boxes
            assert bx.symmetric_difference(ob.polygon).area < 1e-9


def test_separating_halfplanes_match_shapely_distance_outside():
    boxes = np.array([[0.0, 0.0, 1.0, 0.5], [5.0, 2.0, 0.2, 1.5]])
    polys = [box(-1.0, -0.5, 1.0, 0.5), box(4.8, 0.5, 5.2, 3.5)]
    pts = RNG.uniform(-4, 9, size=(200, 2))
    planes = separating_halfplanes(boxes, pts, clearance=0.3)  # (200, 2, 3)
    for p, row in zip(pts, planes, strict=True):
        for poly, (nx, ny, b) in zip(polys, row, strict=True):
            assert math.hypot(nx, ny) == pytest.approx(1.0)
            if poly.contains(Point(*p)):
                continue
            # Signed distance of the point to the plane is its distance to the box.
            assert nx * p[0] + ny * p[1] - (b - 0.3) == pytest.approx(
                Point(*p).distance(poly), abs=1e-12
            )
            # The whole box lies on the far side.
            corners = np.array(poly.exterior.coords)
            assert np.all(corners @ np.array([nx, ny]) <= b - 0.3 + 1e-12)


def test_separating_halfplane_from_inside_uses_nearest_face():
    boxes = np.array([[0.0, 0.0, 1.0, 0.5]])
    planes = separating_halfplanes(boxes, np.array([[0.9, 0.1], [-0.2, -0.45]]), 0.25)
    np.testing.assert_allclose(planes[0, 0], [1.0, 0.0, 1.0 + 0.25])  # east face x = 1
    np.testing.assert_allclose(planes[1, 0], [0.0, -1.0, 0.5 + 0.25])  # south face y = -0.5


def test_nearest_boxes_order_and_padding():
    boxes = np.array([[10.0, 0, 1, 1], [0.0, 3.0, 1, 1], [0.0, -20.0, 1, 1]])
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    out = nearest_boxes(boxes, pts, 4)
    np.testing.assert_array_equal(out[0], boxes[1])  # 2 m away
    np.testing.assert_array_equal(out[1], boxes[0])  # 8 m
    np.testing.assert_array_equal(out[2], boxes[2])  # 19 m
    np.testing.assert_array_equal(out[3], FAR_BOX)


def test_speed_limits_widen_to_the_measured_state():
    lim = SpeedLimits(u_max=0.4, u_back_max=0.2, v_max=0.2, r_max=0.15)
    lbx, ubx = np.full((4, 6), -np.inf), np.full((4, 6), np.inf)
    state = np.array([0, 0, 0, 0.5, -0.1, -0.3])  # surge and yaw rate beyond the limits
    lim.variable_bounds(StepInputs(0.0, state, None), lbx, ubx)
    np.testing.assert_allclose(ubx[1:, 3:], [[0.5, 0.2, 0.15]] * 3)
    np.testing.assert_allclose(lbx[1:, 3:], [[-0.2, -0.2, -0.3]] * 3)
    assert np.all(np.isinf(lbx[0])) and np.all(np.isinf(ubx[:, :3]))
    with pytest.raises(ConfigurationError):
        SpeedLimits(u_max=-1.0)


def test_rate_limits_and_collision_validate():
    lo, hi = RateLimits((1.0, 2.0, 3.0)).bounds(0, 3)
    np.testing.assert_array_equal(hi, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(lo, [-1.0, -2.0, -3.0])
    with pytest.raises(ConfigurationError):
        RateLimits((1.0, 0.0, 1.0))
    with pytest.raises(ConfigurationError):
        CollisionAvoidance(mode="maybe")
