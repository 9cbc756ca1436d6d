"""Tests of asv.harbour against geometry computed by hand or with shapely directly.

The reference layout below is written again from the paper's description (eight
3 m x 3 m bays, four per side, directly opposite across an 8 m waterway, rectangular piers
between them) and the frame conventions in the module docstring; it never calls
``harbour_bays`` or ``static_structure``.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from asv.errors import ConfigurationError, ScenarioError
from asv.harbour import (
    DockingTolerance,
    HarbourConfig,
    Obstacle,
    Scenario,
    harbour_bays,
    hull_polygon,
    make_scenario,
    occupancy_grid,
    scenario_from_dict,
    scenario_to_dict,
    static_structure,
)
from asv.vessel import CYBERSHIP_II, VesselParams

CFG = HarbourConfig()
L, B = CYBERSHIP_II.length, CYBERSHIP_II.beam


# ------------------------------------------------------------------ independent references
def ref_bay_box(index: int, cfg: HarbourConfig = CFG) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of bay ``index``: north row 0..n-1, then south row, W to E."""
    n = cfg.n_bays_per_side
    k, north = index % n, index < n
    x0 = cfg.pier_width + k * (cfg.bay_width + cfg.pier_width)
    half = cfg.waterway_width / 2
    if north:
        return (x0, half, x0 + cfg.bay_width, half + cfg.bay_depth)
    return (x0, -half - cfg.bay_depth, x0 + cfg.bay_width, -half)


def ref_target(index: int, cfg: HarbourConfig = CFG) -> tuple[float, float, float]:
    x0, y0, x1, y1 = ref_bay_box(index, cfg)
    psi = math.pi / 2 if index < cfg.n_bays_per_side else -math.pi / 2
    return (0.5 * (x0 + x1), 0.5 * (y0 + y1), psi)


def ref_hull(length: float, beam: float, pose) -> Polygon:
    """Box with a bow tapering over the forward quarter, rotated and translated by hand."""
    x, y, psi = (float(v) for v in pose[:3])
    body = [
        (-length / 2, -beam / 2),
        (length / 4, -beam / 2),
        (length / 2, 0.0),
        (length / 4, beam / 2),
        (-length / 2, beam / 2),
    ]
    c, s = math.cos(psi), math.sin(psi)
    return Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])


def ref_union(scenario: Scenario):
    return shapely.union_all([o.polygon for o in scenario.obstacles])


@pytest.fixture(scope="module")
def scenarios() -> list[Scenario]:
    return [make_scenario(seed) for seed in range(40)]


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return make_scenario(0)


# ------------------------------------------------------------------------------- layout
def test_eight_bays_of_three_by_three_metres():
    bays = harbour_bays(CFG)
    assert len(bays) == 8
    assert [b.index for b in bays] == list(range(8))
    for bay in bays:
        x0, y0, x1, y1 = bay.polygon.bounds
        assert x1 - x0 == pytest.approx(3.0, abs=1e-12)
        assert y1 - y0 == pytest.approx(3.0, abs=1e-12)
        assert bay.polygon.area == pytest.approx(9.0, abs=1e-12)  # a rectangle
        assert bay.polygon.bounds == pytest.approx(ref_bay_box(bay.index), abs=1e-12)


def test_four_bays_per_side_directly_opposite_across_eight_metre_waterway():
    bays = harbour_bays(CFG)
    north = [b for b in bays if b.side == +1]
    south = [b for b in bays if b.side == -1]
    assert [b.index for b in north] == [0, 1, 2, 3]
    assert [b.index for b in south] == [4, 5, 6, 7]
    for b in north:
        assert b.polygon.bounds[1] > 0
    for b in south:
        assert b.polygon.bounds[3] < 0
    # Near edges of the two rows are 8 m apart, centred on y = 0.
    north_near = min(b.polygon.bounds[1] for b in north)
    south_near = max(b.polygon.bounds[3] for b in south)
    assert north_near - south_near == pytest.approx(8.0, abs=1e-12)
    assert north_near == pytest.approx(4.0) and south_near == pytest.approx(-4.0)
    # West to east, and each north bay has its twin directly opposite (same x range).
    xs = [b.polygon.bounds[0] for b in north]
    assert xs == sorted(xs)
    for bn, bs in zip(north, south, strict=True):
        assert bn.polygon.bounds[0] == pytest.approx(bs.polygon.bounds[0], abs=1e-12)
        assert bn.polygon.bounds[2] == pytest.approx(bs.polygon.bounds[2], abs=1e-12)


def test_targets_are_bay_centres_bow_into_the_bay():
    for bay in harbour_bays(CFG):
        assert bay.target == pytest.approx(ref_target(bay.index), abs=1e-12)
        c = bay.polygon.centroid
        assert (c.x, c.y) == pytest.approx(bay.target[:2], abs=1e-12)
        # The bow points away from the waterway: one metre ahead is deeper into the bay.
        x, y, psi = bay.target
        assert abs(y + math.sin(psi)) > abs(y)


def test_rectangular_pier_between_each_pair_of_neighbouring_bays():
    bays = harbour_bays(CFG)
    piers = [o.polygon for o in static_structure(CFG) if o.kind == "pier"]
    assert piers, "no pier obstacles"
    for pier in piers:  # rectangles
        x0, y0, x1, y1 = pier.bounds
        assert pier.area == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-12)
    for side_bays in (bays[:4], bays[4:]):
        for a, b in zip(side_bays[:-1], side_bays[1:], strict=True):
            ax0, ay0, ax1, ay1 = a.polygon.bounds
            bx0, _, _, _ = b.polygon.bounds
            gap = box(ax1, ay0, bx0, ay1)  # the strip between the two bays
            assert bx0 > ax1, "neighbouring bays must be separated"
            matches = [p for p in piers if p.intersection(gap).area > 0.999 * gap.area]
            assert len(matches) == 1, f"no pier fills the gap between bays {a.index}, {b.index}"
            assert matches[0].bounds == pytest.approx(gap.bounds, abs=1e-12)


def test_bays_do_not_overlap_obstacles(scenarios):
    static = shapely.union_all([o.polygon for o in static_structure(CFG)])
    for bay in harbour_bays(CFG):
        assert bay.polygon.intersection(static).area == pytest.approx(0.0, abs=1e-12)
    # Only the moored vessels enter a bay, and only the bays they occupy.
    for sc in scenarios[:5]:
        for o in sc.obstacles:
            if o.kind == "moored":
                continue
            for bay in harbour_bays(sc.config):
                assert bay.polygon.intersection(o.polygon).area == pytest.approx(0.0, abs=1e-12)


def test_basin_is_closed(scenario):
    union = ref_union(scenario)
    x_lo, x_hi = -CFG.end_margin, CFG.row_length + CFG.end_margin  # waterway ends
    for x in (x_lo - 0.01, x_hi + 0.01):
        for y in (-3.9, 0.0, 3.9):
            assert union.contains(Point(x, y)), (x, y)
    # Beyond the back of the bays there is a wall too.
    for bay in harbour_bays(CFG):
        x0, y0, x1, y1 = bay.polygon.bounds
        y_back = y1 + 0.01 if bay.side > 0 else y0 - 0.01
        assert union.contains(Point(0.5 * (x0 + x1), y_back))
    # The free water connected to the waterway stays inside the walls.
    free = box(*CFG.bounds).difference(union)
    parts = list(getattr(free, "geoms", [free]))
    water = [p for p in parts if p.contains(Point(7.0, 0.0))]
    assert len(water) == 1
    wx0, wy0, wx1, wy1 = water[0].bounds
    assert wx0 >= x_lo - 1e-9 and wx1 <= x_hi + 1e-9
    assert wy0 >= -(4.0 + 3.0) - 1e-9 and wy1 <= 4.0 + 3.0 + 1e-9
    # The outer bounds are those of the walls, no further.
    bx0, by0, bx1, by1 = CFG.bounds
    assert union.bounds == pytest.approx((bx0, by0, bx1, by1), abs=1e-12)


# ---------------------------------------------------------------------------- scenarios
def test_make_scenario_is_deterministic_for_a_seed():
    a, b = make_scenario(7), make_scenario(7)
    assert a == b
    assert a.spawn == b.spawn and a.occupied == b.occupied and a.goal_bay == b.goal_bay


def test_different_seeds_give_different_scenarios(scenarios):
    spawns = {sc.spawn for sc in scenarios}
    assert len(spawns) == len(scenarios)
    assert len({sc.occupied for sc in scenarios}) > 10


def test_exactly_n_occupied_bays_each_with_a_moored_vessel(scenarios):
    for sc in scenarios:
        assert len(sc.occupied) == CFG.n_occupied == 4
        assert list(sc.occupied) == sorted(set(sc.occupied))
        assert all(0 <= i < 8 for i in sc.occupied)
        moored = [o.polygon for o in sc.obstacles if o.kind == "moored"]
        assert len(moored) == 4
        for index in range(8):
            bay = box(*ref_bay_box(index))
            inside = [m for m in moored if bay.contains(m)]
            touching = [m for m in moored if m.intersection(bay).area > 0]
            if index in sc.occupied:
                assert len(inside) == 1 and len(touching) == 1, (sc.seed, index)
            else:
                assert touching == [], (sc.seed, index)


def test_n_occupied_other_values():
    for n in (0, 1, 7):
        sc = make_scenario(3, HarbourConfig(n_occupied=n))
        assert len(sc.occupied) == n
        assert sum(o.kind == "moored" for o in sc.obstacles) == n
        assert sc.goal_bay not in sc.occupied


def test_goal_is_nearest_free_bay_from_spawn(scenarios):
    for sc in scenarios:
        free = [i for i in range(8) if i not in sc.occupied]
        dist = [
            math.hypot(ref_target(i)[0] - sc.spawn[0], ref_target(i)[1] - sc.spawn[1]) for i in free
        ]
        expected = free[int(np.argmin(dist))]  # argmin takes the first (lowest index) on ties
        assert sc.goal_bay == expected, sc.seed
        assert sc.goal_bay not in sc.occupied
        assert sc.target == pytest.approx(ref_target(expected), abs=1e-12)
        assert sc.goal_polygon.bounds == pytest.approx(ref_bay_box(expected), abs=1e-12)


def test_target_heading_north_and_south(scenarios):
    sides = set()
    for sc in scenarios:
        north = sc.goal_bay < 4
        sides.add(north)
        assert sc.target[2] == pytest.approx(math.pi / 2 if north else -math.pi / 2, abs=1e-15)
        assert (sc.target[1] > 0) == north
    assert sides == {True, False}, "the scenarios should exercise both rows"


def test_spawn_footprint_keeps_clearance(scenarios):
    for sc in scenarios:
        x, y, psi = sc.spawn
        assert -math.pi < psi <= math.pi
        assert CFG.spawn_x_margin <= x <= CFG.row_length - CFG.spawn_x_margin
        assert abs(y) <= CFG.spawn_y_half_width
        foot = ref_hull(L, B, sc.spawn)
        assert foot.distance(ref_union(sc)) >= CFG.spawn_clearance


def test_spawn_clearance_is_exact_when_it_binds():
    # Seed and configuration found by search: the clearance binds against the quay faces.
    cfg = HarbourConfig(spawn_clearance=2.5, spawn_y_half_width=3.9, spawn_max_tries=20000)
    sc = make_scenario(749, cfg)
    assert ref_hull(L, B, sc.spawn).distance(ref_union(sc)) >= cfg.spawn_clearance


def test_vessel_dimensions_recorded(scenario):
    assert scenario.vessel_length == L and scenario.vessel_beam == B
    big = VesselParams(length=2.0, beam=0.6)
    sc = make_scenario(0, vessel=big)
    assert (sc.vessel_length, sc.vessel_beam) == (2.0, 0.6)


# ------------------------------------------------------------------ impossible configurations
def test_all_bays_occupied_raises():
    with pytest.raises(ConfigurationError, match="n_occupied=8"):
        HarbourConfig(n_occupied=8)
    with pytest.raises(ConfigurationError):
        HarbourConfig(n_occupied=-1)


def test_vessel_larger_than_bay_raises():
    with pytest.raises(ConfigurationError, match="does not fit"):
        make_scenario(0, vessel=VesselParams(length=3.5))
    with pytest.raises(ConfigurationError, match="does not fit"):
        make_scenario(0, vessel=VesselParams(beam=3.0))


def test_moored_vessel_too_big_raises():
    with pytest.raises(ConfigurationError, match="moored"):
        HarbourConfig(moored_length=3.0)
    with pytest.raises(ConfigurationError, match="moored"):
        HarbourConfig(moored_beam=3.2)


def test_spawn_region_without_free_pose_raises():
    with pytest.raises(ScenarioError, match="clearance"):
        make_scenario(0, HarbourConfig(spawn_clearance=5.0, spawn_max_tries=50))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_bays_per_side": 0},
        {"bay_width": 0.0},
        {"waterway_width": -1.0},
        {"spawn_y_half_width": 4.0},
        {"spawn_y_half_width": 0.0},
        {"spawn_clearance": -0.1},
        {"spawn_max_tries": 0},
    ],
)
def test_invalid_harbour_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        HarbourConfig(**kwargs)


FLOAT_FIELDS = [
    f.name for f in dataclasses.fields(HarbourConfig) if isinstance(getattr(CFG, f.name), float)
]


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", FLOAT_FIELDS)
def test_non_finite_harbour_field_is_refused_by_name(name, value):
    """NaN and inf must not reach shapely/GEOS: every float field is checked, by name."""
    with pytest.raises(ConfigurationError, match=rf"HarbourConfig\.{name} must be finite"):
        HarbourConfig(**{name: value})


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"end_margin": -5.0}, "end_margin"),
        ({"moored_length": -2.0}, "moored_length"),
        ({"moored_beam": 0.0}, "moored_beam"),
        ({"spawn_x_margin": -1.0}, "spawn_x_margin"),
        ({"pier_width": -0.4}, "pier_width"),
        ({"wall_thickness": 0.0}, "wall_thickness"),
        ({"n_bays_per_side": 2.5}, "n_bays_per_side"),
        ({"n_occupied": True}, "n_occupied"),
        ({"spawn_max_tries": "10"}, "spawn_max_tries"),
    ],
)
def test_harbour_field_of_wrong_sign_or_type_is_refused_by_name(kwargs, field):
    with pytest.raises(ConfigurationError, match=rf"HarbourConfig\.{field}"):
        HarbourConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_bays_per_side": 2**63 - 1}, r"n_bays_per_side must be in 1\.\.16"),
        ({"n_bays_per_side": 10**6}, r"n_bays_per_side must be in 1\.\.16"),
        ({"n_bays_per_side": 2**200}, r"n_bays_per_side must be in 1\.\.16"),
        ({"waterway_width": 1e308}, r"waterway_width must be finite and at most 100 m"),
        ({"bay_width": 100.5}, r"bay_width must be finite and at most 100 m"),
        ({"end_margin": 2**80}, r"end_margin must be finite and at most 100 m"),
        ({"spawn_max_tries": 10**9}, r"spawn_max_tries must be in 1\.\.100000"),
        # Every field within its bound, but 16 bays of 70 m make a 1.1 km row.
        ({"n_bays_per_side": 16, "bay_width": 70.0}, r"beyond 1000 m from the origin"),
    ],
)
def test_harbour_config_beyond_its_bounds_is_refused_before_any_geometry(kwargs, message):
    with pytest.raises(ConfigurationError, match=message) as info:
        HarbourConfig(**kwargs)
    assert "\n" not in str(info.value)


def test_harbour_config_bounds_admit_the_largest_legal_layout():
    """The bounds are inclusive: 16 bays per side and a 100 m waterway are legal, and the
    largest varied layout (asv.families.VARIED) lies well inside them."""
    big = HarbourConfig(n_bays_per_side=16, waterway_width=100.0, end_margin=100.0)
    assert big.n_bays == 32 and max(map(abs, big.bounds)) < 1000.0
    varied = HarbourConfig(
        n_bays_per_side=6, bay_width=4.0, bay_depth=4.0, waterway_width=12.0, end_margin=12.0
    )
    assert max(map(abs, varied.bounds)) < 50.0


def test_zero_end_margin_is_a_legal_closed_basin():
    """end_margin = 0 puts the end walls at the outer piers: legal, and still closed."""
    scenario = make_scenario(0, HarbourConfig(end_margin=0.0))
    assert scenario.in_collision((-0.2, 0.0, 0.0))


@pytest.mark.parametrize("seed", [-1, 1.5, "3"])
def test_bad_scenario_seed_is_refused(seed):
    with pytest.raises(ConfigurationError, match="seed"):
        make_scenario(seed)


def test_empty_spawn_x_range_raises():
    with pytest.raises(ConfigurationError, match="spawn x range"):
        make_scenario(0, HarbourConfig(spawn_x_margin=8.0))


# ------------------------------------------------------------------------------ footprint
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, -1.0, 0.7), (-2.0, 5.0, -2.5)])
def test_footprint_area_centroid_and_orientation(pose):
    length, beam = 1.6, 0.5
    x, y, psi = pose
    poly = hull_polygon(length, beam, pose)
    assert poly.is_valid
    assert poly.area == pytest.approx(0.875 * length * beam, rel=1e-12)
    assert poly.exterior.is_ccw
    # Centroid of a 0.75 L box (centre -L/8) and a 0.25 L triangle (centre L/3): -5 L / 84.
    xc = -5.0 * length / 84.0
    c = poly.centroid
    assert (c.x, c.y) == pytest.approx((x + xc * math.cos(psi), y + xc * math.sin(psi)))
    coords = np.asarray(poly.exterior.coords)
    bow = (x + length / 2 * math.cos(psi), y + length / 2 * math.sin(psi))
    assert np.min(np.hypot(coords[:, 0] - bow[0], coords[:, 1] - bow[1])) < 1e-12
    for sb in (-1, 1):  # stern corners
        corner = (
            x - length / 2 * math.cos(psi) - sb * beam / 2 * math.sin(psi),
            y - length / 2 * math.sin(psi) + sb * beam / 2 * math.cos(psi),
        )
        assert np.min(np.hypot(coords[:, 0] - corner[0], coords[:, 1] - corner[1])) < 1e-12
    assert poly.symmetric_difference(ref_hull(length, beam, pose)).area < 1e-12


def test_scenario_footprint_accepts_arrays(scenario):
    pose = np.array([4.0, 1.0, 0.3, 0.1, 0.0, 0.0])  # a full state: the first 3 entries count
    assert scenario.footprint(pose).symmetric_difference(ref_hull(L, B, pose)).area < 1e-12


# --------------------------------------------------------------------- collision, clearance
def test_in_collision_hand_placed_poses(scenario):
    pier_x = CFG.bay_width + 1.5 * CFG.pier_width  # centre of the pier between bays 0 and 1
    assert scenario.in_collision((pier_x, 5.5, math.pi / 2))
    assert scenario.in_collision((pier_x, -5.5, -math.pi / 2))
    assert not scenario.in_collision((7.6, 0.0, 0.0))
    assert not scenario.in_collision((7.6, 0.0, 1.0))
    # Inside the end wall, and outside the basin altogether.
    assert scenario.in_collision((-2.15, 0.0, math.pi / 2))
    assert scenario.in_collision((-50.0, 0.0, 0.0))
    # Bow just touching the west end wall (face x = -2): touching counts.
    assert scenario.in_collision((-2.0 + L / 2 - 1e-9, 0.0, math.pi))
    assert not scenario.in_collision((-2.0 + L / 2 + 1e-3, 0.0, math.pi))


def test_in_collision_with_moored_vessel(scenario):
    occupied = scenario.occupied[0]
    assert scenario.in_collision(ref_target(occupied))
    free = scenario.goal_bay
    assert not scenario.in_collision(ref_target(free))


def test_clearance_against_known_wall_face(scenario):
    # Heading west at y = 0: the bow tip is the nearest point to the end wall face x = -2.
    x = -0.5
    expected = (x - L / 2) - (-CFG.end_margin)
    assert scenario.clearance((x, 0.0, math.pi)) == pytest.approx(expected, abs=1e-12)
    # Broadside to the same face, heading north: the port side is nearest.
    x = -1.0
    expected = (x - B / 2) - (-CFG.end_margin)
    assert scenario.clearance((x, 0.0, math.pi / 2)) == pytest.approx(expected, abs=1e-12)
    assert scenario.clearance((-2.0 + L / 2 - 1e-3, 0.0, math.pi)) == 0.0


def test_clearance_matches_shapely_at_random_poses(scenario):
    rng = np.random.default_rng(1)
    union = ref_union(scenario)
    for _ in range(50):
        pose = (rng.uniform(-2, 17), rng.uniform(-7, 7), rng.uniform(-math.pi, math.pi))
        assert scenario.clearance(pose) == pytest.approx(
            ref_hull(L, B, pose).distance(union), abs=1e-12
        )
        foot = ref_hull(L, B, pose)
        outside = not box(*CFG.bounds).contains(foot)
        assert scenario.in_collision(pose) == (outside or bool(foot.intersects(union)))


# --------------------------------------------------------------------------------- docked
def test_is_docked_at_target_at_rest(scenario):
    eta = np.array(scenario.target)
    assert scenario.is_docked(eta, np.zeros(3))
    assert scenario.is_docked(eta, [0.03, 0.03, 0.04])  # |(u, v)| = 0.042 <= 0.05


def test_is_docked_position_error(scenario):
    x, y, psi = scenario.target
    inward = math.sin(psi)  # +1 north, -1 south: along the bay axis, still inside the bay
    assert scenario.is_docked(np.array([x, y + 0.19 * inward, psi]), np.zeros(3))
    assert not scenario.is_docked(np.array([x, y + 0.25 * inward, psi]), np.zeros(3))
    assert not scenario.is_docked(np.array([x + 0.15, y + 0.15 * inward, psi]), np.zeros(3))


def test_is_docked_heading_error_with_wrap_around(scenario):
    x, y, psi = scenario.target
    small, big = math.radians(9.0), math.radians(11.0)
    for dpsi, docked in [(small, True), (-small, True), (big, False), (-big, False)]:
        assert bool(scenario.is_docked(np.array([x, y, psi + dpsi]), np.zeros(3))) is docked
    # The same headings one turn away.
    assert scenario.is_docked(np.array([x, y, psi + 2 * math.pi - 0.01]), np.zeros(3))
    assert scenario.is_docked(np.array([x, y, psi - 2 * math.pi + 0.01]), np.zeros(3))
    assert scenario.is_docked(np.array([x, y, psi + 4 * math.pi]), np.zeros(3))
    assert not scenario.is_docked(np.array([x, y, psi + 2 * math.pi - big]), np.zeros(3))
    assert not scenario.is_docked(np.array([x, y, psi + math.pi]), np.zeros(3))


def test_is_docked_speed_and_yaw_rate(scenario):
    eta = np.array(scenario.target)
    assert not scenario.is_docked(eta, [0.06, 0.0, 0.0])
    assert not scenario.is_docked(eta, [0.0, -0.06, 0.0])
    assert not scenario.is_docked(eta, [0.04, 0.04, 0.0])  # |(u, v)| = 0.057
    assert not scenario.is_docked(eta, [0.0, 0.0, 0.06])
    assert not scenario.is_docked(eta, [0.0, 0.0, -0.06])


def test_is_docked_requires_footprint_inside_goal_bay(scenario):
    x, y, psi = scenario.target
    inward = math.sin(psi)
    loose = DockingTolerance(position_m=1.5)
    # Footprint half length 0.6275 m; bay near edge 1.5 m from the centre.
    shift_ok = 1.5 - L / 2 - 0.02
    shift_out = 1.5 - L / 2 + 0.02
    assert scenario.is_docked(np.array([x, y - shift_ok * inward, psi]), np.zeros(3), loose)
    assert not scenario.is_docked(np.array([x, y - shift_out * inward, psi]), np.zeros(3), loose)
    # Another free bay's target is not the goal.
    others = [i for i in range(8) if i not in scenario.occupied and i != scenario.goal_bay]
    wide = DockingTolerance(position_m=100.0, heading_rad=4.0)
    assert not scenario.is_docked(np.array(ref_target(others[0])), np.zeros(3), wide)


def test_target_errors(scenario):
    x, y, psi = scenario.target
    pos, head = scenario.target_errors(np.array([x + 0.3, y - 0.4, psi + 2 * math.pi - 0.1]))
    assert pos == pytest.approx(0.5)
    assert head == pytest.approx(0.1)


# ------------------------------------------------------------------------- occupancy grid
XC = 0.25 + 0.5 * np.arange(10)  # cells [0, 0.5], ..., [4.5, 5]
YC = 0.25 + 0.5 * np.arange(8)  # 8 rows: H != W, so a transposed grid is caught


def test_occupancy_grid_rectangle_cells():
    grid = occupancy_grid(box(1.0, 2.0, 3.0, 2.5), XC, YC)
    assert grid.shape == (8, 10)
    expected = np.zeros((8, 10))
    expected[4, 2:6] = 1.0  # y centre 2.25 is row 4; x centres 1.25 .. 2.75 are columns 2..5
    np.testing.assert_array_equal(grid, expected)


def test_occupancy_grid_rows_are_y():
    tall = box(0.0, 0.0, 0.5, 4.0)  # first column, rows 0..7
    grid = occupancy_grid(tall, XC, YC)
    assert grid[:, 0].tolist() == [1.0] * 8
    assert grid[:, 1:].sum() == 0.0
    wide = box(0.0, 0.0, 5.0, 0.5)  # first row
    grid = occupancy_grid(wide, XC, YC)
    assert grid[0].tolist() == [1.0] * 10
    assert grid[1:].sum() == 0.0


def test_occupancy_grid_subsamples_give_covered_fraction():
    grid = occupancy_grid(box(1.0, 2.0, 3.25, 2.5), XC, YC, subsamples=4)
    assert grid[4, 6] == pytest.approx(0.5)  # cell [3.0, 3.5] half covered
    assert grid[4, 2:6].tolist() == [1.0] * 4
    assert grid[3].sum() == 0.0 and grid[5].sum() == 0.0
    quarter = occupancy_grid(box(0.0, 0.0, 0.25, 0.25), XC, YC, subsamples=2)
    assert quarter[0, 0] == pytest.approx(0.25)
    # With many subsamples the covered area approaches the polygon's area.
    tri = Polygon([(0.3, 0.2), (4.6, 0.7), (1.9, 3.8)])
    fine = occupancy_grid(tri, XC, YC, subsamples=20)
    assert fine.sum() * 0.25 == pytest.approx(tri.area, rel=0.01)
    assert np.all((fine >= 0) & (fine <= 1))


def test_occupancy_grid_of_scenario_obstacles(scenario):
    xs = np.arange(-2.275, 17.5, 0.05)
    ys = np.arange(-7.275, 7.3, 0.05)
    grid = occupancy_grid(scenario.obstacle_union, xs, ys)
    xx, yy = np.meshgrid(xs, ys)
    expected = shapely.intersects_xy(ref_union(scenario), xx, yy).astype(float)
    np.testing.assert_array_equal(grid, expected)


@pytest.mark.parametrize(
    "xs, ys, k",
    [
        ([], YC, 1),
        (XC, [], 1),
        (np.zeros((2, 2)), YC, 1),
        (XC, YC, 0),
        (XC, YC, -1),
    ],
)
def test_occupancy_grid_bad_inputs_raise(xs, ys, k):
    with pytest.raises(ConfigurationError):
        occupancy_grid(box(0, 0, 1, 1), xs, ys, subsamples=k)


def test_occupancy_grid_uneven_centres_raise():
    with pytest.raises(ConfigurationError):
        occupancy_grid(box(0, 0, 1, 1), np.array([0.0, 0.5, 3.0]), YC, subsamples=2)


# ------------------------------------------------------------------------------ round trip
@pytest.mark.parametrize("seed", [0, 5, 11])
def test_scenario_dict_round_trip_exact(seed):
    sc = make_scenario(seed)
    back = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(sc))))
    assert back == sc
    assert back.spawn == sc.spawn and back.target == sc.target
    assert back.config == sc.config and back.occupied == sc.occupied
    assert back.goal_bay == sc.goal_bay and back.seed == sc.seed
    assert [o.kind for o in back.obstacles] == [o.kind for o in sc.obstacles]
    for a, b in zip(back.obstacles, sc.obstacles, strict=True):
        assert np.array_equal(np.asarray(a.polygon.exterior.coords), b.polygon.exterior.coords)
    assert np.array_equal(
        np.asarray(back.goal_polygon.exterior.coords), sc.goal_polygon.exterior.coords
    )
    assert back.obstacle_union.area == sc.obstacle_union.area
    pose = (sc.target[0], sc.target[1] - 1.0, sc.target[2])
    assert back.clearance(pose) == sc.clearance(pose)
    assert back.is_docked(np.array(sc.target), np.zeros(3))


def test_scenario_from_dict_malformed_raises():
    data = scenario_to_dict(make_scenario(0))
    broken = dict(data)
    del broken["spawn"]
    with pytest.raises(KeyError):
        scenario_from_dict(broken)
    bad_config = dict(data, config=dict(data["config"], n_occupied=8))
    with pytest.raises(ConfigurationError):
        scenario_from_dict(bad_config)


def test_scenario_is_frozen(scenario):
    with pytest.raises(dataclasses.FrozenInstanceError):
        scenario.seed = 3  # type: ignore[misc]


def test_spawn_velocity_round_trips_and_old_dicts_start_at_rest():
    sc = dataclasses.replace(make_scenario(2), spawn_velocity=(0.1, -0.05, 0.02), family="varied")
    back = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(sc))))
    assert back.spawn_velocity == (0.1, -0.05, 0.02)
    assert back.family == "varied"
    old = scenario_to_dict(make_scenario(2))
    del old["spawn_velocity"], old["family"]
    restored = scenario_from_dict(old)
    assert restored.spawn_velocity == (0.0, 0.0, 0.0) and restored.family == "paper"
    assert restored == make_scenario(2)


@pytest.mark.parametrize("nu0", [(0.1, 0.0), (0.1, math.nan, 0.0), ("a", 0.0, 0.0)])
def test_bad_spawn_velocity_is_refused(nu0):
    with pytest.raises((ScenarioError, ValueError)):
        dataclasses.replace(make_scenario(0), spawn_velocity=nu0)


def test_unknown_obstacle_kind_is_refused():
    with pytest.raises(ConfigurationError, match="unknown obstacle kind 'rock'"):
        Obstacle("rock", box(0, 0, 1, 1))


# ------------------------------------------------------------------------ TOML harbour files
from pathlib import Path  # noqa: E402

from asv.families import draw_harbour  # noqa: E402
from asv.harbour_file import load_harbour, spec_from_dict, spec_to_dict  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "harbours" / "marina.toml"


def test_example_harbour_loads_and_draws_a_scenario_in_its_spawn_region():
    spec = load_harbour(EXAMPLE)
    assert spec.name == "marina" and spec.occupied == (1, 3)
    assert spec.config.n_bays_per_side == 3 and spec.config.waterway_width == 9.0
    assert sorted({o.kind for o in spec.clutter}) == ["anchored", "buoy", "mole", "pontoon"]
    for seed in range(3):
        sc = draw_harbour(spec, seed).scenario
        assert sc.family == "marina" and sc.occupied == (1, 3)
        assert -7.5 <= sc.spawn[0] <= -5.5 and -2.5 <= sc.spawn[1] <= 2.5
        assert 0.05 - 1e-12 <= math.hypot(*sc.spawn_velocity[:2]) <= 0.2 + 1e-12
        assert not sc.in_collision(sc.spawn)
        # The clutter is in the scenario, where the file put it.
        pontoon = next(o for o in sc.obstacles if o.kind == "pontoon")
        assert pontoon.polygon.equals(box(-1.5, -1.0, 1.5, 0.6))
        # The goal by water: from the west entrance the first free bay, bay 0 (north, west).
        assert sc.goal_bay == 0
    assert draw_harbour(spec, 1).scenario == draw_harbour(spec, 1).scenario


def test_harbour_spec_round_trips_through_its_dict():
    spec = load_harbour(EXAMPLE)
    back = spec_from_dict(json.loads(json.dumps(spec_to_dict(spec))))
    assert back.config == spec.config and back.spawn == spec.spawn
    assert back.occupied == spec.occupied and back.name == spec.name
    assert [o.kind for o in back.clutter] == [o.kind for o in spec.clutter]
    for a, b in zip(back.clutter, spec.clutter, strict=True):
        assert a.polygon.equals(b.polygon)


BAD_HARBOURS = [
    ("n_bays = 3\n", r"the top level: unknown key 'n_bays'"),
    ("[harbour]\nbay_widht = 3.0\n", r"\[harbour\]: unknown key 'bay_widht'"),
    ('[harbour]\nbay_width = "wide"\n', r"HarbourConfig.bay_width must be a number"),
    ("[harbour]\nn_bays_per_side = 2\nn_occupied = 4\n", r"n_occupied=4 leaves no free bay"),
    ("[harbour]\nbay_depth = 1.0\n", r"does not fit"),
    ("[spawn]\nx = [1.0]\n", r"\[spawn\] x must be two numbers"),
    ("[spawn]\nx = [1.0, 90.0]\n", r"\[spawn\] x \[1.0, 90.0\] leaves the basin"),
    ("[spawn]\nspeeds = [0.0, 0.1]\n", r"\[spawn\]: unknown key 'speeds'"),
    ("occupied = [0, 9]\n", r"occupied: .*distinct indices in 0..7"),
    ("occupied = 2\n", r"occupied must be a list"),
    ('[[clutter]]\nkind = "rock"\nbox = [1, 1, 2, 2]\n', r"clutter\[0\] kind must be one of"),
    ('[[clutter]]\nkind = "buoy"\n', r"clutter\[0\] needs exactly one of box"),
    ('[[clutter]]\nkind = "pontoon"\nbox = [1, 3, 3, 6]\n', r"clutter\[0\] \(pontoon\).*leaves"),
    (
        '[[clutter]]\nkind = "pontoon"\npolygon = [[1, 0], [3, 2], [3, 0], [1, 2]]\n',
        r"clutter\[0\] polygon is not a simple polygon",
    ),
    ('[[clutter]]\nkind = "buoy"\ncircle = [2, 0, -1]\n', r"clutter\[0\] circle radius"),
    ('[[clutter]]\nkind = "buoy"\ncircle = [2, 0]\nsize = 1\n', r"clutter\[0\]: unknown key"),
    ("[harbour\nbay_width = 3\n", r"not valid TOML"),
    ('name = "paper"\n', r"name 'paper' is a built-in"),
    # Bounds, each checked before any geometry is built.
    ("[harbour]\nwaterway_width = 1e308\n", r"waterway_width must be finite and at most 100 m"),
    ("[harbour]\nn_bays_per_side = 9223372036854775807\n", r"n_bays_per_side must be in 1\.\.16"),
    ("[harbour]\nbay_width = [1, 2]\n", r"HarbourConfig.bay_width must be a number, got \[1, 2\]"),
    ("[spawn]\nx = [-1e308, 1.0]\n", r"\[spawn\] x must be two numbers .* within \+-1000 m"),
    ("[spawn]\nspeed = [0.0, 1e308]\n", r"\[spawn\] speed .* within \+-1 m/s"),
    ("[spawn]\nyaw_rate = 1e308\n", r"\[spawn\] yaw_rate must be a number in \[0, 1\] rad/s"),
    ('[[clutter]]\nkind = "buoy"\ncircle = [1e308, 0, 1e308]\n', r"clutter\[0\] circle must be 3"),
    ('[[clutter]]\nkind = "buoy"\ncircle = [2, 0, 1e-300]\n', r"clutter\[0\] .*MIN_CLUTTER_AREA"),
    ('[[clutter]]\nkind = "mole"\nbox = [1, 0, 2, 0.00000001]\n', r"clutter\[0\] .*under 0.0001"),
    ('[[clutter]]\nkind = "anchored"\nhull = [4, 0, 7.0, 2, 1]\n', r"psi must be within \+-2 pi"),
    ('[[clutter]]\nkind = "anchored"\nhull = [4, 0, 1e300, 2, 1]\n', r"hull must be 5 numbers"),
    ('name = "' + "n" * 65 + '"\n', r"name \('n+\.\.\.n+'\) must be 1-64 letters"),
    ('name = "../up"\n', r"name \('\.\./up'\) must be 1-64 letters, digits and _ \. -"),
    ('name = "my marina"\n', r"must be 1-64 letters"),
    ("occupied = [" + "0, " * 40 + "]\n", r"occupied must be a list of fewer than 32 bay indices"),
    ("occupied = [0]\n[harbour]\nn_occupied = 2\n", r"holds 1 bays but \[harbour\] n_occupied = 2"),
    ("occupied = [0, 1, 2, 3]\n[harbour]\nn_bays_per_side = 2\n", r"occupied: .*leave no free bay"),
    # A wall across the whole waterway west of the spawn region cuts the vessel off.
    (
        "[harbour]\nend_margin = 5.0\n[spawn]\nx = [-4.0, -3.0]\n"
        '[[clutter]]\nkind = "mole"\nbox = [-1.5, -4, -1.1, 4]\n',
        r"no spawn in x \[-4.0, -3.0\].*free bay reachable.*'unreachable': 1",
    ),
]


@pytest.mark.parametrize(("text", "message"), BAD_HARBOURS)
def test_bad_harbour_file_is_one_line_naming_file_and_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=message) as info:
        load_harbour(path)
    assert str(info.value).startswith(f"--harbour {path}: ")
    assert "\n" not in str(info.value)


def _ngon(kind: str, centre: tuple[float, float], radius: float, n: int) -> str:
    """A ``[[clutter]]`` table of a regular ``n``-gon (TOML text)."""
    angles = [2 * math.pi * k / n for k in range(n)]
    points = ", ".join(
        f"[{centre[0] + radius * math.cos(a):.6f}, {centre[1] + radius * math.sin(a):.6f}]"
        for a in angles
    )
    return f'[[clutter]]\nkind = "{kind}"\npolygon = [{points}]\n'


HOSTILE_HARBOURS = [
    # 1 MiB and more: refused before it is read.
    ("big", "# " + "x" * (1 << 20) + "\n", r"bytes is too large for a harbour file"),
    # tomllib recurses once per level: 3,000 levels overflow its stack.
    ("deep", "x = " + "[" * 3000 + "]" * 3000 + "\n", r"nested deeper than 16 levels"),
    # The name goes into file names: 10,000 characters would be ENAMETOOLONG downstream.
    ("long", 'name = "' + "a" * 10_000 + '"\n', r"a string of 10000 characters"),
    ("items", '[[clutter]]\nkind = "buoy"\ncircle = [2, 0, 0.2]\n' * 33, r"33 items, at most 32"),
    ("vertices", _ngon("pontoon", (4.0, 0.0), 1.0, 65), r"polygon must be a list of 3-64"),
    (
        "total-vertices",
        "".join(_ngon("buoy", (-1.0 + 1.2 * k, 0.0), 0.3, 60) for k in range(9)),
        r"540 vertices in all, at most 512",
    ),
    # Every bound kept, but 16 bays a side and 20 buoys make more corners than the shortest
    # path's visibility graph can afford (it would take about 10 s and 1 GB).
    (
        "corners",
        "[harbour]\nn_bays_per_side = 16\nwaterway_width = 20.0\nn_occupied = 0\n"
        + "".join(
            f'[[clutter]]\nkind = "buoy"\ncircle = [{2.5 * i + 1.0}, {3 * j - 4.5}, 0.2]\n'
            for i in range(10)
            for j in range(2)
        ),
        r"free space has \d+ corners, at most 800",
    ),
]


@pytest.mark.parametrize(("name", "text", "message"), HOSTILE_HARBOURS)
def test_hostile_harbour_file_is_one_short_line(tmp_path, name, text, message):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=message) as info:
        load_harbour(path)
    assert str(info.value).startswith(f"--harbour {path}: ")
    assert "\n" not in str(info.value) and len(str(info.value)) < 600


def test_a_file_stem_that_is_no_name_asks_for_one(tmp_path):
    path = tmp_path / "my marina.toml"
    path.write_text("[harbour]\nn_bays_per_side = 3\n")
    with pytest.raises(ConfigurationError, match=r"the file's stem 'my marina'.*set name ="):
        load_harbour(path)
    path.write_text('name = "my-marina_2.0"\n[harbour]\nn_bays_per_side = 3\n')
    assert load_harbour(path).name == "my-marina_2.0"


def test_occupied_sets_the_number_of_occupied_bays(tmp_path):
    """``occupied = [0]`` in a 4-bay harbour: one moored vessel, whatever the paper's default
    n_occupied (4, which would leave no free bay) says; an equal n_occupied is accepted."""
    path = tmp_path / "small.toml"
    for extra in ("", "n_occupied = 1\n"):
        path.write_text(f"occupied = [0]\n[harbour]\nn_bays_per_side = 2\n{extra}")
        spec = load_harbour(path)
        assert spec.occupied == (0,) and spec.config.n_occupied == 1
        for seed in range(3):
            sc = draw_harbour(spec, seed).scenario
            assert sc.occupied == (0,) and sc.goal_bay in (1, 2, 3)
            assert [o.kind for o in sc.obstacles].count("moored") == 1
    marina = load_harbour(EXAMPLE)
    assert marina.occupied == (1, 3) and marina.config.n_occupied == 2


def test_a_spawn_region_cut_off_from_the_bays_is_refused_quickly(tmp_path):
    """The marina with its entrance closed: every spawn west of the moles is clear but reaches
    no bay. Each is refused by a point test, not a visibility graph (19 s before, 0.5 s now)."""
    import time

    closed = EXAMPLE.read_text().replace(
        "box = [-4.5, 1.3, -4.0, 4.5]", "box = [-4.5, -1.3, -4.0, 4.5]"
    )
    path = tmp_path / "closed.toml"
    path.write_text(closed)
    start = time.perf_counter()
    with pytest.raises(ConfigurationError, match=r"free bay reachable.*'unreachable': 147"):
        load_harbour(path)
    assert time.perf_counter() - start < 5.0


def test_missing_harbour_file_is_an_error(tmp_path):
    with pytest.raises(ConfigurationError, match="no such file"):
        load_harbour(tmp_path / "none.toml")
