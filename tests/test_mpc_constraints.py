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
from mpc.problem import StepInputs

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


def _box_polygon(cx, cy, hx, hy, theta):
    return shapely.affinity.rotate(
        box(cx - hx, cy - hy, cx + hx, cy + hy), theta, origin=(cx, cy), use_radians=True
    )


def test_obstacle_boxes_cover_every_obstacle():
    scenario = make_scenario(11)
    boxes = obstacle_boxes(scenario)
    assert boxes.shape == (len(scenario.obstacles), 5)
    assert np.all(boxes[:, 4] == 0.0)  # the paper's harbour is axis-aligned
    for ob, row in zip(scenario.obstacles, boxes, strict=True):
        bx = _box_polygon(*row)
        assert bx.buffer(1e-9).contains(ob.polygon)
        if ob.kind != "moored":  # piers and walls are exactly their boxes
            assert bx.symmetric_difference(ob.polygon).area < 1e-9


def test_clutter_at_an_angle_gets_a_tight_rotated_box():
    """Varied harbours: every box contains its obstacle, and no box is larger than the
    obstacle's axis-aligned bounds; boats lying at an angle get boxes much smaller than those."""
    from asv.families import CLUTTER_KINDS, family_scenario

    rotated = 0
    for seed in range(6):
        scenario = family_scenario("varied", seed)
        for ob, row in zip(scenario.obstacles, obstacle_boxes(scenario), strict=True):
            bx = _box_polygon(*row)
            assert bx.buffer(1e-6).contains(ob.polygon), (seed, ob.kind)
            assert bx.area <= shapely.envelope(ob.polygon).area + 1e-9
            if row[4] != 0.0:
                assert ob.kind in CLUTTER_KINDS
                assert bx.area < 0.98 * shapely.envelope(ob.polygon).area
                rotated += 1
    assert rotated > 0


def test_separating_halfplanes_of_rotated_boxes_match_shapely_distance():
    boxes = np.array([[0.0, 0.0, 1.0, 0.3, 0.6], [4.0, 1.0, 0.2, 1.5, -1.1]])
    polys = [_box_polygon(*row) for row in boxes]
    pts = RNG.uniform(-4, 8, size=(300, 2))
    planes = separating_halfplanes(boxes, pts, clearance=0.3)
    for p, row in zip(pts, planes, strict=True):
        for poly, (nx, ny, b) in zip(polys, row, strict=True):
            assert math.hypot(nx, ny) == pytest.approx(1.0)
            corners = np.array(poly.exterior.coords)
            assert np.all(corners @ np.array([nx, ny]) <= b - 0.3 + 1e-9)
            if not poly.contains(Point(*p)):
                assert nx * p[0] + ny * p[1] - (b - 0.3) == pytest.approx(
                    Point(*p).distance(poly), abs=1e-9
                )
    # The distances that pick the nearest boxes are the exact ones too.
    far = np.array([[4.0, 1.0 + 1.6 * math.cos(1.1), 0.1, 0.1, 0.0]])
    out = nearest_boxes(np.vstack([boxes, far]), np.array([[2.0, -2.0]]), 3)
    by_distance = sorted(
        range(3), key=lambda i: Point(2.0, -2.0).distance(_box_polygon(*np.vstack([boxes, far])[i]))
    )
    np.testing.assert_array_equal(out, np.vstack([boxes, far])[by_distance])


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


def test_boxes_per_stage_give_each_stage_the_planes_of_its_own_boxes():
    rng = np.random.default_rng(3)
    boxes = np.column_stack(
        [rng.uniform(-2, 2, (6 * 3, 2)), rng.uniform(0.2, 1.0, (18, 2)), rng.uniform(-3, 3, 18)]
    ).reshape(6, 3, 5)  # 6 stages of 3 moving boxes
    centres = rng.uniform(-2.5, 2.5, (6, 4, 2))  # 4 discs a stage, some inside a box
    centres[2, 1] = boxes[2, 0, :2]  # one exactly at a box's centre
    batched = separating_halfplanes(boxes, centres, 0.3)
    assert batched.shape == (6, 4, 3, 3)
    for k in range(6):
        np.testing.assert_allclose(batched[k], separating_halfplanes(boxes[k], centres[k], 0.3))


def test_nearest_boxes_order_and_padding():
    boxes = np.array([[10.0, 0, 1, 1], [0.0, 3.0, 1, 1], [0.0, -20.0, 1, 1]])
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    out = nearest_boxes(boxes, pts, 4)
    np.testing.assert_array_equal(out[0, :4], boxes[1])  # 2 m away
    np.testing.assert_array_equal(out[1, :4], boxes[0])  # 8 m
    np.testing.assert_array_equal(out[2, :4], boxes[2])  # 19 m
    assert np.all(out[:3, 4] == 0.0)  # axis-aligned rows get theta 0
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


# ------------------------------------------- the collision rows, judged on the planned hulls


#: Scenario 3 of the test split: the target (8.7, -5.5) lies in the bay east of the pier at
#: x = 6.8-7.2 (y from -7 to -4). The vessel starts 0.6 m west of that pier, heading east at
#: 0.1 m/s: the straight way to the target runs through the pier.
THROUGH_THE_PIER = np.array([5.6, -5.5, 0.0, 0.1, 0.0, 0.0])


def _goal_only_controller(collision: str):
    """An NMPC that is pulled to the target and nothing else (no clearance cost, no observer):
    only the collision rows can keep its plan off the pier."""
    from mpc.config import ConstraintConfig, ControllerSpec, MpcConfig, ObserverConfig, TermSpec
    from mpc.controller import NmpcController

    terms = (TermSpec("goal_pose", 10.0, (("heading_weight", 0.0),)), TermSpec("effort", 0.05))
    mpc = MpcConfig(
        constraints=ConstraintConfig(collision=collision), observer=ObserverConfig(enabled=False)
    )
    return NmpcController(ControllerSpec("goal-only", terms, mpc=mpc))


def _planned_hulls(collision: str):
    """The shapely hull of every planned pose x_1..x_N of one solve (x_0 is measured), and
    the scenario."""
    from asv.dataset import scenario_seed

    scenario = make_scenario(scenario_seed(0, "test", 3))
    ctl = _goal_only_controller(collision)
    ctl.reset(scenario)
    ctl.act(0.0, THROUGH_THE_PIER)
    assert ctl.step_diagnostics()["status"] == 0.0, "the solve converged"
    return [hull_polygon(L, B, tuple(x[:3])) for x in ctl.last_plan[1:]], scenario


def test_with_collision_rows_every_planned_hull_keeps_the_margin_from_obstacles():
    from mpc.config import ConstraintConfig

    hulls, scenario = _planned_hulls("hard")
    assert not hull_polygon(L, B, tuple(THROUGH_THE_PIER[:3])).intersects(scenario.obstacle_union)
    gaps = [shapely.distance(h, scenario.obstacle_union) for h in hulls]
    # The discs cover the hull and keep `margin` from every box, so the hull does too.
    assert min(gaps) >= ConstraintConfig().margin - 1e-6
    # ... and the plan still heads for the target (it is not standing still far away).
    assert hulls[-1].centroid.x > THROUGH_THE_PIER[0] + 0.05


@pytest.mark.parametrize("how", ["collision off", "rows removed"])
def test_without_collision_rows_the_plan_runs_into_the_pier(how, monkeypatch):
    """The same solve without the rows: by configuration, or with the term's rows taken out
    of the NLP (what a broken constraint builder would do)."""
    if how == "rows removed":
        monkeypatch.setattr(CollisionAvoidance, "stage", lambda self, s, slack: None)
    hulls, scenario = _planned_hulls("off" if how == "collision off" else "hard")
    overlap = [h.intersection(scenario.obstacle_union).area for h in hulls]
    assert max(overlap) > 0.01 * L * B  # a planned hull is inside the pier, not touching it
