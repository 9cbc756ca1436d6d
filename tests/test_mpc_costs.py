"""Each cost term's value on a hand-built case, computed by hand in this file."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from shapely.geometry import Point, box

from asv.errors import ConfigurationError
from mpc.constraints import separating_halfplanes
from mpc.costs import (
    TERMS,
    Clearance,
    Effort,
    GoalPose,
    HeadingAlignment,
    LearnedReward,
    Smoothness,
    SoftValueTerminal,
    Velocity,
    build_term,
    gate_value,
)
from mpc.field import FieldGrid, coeffs_to_vector, field_numpy, fit_coefficients
from mpc.problem import BuildContext, StageSymbols, StepInputs

TAU_MAX = (2.0, 1.5, 1.5)
OFFSETS, RADIUS = (-0.4, 0.0, 0.4), 0.25


def context(horizon=3, n_boxes=2, grid=None) -> BuildContext:
    return BuildContext(
        horizon=horizon,
        dt=0.2,
        tau_max=TAU_MAX,
        disc_offsets=OFFSETS,
        disc_radius=RADIUS,
        n_boxes=n_boxes,
        reward_grid=grid,
        value_grid=grid,
    )


def evaluate(term, x, u=None, u_prev=None, params=None, k=1, ctx=None, terminal=False):
    """The term's stage (or terminal) expression evaluated at numbers."""
    ctx = ctx or context()
    xs, us, ups = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("up", 3)
    params = params or {}
    psyms = {name: ca.SX.sym(name, np.size(v)) for name, v in params.items()}
    st = StageSymbols(k, xs, None if terminal else us, None if terminal else ups, psyms, ctx)
    expr = term.terminal(st) if terminal else term.stage(st)
    if expr is None:
        return None
    f = ca.Function("f", [xs, us, ups, *psyms.values()], [expr])
    args = [x, np.zeros(3) if u is None else u, np.zeros(3) if u_prev is None else u_prev]
    return float(f(*args, *[np.ravel(v) for v in params.values()]))


def test_effort_by_hand():
    value = evaluate(Effort(), np.zeros(6), u=[1.0, -0.75, 0.3])
    assert value == pytest.approx(0.25 + 0.25 + 0.04, abs=1e-14)


def test_smoothness_by_hand():
    value = evaluate(Smoothness(), np.zeros(6), u=[1.0, 0.0, 0.3], u_prev=[0.0, 0.75, 0.0])
    assert value == pytest.approx(0.25 + 0.25 + 0.04, abs=1e-14)


def test_goal_pose_by_hand():
    # 0.3 m east and 0.4 m north of the vessel: d = 0.5 m = delta; heading off by 90 deg.
    target = np.array([1.3, 2.4, 0.3 + math.pi / 2])
    x = np.array([1.0, 2.0, 0.3, 0, 0, 0])
    term = GoalPose(delta=0.5, heading_weight=2.0, terminal_factor=3.0)
    pos = 0.25 * (math.sqrt(2.0) - 1.0)  # delta^2 (sqrt(1 + d^2/delta^2) - 1)
    stage = evaluate(term, x, params={"target": target})
    assert stage == pytest.approx(pos + 2.0 * 1.0, abs=1e-12)
    terminal = evaluate(term, x, params={"target": target}, terminal=True)
    assert terminal == pytest.approx(3.0 * (pos + 2.0), abs=1e-12)
    # Far away the position cost grows like delta * d (bounded pull).
    far = evaluate(
        GoalPose(delta=0.5, heading_weight=0.0), [101.3, 2.4, 0, 0, 0, 0], params={"target": target}
    )
    assert far == pytest.approx(0.5 * 100.0, rel=1e-2)


@pytest.mark.parametrize(
    ("psi", "expected"), [(0.0, 1.0), (math.pi / 2, 0.0), (math.pi / 4, 1 - math.sqrt(0.5))]
)
def test_heading_alignment_by_hand(psi, expected):
    # Target 3 m due north, bay axis north, blend 1 m: reference direction (0, 4) / 4 = north.
    target = np.array([2.0, 3.0, math.pi / 2])
    x = np.array([2.0, 0.0, psi, 0, 0, 0])
    value = evaluate(HeadingAlignment(blend_length=1.0), x, params={"target": target})
    assert value == pytest.approx(expected, abs=1e-6)


def test_heading_alignment_turns_to_bay_axis_at_the_target():
    target = np.array([2.0, 3.0, math.pi / 2])
    at_target = np.array([2.0, 3.0, 0.0, 0, 0, 0])  # on the target, bow east
    value = evaluate(HeadingAlignment(blend_length=1.0), at_target, params={"target": target})
    assert value == pytest.approx(1.0, abs=1e-6)  # bay axis is north: 90 deg off


def test_velocity_by_hand():
    x = np.array([0, 0, 0, 0.2, -0.05, 0.1])
    term = Velocity(scale=(0.1, 0.05, 0.2), terminal_factor=2.0)
    expected = 4.0 + 1.0 + 0.25
    assert evaluate(term, x) == pytest.approx(expected, abs=1e-12)
    assert evaluate(term, x, terminal=True) == pytest.approx(2 * expected, abs=1e-12)
    assert evaluate(Velocity(stage_cost=False, terminal_factor=1.0), x) is None


def test_clearance_by_hand():
    # One pier-like box; the vessel (heading east) 0.2 m beyond the constraint from it.
    boxes = np.array([[0.0, 2.0, 0.2, 1.0], [100.0, 100.0, 1.0, 1.0]])  # 2nd: far away
    clearance = RADIUS + 0.05
    x = np.array([0.0, 1.0 - clearance - 0.2, 0.0, 0, 0, 0])  # below the box's south face
    centres = np.array([[x[0] + a, x[1]] for a in OFFSETS])
    planes = separating_halfplanes(boxes, centres, clearance)  # (discs, boxes, 3)
    params = {"halfplanes": np.tile(planes.reshape(1, -1), (3, 1)).ravel()}  # 3 stages
    term = Clearance(distance=0.3, eps=0.02)
    value = evaluate(term, x, params=params)

    def hinge(z):
        return 0.5 * (z + math.sqrt(z * z + 0.02**2))

    # Against shapely: the distance of a disc centre to a separating half-plane through the
    # nearest box point equals its Euclidean distance to the box.
    expected = 0.0
    for c in centres:
        for x0, y0, x1, y1 in [(-0.2, 1.0, 0.2, 3.0), (99.0, 99.0, 101.0, 101.0)]:
            d = Point(*c).distance(box(x0, y0, x1, y1)) - clearance
            expected += hinge(0.3 - d) ** 2
    assert value == pytest.approx(expected / 0.09, rel=1e-9)
    assert 0.0 < value < 3.0


def _field_case():
    xc = 4.0 + (np.arange(40) - 19.5) * 0.1
    yc = -3.0 + (np.arange(40) - 19.5) * 0.1
    xw, yw = np.meshgrid(xc, yc)
    values = np.sin(0.8 * (xw - 4.0)) + 0.3 * (yw + 3.0) ** 2
    grid = FieldGrid.covering(xc - 4.0, yc + 3.0)
    coeffs = fit_coefficients(values, xc, yc, grid)
    return grid, coeffs, (4.0, -3.0)


@pytest.mark.parametrize(
    ("term_cls", "kind"), [(LearnedReward, "reward"), (SoftValueTerminal, "value")]
)
def test_field_terms_equal_minus_the_field(term_cls, kind):
    grid, coeffs, centre = _field_case()
    ctx = context(grid=grid)
    params = {f"{kind}_coeffs": coeffs_to_vector(coeffs), f"{kind}_centre": np.array(centre)}
    term = term_cls(outside_weight=7.0)
    terminal = kind == "value"
    for px, py in [(4.3, -2.9), (3.0, -4.5), (5.9, -1.2)]:
        got = evaluate(term, [px, py, 0, 0, 0, 0], params=params, ctx=ctx, terminal=terminal)
        want = -field_numpy(px - centre[0], py - centre[1], coeffs, grid)
        assert got == pytest.approx(float(want), abs=1e-10)
    # 0.5 m beyond the window's east edge: the linear continuation plus 7 * 0.5^2.
    px = centre[0] + grid.x1 + 0.5
    got = evaluate(term, [px, centre[1], 0, 0, 0, 0], params=params, ctx=ctx, terminal=terminal)
    want = -field_numpy(px - centre[0], 0.0, coeffs, grid) + 7.0 * 0.25
    assert got == pytest.approx(float(want), abs=1e-10)
    # Each field term contributes only where it should.
    other = evaluate(term, [4, -3, 0, 0, 0, 0], params=params, ctx=ctx, terminal=not terminal)
    assert other is None


def test_gate_value():
    assert gate_value(5.0, None, 0.5) == 1.0
    assert gate_value(0.9, 1.5, 0.5) == 1.0
    assert gate_value(1.5, 1.5, 0.5) == 0.0
    assert gate_value(1.25, 1.5, 0.5) == pytest.approx(0.5)  # smoothstep midpoint
    state = np.array([0.0, 0.0, 0, 0, 0, 0])

    class S:
        target = (1.25, 0.0, 0.0)

    assert GoalPose(active_within=1.5).gate(StepInputs(0.0, state, S())) == pytest.approx(0.5)


def test_registry_and_errors():
    assert set(TERMS) == {
        "learned_reward",
        "soft_value",
        "cost_to_go",
        "goal_pose",
        "heading_alignment",
        "velocity",
        "effort",
        "smoothness",
        "clearance",
        "slow_zone",
    }
    assert isinstance(build_term("goal_pose", {"delta": 1.0}), GoalPose)
    with pytest.raises(ConfigurationError, match="unknown cost term 'goal'.*goal_pose"):
        build_term("goal", {})
    with pytest.raises(ConfigurationError, match="no option.*'radius'"):
        build_term("clearance", {"radius": 1.0})
    with pytest.raises(ConfigurationError, match="delta"):
        build_term("goal_pose", {"delta": -1.0})
    with pytest.raises(ConfigurationError, match="scale"):
        build_term("velocity", {"scale": [1.0, 2.0]})
    with pytest.raises(ConfigurationError, match="ramp"):
        build_term("goal_pose", {"active_within": 0.3, "ramp": 0.5})
