"""Harbour families: where scenarios come from, addressed by name.

* ``paper``: the paper's harbour (:func:`asv.harbour.make_scenario`), frozen: the same seed gives
  bit-for-bit the same scenario as before families existed. The goal is the free bay nearest
  to the spawn in a straight line (Euclidean), which in its convex waterway is also the
  shortest path's order.
* ``varied``: a new layout per scenario, drawn from ranges (:class:`VariedRanges`), with
  clutter in the waterway that blocks straight lines (vessels moored alongside the quay,
  anchored boats, a pontoon, a line of buoys, a narrowed entrance), spawns anywhere in the
  waterway, not in the bays (60 % of them in the end basins beyond the rows of bays), with any
  heading and a non-zero body-frame velocity.
* a user's harbour (:class:`HarbourSpec`, usually from a TOML file, :mod:`asv.harbour_file`):
  a fixed layout and clutter; occupancy and spawn drawn per seed.

Outside the paper family the goal is the free bay whose docking target is nearest along the
**exact shortest path** (:mod:`asv.shortest_path`, the planner's configuration space) from the
spawn, through its pre-docking point; ties go to the lower bay index. Clutter can make a bay
that is near in a straight line far by water, and a user expects the vessel to go to the bay
it reaches first. Bays that cannot be reached are never the goal.

Every scenario is solvable, checked when it is drawn: the spawn is clear (footprint clearance
``spawn_clearance``, centre clear of the obstacles grown by the planner's radius plus
:data:`CHECK_SLACK`) and the goal's pre-docking point and final approach are reachable in the
same grown space. A draw that fails a check is rejected and redrawn from the same generator;
:class:`Draw` counts the rejections by reason.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import LineString, Point, Polygon, box

from asv.errors import ConfigurationError, ScenarioError
from asv.harbour import (
    STATIC_KINDS,
    HarbourConfig,
    Obstacle,
    Scenario,
    harbour_bays,
    hull_polygon,
    make_scenario,
    static_structure,
)
from asv.traffic import TrafficVessel
from asv.vessel import CYBERSHIP_II, VesselParams, wrap_angle

#: m added to the planner's clearance radius when a draw is checked: the planner's own point
#: and edge tests demand up to its lattice error plus its smallest step (about 0.045 m) more
#: than the radius, so a scenario that passes here is one the planner can solve.
CHECK_SLACK = 0.06
#: Draws of spawn pose tried in a user's harbour before giving up, and in a varied harbour
#: before the harbour itself is drawn again.
SPAWN_TRIES = 200
VARIED_SPAWN_TRIES = 40
#: Harbours tried before :func:`draw_varied` gives up (it never has in testing).
HARBOUR_TRIES = 50
#: The clutter kinds of the varied family, and how many items a scenario gets.
CLUTTER_KINDS = ("alongside", "anchored", "pontoon", "buoy", "mole")
CLUTTER_COUNT = (1, 3)
#: Kinds that can be placed across the way to the goal, and how often one is.
BLOCKING_KINDS = ("anchored", "pontoon", "buoy")
BLOCK_SHARE = 0.8
#: m along the way from the spawn and before the pre-docking point that a blocking item keeps.
BLOCK_FROM_SPAWN = 2.5
BLOCK_FROM_APPROACH = 2.2
#: Share of varied spawns in the end basins beyond the rows of bays (the long paths).
END_BASIN_SHARE = 0.6
#: Most corners of the planner's free space in a user's harbour (:func:`draw_in`). The goal's
#: shortest path builds a visibility graph on them, whose time and memory grow with their
#: square: 576 corners (16 bays per side, no clutter) take 1.9 s and 51 MB on one core, 720
#: take 2.7 s, 3,784 took 150 s (and would take about 2 GB). The paper's harbour has 150, the
#: marina example 249, varied harbours up to 420 (60 seeds measured).
MAX_FREE_CORNERS = 800


@dataclass(frozen=True)
class SpawnRegion:
    """Where and how fast the vessel may start (heading is always uniform in (-pi, pi]).

    The speed |(u, v)| is uniform in ``speed`` with a uniform direction in the body frame, so
    about half of the starts move away from the goal; the yaw rate is uniform in
    [-yaw_rate, yaw_rate].
    """

    x: tuple[float, float]  # m, world frame
    y: tuple[float, float]  # m
    speed: tuple[float, float] = (0.0, 0.0)  # m/s
    yaw_rate: float = 0.0  # rad/s

    def __post_init__(self) -> None:
        for name in ("x", "y", "speed"):
            lo, hi = _pair(getattr(self, name), f"SpawnRegion.{name}")
            object.__setattr__(self, name, (lo, hi))
            if lo > hi:
                raise ConfigurationError(f"SpawnRegion.{name} = [{lo}, {hi}] is empty (lo > hi)")
        if self.speed[0] < 0:
            raise ConfigurationError(f"SpawnRegion.speed must be >= 0 m/s, got {self.speed}")
        if not (isinstance(self.yaw_rate, numbers.Real) and 0 <= self.yaw_rate < math.inf):
            raise ConfigurationError(
                f"SpawnRegion.yaw_rate must be a number >= 0 rad/s, got {self.yaw_rate!r}"
            )


def _pair(value, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be two numbers [lo, hi], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigurationError(f"{name} must be finite, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class HarbourSpec:
    """A harbour to draw scenarios in: layout, clutter, and optionally occupancy and spawns.

    ``occupied`` fixes the occupied bays (else ``config.n_occupied`` are drawn per seed);
    ``spawn`` limits the spawn region (else anywhere in the waterway).
    """

    config: HarbourConfig = field(default_factory=HarbourConfig)
    clutter: tuple[Obstacle, ...] = ()
    occupied: tuple[int, ...] | None = None
    spawn: SpawnRegion | None = None
    name: str = "harbour"  # recorded as the scenarios' family
    traffic: tuple[TrafficVessel, ...] = ()  # moving vessels in every scenario (asv.traffic)

    def __post_init__(self) -> None:
        if self.occupied is not None:
            occ = tuple(sorted(int(i) for i in self.occupied))
            n = self.config.n_bays
            bad = [i for i in occ if not 0 <= i < n]
            if bad or len(set(occ)) != len(occ):
                raise ConfigurationError(
                    f"occupied bays {list(self.occupied)} must be distinct indices in 0..{n - 1}"
                )
            if len(occ) >= n:
                raise ConfigurationError(f"occupied bays {list(occ)} leave no free bay of {n}")
            object.__setattr__(self, "occupied", occ)
        for o in self.clutter:
            if o.kind in STATIC_KINDS or o.kind == "moored":
                raise ConfigurationError(
                    f"clutter kind {o.kind!r} is the layout's own; use one of {CLUTTER_KINDS}"
                )

    @property
    def spawn_region(self) -> SpawnRegion:
        """``spawn``, or the whole waterway between the end walls when it is not given."""
        return self.spawn or self.waterway_region()

    def waterway_region(self) -> SpawnRegion:
        """The whole waterway between the end walls, the default spawn region."""
        x0, _, x1, _ = self.config.bounds
        wt, half = self.config.wall_thickness, self.config.waterway_width / 2
        return SpawnRegion(x=(x0 + wt, x1 - wt), y=(-half, half))


@dataclass(frozen=True)
class Draw:
    """A scenario and the draws rejected on the way to it, by reason."""

    scenario: Scenario
    rejected: dict[str, int]  # "spawn" (not clear), "unreachable" (no free bay), "harbour"


# ------------------------------------------------------------------------------- drawing
def _planner_radius(vessel: VesselParams) -> float:
    from asv.planner import PlannerConfig, footprint_radius  # noqa: PLC0415 (imports OMPL)

    return footprint_radius(vessel.length, vessel.beam) + PlannerConfig().safety_margin


def _approach_points(config: HarbourConfig, bays) -> list[tuple[float, float]]:
    """Pre-docking points of ``bays``, as :func:`asv.planner.pre_docking_point` places them."""
    from asv.planner import PlannerConfig  # noqa: PLC0415

    d = PlannerConfig().approach_distance
    half = config.waterway_width / 2
    return [(b.target[0], b.side * (half - d)) for b in bays]


class _Prepared:
    """A harbour with its occupancy, prepared for checking spawns and choosing goals."""

    def __init__(self, spec: HarbourSpec, occupied, vessel: VesselParams) -> None:
        from asv.shortest_path import FreeSpace  # noqa: PLC0415

        config = spec.config
        if vessel.length >= config.bay_depth or vessel.beam >= config.bay_width:
            raise ConfigurationError(
                f"the vessel ({vessel.length} m x {vessel.beam} m) does not fit a "
                f"{config.bay_depth} m x {config.bay_width} m bay"
            )
        self.spec, self.occupied, self.vessel = spec, tuple(occupied), vessel
        bays = harbour_bays(config)
        moored = tuple(
            Obstacle(
                "moored", hull_polygon(config.moored_length, config.moored_beam, bays[i].target)
            )
            for i in self.occupied
        )
        self.obstacles = static_structure(config) + moored + spec.clutter
        self.union = shapely.union_all([o.polygon for o in self.obstacles])
        shapely.prepare(self.union)
        self.radius = _planner_radius(vessel) + CHECK_SLACK
        self.free = FreeSpace([o.polygon for o in self.obstacles], config.bounds, self.radius)
        self.free_bays = [b for b in bays if b.index not in self.occupied]
        self.approaches = _approach_points(config, self.free_bays)
        # A bay whose pre-docking point or final approach is blocked can never be the goal.
        self.usable = np.array(
            [
                self.free.contains(a)
                and self.union.distance(LineString([a, b.target[:2]])) >= self.radius
                for a, b in zip(self.approaches, self.free_bays, strict=True)
            ]
        )
        self.final = np.array(
            [
                math.dist(a, b.target[:2])
                for a, b in zip(self.approaches, self.free_bays, strict=True)
            ]
        )
        self.reachable = self._reachable_water()

    def _reachable_water(self) -> shapely.Geometry:
        """The parts of the free space that hold a usable pre-docking point.

        A spawn outside them reaches no bay, so :meth:`scenario` skips the visibility graph
        (the expensive step) for it: a spawn region cut off from the bays costs a point test
        per draw, not a graph. The parts are those of the free space grown by 1e-6 m, coarser
        than the 1e-9 m the visibility test allows, so a spawn refused here is one the graph
        would find unreachable too.
        """
        grown = self.free.free.buffer(1e-6)
        targets = [Point(a) for a, ok in zip(self.approaches, self.usable, strict=True) if ok]
        parts = [p for p in getattr(grown, "geoms", [grown]) if any(p.covers(t) for t in targets)]
        reachable = shapely.union_all(parts) if parts else Polygon()
        shapely.prepare(reachable)
        return reachable

    def spawn_clear(self, pose) -> bool:
        """Centre clear of the grown obstacles, footprint ``spawn_clearance`` from everything."""
        foot = hull_polygon(self.vessel.length, self.vessel.beam, pose)
        return bool(
            self.free.contains(pose[:2])
            and not self.union.intersects(foot)
            and self.union.distance(foot) >= self.spec.config.spawn_clearance
        )

    def scenario(self, seed: int, pose, nu0) -> Scenario | None:
        """The scenario with the goal nearest by shortest path; None when no bay is reachable."""
        if not self.reachable.covers(Point(pose[:2])):
            return None
        lengths = np.where(self.usable, self.free.lengths_from(pose[:2], self.approaches), np.inf)
        if not np.isfinite(lengths).any():
            return None
        goal = self.free_bays[int(np.argmin(lengths + self.final))]  # first minimum: lower index
        return Scenario(
            seed=int(seed),
            config=self.spec.config,
            occupied=self.occupied,
            goal_bay=goal.index,
            spawn=tuple(pose),
            obstacles=self.obstacles,
            goal_polygon=goal.polygon,
            target=goal.target,
            vessel_length=self.vessel.length,
            vessel_beam=self.vessel.beam,
            spawn_velocity=tuple(nu0),
            family=self.spec.name,
        )

    def approach_of(self, scenario: Scenario) -> tuple[float, float]:
        return self.approaches[[b.index for b in self.free_bays].index(scenario.goal_bay)]


def draw_in(
    spec: HarbourSpec,
    seed: int,
    rng: np.random.Generator,
    vessel: VesselParams = CYBERSHIP_II,
    spawn_tries: int = SPAWN_TRIES,
    rejected: Counter | None = None,
) -> Scenario | None:
    """Draw occupancy (unless fixed), spawn pose and velocity in ``spec``; pick the goal.

    Returns None when ``spawn_tries`` spawns all failed their checks (see the module
    docstring); every failed spawn is counted in ``rejected``.
    """
    rejected = Counter() if rejected is None else rejected
    config = spec.config
    occupied = spec.occupied
    if occupied is None:
        occupied = tuple(
            sorted(int(i) for i in rng.choice(config.n_bays, config.n_occupied, False))
        )
    harbour = _Prepared(spec, occupied, vessel)
    if len(harbour.free.corners) > MAX_FREE_CORNERS:
        raise ConfigurationError(
            f"harbour {spec.name!r}: its free space has {len(harbour.free.corners)} corners, "
            f"at most {MAX_FREE_CORNERS} (MAX_FREE_CORNERS); use fewer bays or less clutter"
        )
    for _ in range(spawn_tries):
        pose, nu0 = _spawn(spec.spawn_region, rng, spec)
        if not harbour.spawn_clear(pose):
            rejected["spawn"] += 1
            continue
        scenario = harbour.scenario(seed, pose, nu0)
        if scenario is None:
            rejected["unreachable"] += 1
            continue
        return scenario
    return None


def _spawn(region: SpawnRegion, rng: np.random.Generator, spec: HarbourSpec):
    """A spawn pose and body-frame velocity; the varied family puts some in the end basins."""
    x_lo, x_hi = region.x
    if spec.name == "varied" and rng.uniform() < END_BASIN_SHARE:
        # The end basins, beyond the rows of bays: the long paths (10-20 m) start in the one
        # farther from the free bays (the far end), which is taken twice as often.
        row, (x0, _, x1, _) = spec.config.row_length, spec.config.bounds
        free_x = [b.target[0] for b in harbour_bays(spec.config) if b.index not in spec.occupied]
        # The outer part of each end basin (beyond 40 % of its length from the rows).
        west, east = (x0, 0.6 * x0), (row + 0.4 * (x1 - row), x1)
        far, near = (west, east) if min(free_x) > row - max(free_x) else (east, west)
        x_lo, x_hi = far if rng.uniform() < 2 / 3 else near
    pose = (
        float(rng.uniform(x_lo, x_hi)),
        float(rng.uniform(*region.y)),
        float(wrap_angle(rng.uniform(-math.pi, math.pi))),
    )
    speed = float(rng.uniform(*region.speed))
    course = float(rng.uniform(-math.pi, math.pi))  # direction of motion in the body frame
    r = float(rng.uniform(-region.yaw_rate, region.yaw_rate))
    return pose, (speed * math.cos(course), speed * math.sin(course), r)


def draw_harbour(spec: HarbourSpec, seed: int, vessel: VesselParams = CYBERSHIP_II) -> Draw:
    """A scenario in a fixed harbour (a user's, :mod:`asv.harbour_file`) from ``seed``.

    Raises
    ------
    ScenarioError
        No spawn in the region passed the checks in :data:`SPAWN_TRIES` draws (the region is
        blocked, or no free bay can be reached from it).
    """
    _check_seed(seed)
    rejected: Counter = Counter()
    scenario = draw_in(spec, seed, np.random.default_rng(seed), vessel, rejected=rejected)
    if scenario is None:
        raise ScenarioError(
            f"harbour {spec.name!r}, seed {seed}: no spawn in x {list(spec.spawn_region.x)}, "
            f"y {list(spec.spawn_region.y)} is clear with a free bay reachable in "
            f"{SPAWN_TRIES} draws ({dict(rejected)}); widen the spawn region or move clutter"
        )
    if spec.traffic:
        scenario = dataclasses.replace(scenario, traffic=spec.traffic)
    return Draw(scenario, dict(rejected))


# -------------------------------------------------------------------------- varied family
@dataclass(frozen=True)
class VariedRanges:
    """The ranges the varied family draws from (uniform; integers inclusive)."""

    bays_per_side: tuple[int, int] = (2, 6)
    bay_width: tuple[float, float] = (2.4, 4.0)  # m
    bay_depth: tuple[float, float] = (2.5, 4.0)  # m
    waterway_width: tuple[float, float] = (6.0, 12.0)  # m
    pier_width: tuple[float, float] = (0.3, 0.8)  # m
    end_margin: tuple[float, float] = (5.0, 12.0)  # m of end basin beyond the rows
    occupancy: tuple[float, float] = (0.25, 0.75)  # share of bays occupied
    spawn_speed: tuple[float, float] = (0.05, 0.25)  # m/s, |(u, v)|
    spawn_yaw_rate: float = 0.1  # rad/s, |r| at most


VARIED = VariedRanges()


def varied_layout(rng: np.random.Generator, ranges: VariedRanges = VARIED) -> HarbourSpec:
    """Draw a varied layout and its occupancy (a :class:`HarbourSpec` without clutter yet)."""
    n = int(rng.integers(ranges.bays_per_side[0], ranges.bays_per_side[1] + 1))
    waterway = float(rng.uniform(*ranges.waterway_width))
    share = float(rng.uniform(*ranges.occupancy))
    config = HarbourConfig(
        n_bays_per_side=n,
        bay_width=float(rng.uniform(*ranges.bay_width)),
        bay_depth=float(rng.uniform(*ranges.bay_depth)),
        waterway_width=waterway,
        pier_width=float(rng.uniform(*ranges.pier_width)),
        end_margin=float(rng.uniform(*ranges.end_margin)),
        n_occupied=min(max(round(share * 2 * n), 1), 2 * n - 1),
        spawn_y_half_width=waterway / 2 - 1.0,
    )
    occupied = tuple(sorted(int(i) for i in rng.choice(config.n_bays, config.n_occupied, False)))
    x0, _, x1, _ = config.bounds
    wt, half = config.wall_thickness, waterway / 2
    spawn = SpawnRegion(
        x=(x0 + wt, x1 - wt),
        y=(-half, half),
        speed=ranges.spawn_speed,
        yaw_rate=ranges.spawn_yaw_rate,
    )
    return HarbourSpec(config, (), occupied, spawn, name="varied")


def _clutter(
    config: HarbourConfig,
    occupied,
    rng: np.random.Generator,
    radius: float,
    keep_clear: Polygon,
    block: tuple[tuple[float, float], tuple[float, float]] | None,
) -> tuple[Obstacle, ...]:
    """Clutter in the waterway: one item across the segment ``block`` (when given) so that the
    straight line to the goal is cut, and 0-2 items anywhere.

    Items lie in the waterway, keep more than the vessel needs to pass from each other
    (clutter never seals a region by accident; a narrowed entrance leaves its gap), and stay
    out of ``keep_clear`` (the spawn footprint grown by the spawn clearance) and out of the
    mouths of free bays.
    """
    half = config.waterway_width / 2
    # The water in front of each free bay that its final approach needs.
    reach = half - 1.3 - radius
    mouths = shapely.union_all(
        [
            box(
                b.polygon.bounds[0],
                min(b.side * half, b.side * reach),
                b.polygon.bounds[2],
                max(b.side * half, b.side * reach),
            )
            for b in harbour_bays(config)
            if b.index not in occupied
        ]
    )
    forbidden = shapely.union_all([mouths, keep_clear])
    x0, _, x1, _ = config.bounds
    waterway = box(x0 + config.wall_thickness, -half, x1 - config.wall_thickness, half)
    wanted: list[tuple[str, tuple | None]] = []
    if block is not None:
        wanted.append((str(rng.choice(BLOCKING_KINDS)), block))
    n_more = int(rng.integers(CLUTTER_COUNT[0], CLUTTER_COUNT[1] + 1)) - (block is not None)
    wanted += [(str(k), None) for k in rng.choice(CLUTTER_KINDS, max(n_more, 0))]
    # Every scenario gets clutter: when all wanted items failed, more are tried.
    wanted += [(str(k), None) for k in rng.choice(CLUTTER_KINDS, 10)]
    items: list[Obstacle] = []
    for n_wanted, (kind, segment) in enumerate(wanted):
        if items and n_wanted >= len(wanted) - 10:
            break
        for _ in range(30):
            polys = _clutter_item(kind, config, rng, radius, segment)
            if polys is None:
                break
            shape = shapely.union_all(polys)
            others = shapely.union_all([o.polygon for o in items]) if items else Polygon()
            if (
                (others.is_empty or shape.distance(others) >= 2 * radius + 0.2)
                and waterway.covers(shape)
                and not shape.intersects(forbidden)
            ):
                items.extend(Obstacle(kind, p) for p in polys)
                break
    return tuple(items)


def _clutter_item(
    kind: str,
    config: HarbourConfig,
    rng: np.random.Generator,
    radius: float,
    segment: tuple[tuple[float, float], tuple[float, float]] | None = None,
):
    """Polygons of one clutter item of ``kind``, or None when the harbour has no room for it.

    With ``segment`` (a, b) the item is centred on it, across it, at least
    :data:`BLOCK_FROM_SPAWN` from a and :data:`BLOCK_FROM_APPROACH` from b.
    """
    half = config.waterway_width / 2
    x0, _, x1, _ = config.bounds
    wt, row = config.wall_thickness, config.row_length
    inner_lo, inner_hi = x0 + wt, x1 - wt
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    if segment is not None:
        (ax, ay), (bx, by) = segment
        # Far enough from the spawn (its footprint, clearance and room to turn) and from the
        # pre-docking point (room to line up) that the item can be passed.
        length = math.hypot(bx - ax, by - ay)
        lo, hi = BLOCK_FROM_SPAWN, length - BLOCK_FROM_APPROACH
        if hi < lo:
            return None
        f = float(rng.uniform(lo, hi)) / length
        cx, cy = ax + f * (bx - ax), ay + f * (by - ay)
        across = math.atan2(by - ay, bx - ax) + math.pi / 2 + float(rng.uniform(-0.3, 0.3))
    if kind == "alongside":
        # A vessel moored alongside the quay face, parallel to it.
        length, beam = float(rng.uniform(2.0, 4.0)), float(rng.uniform(0.8, 1.3))
        x = float(rng.uniform(inner_lo + length / 2 + 0.2, inner_hi - length / 2 - 0.2))
        y = side * (half - beam / 2 - 0.1)
        return [hull_polygon(length, beam, (x, y, 0.0 if rng.uniform() < 0.5 else math.pi))]
    if kind == "anchored":
        length, beam = float(rng.uniform(1.5, 3.0)), float(rng.uniform(0.6, 1.2))
        if segment is not None:
            return [hull_polygon(length, beam, (cx, cy, across))]
        x = float(rng.uniform(inner_lo + 2.0, inner_hi - 2.0))
        y = float(rng.uniform(-half + 1.5, half - 1.5))
        return [hull_polygon(length, beam, (x, y, float(rng.uniform(-math.pi, math.pi))))]
    if kind == "pontoon":
        length, width = float(rng.uniform(2.0, 5.0)), float(rng.uniform(0.8, 1.6))
        rect = box(-length / 2, -width / 2, length / 2, width / 2)
        if segment is not None:
            x, y, angle = cx, cy, across
        else:
            # Off the centre line, leaving a channel on each side or a wide one on one side.
            y = float(rng.uniform(-0.25, 0.25)) * config.waterway_width
            x = float(rng.uniform(inner_lo + length / 2 + 1.0, inner_hi - length / 2 - 1.0))
            angle = float(rng.uniform(-0.3, 0.3))
        turned = shapely.affinity.rotate(rect, angle, (0, 0), use_radians=True)
        return [shapely.affinity.translate(turned, x, y)]
    if kind == "buoy":
        # A line of buoys, too close to pass between: from the quay across part of the
        # waterway, or across the way to the goal.
        r_buoy, spacing = 0.2, 0.8
        if segment is not None:
            count = int(rng.integers(3, 6))
            offsets = spacing * (np.arange(count) - (count - 1) / 2)
            c, s_ = math.cos(across), math.sin(across)
            return [Point(cx + c * o, cy + s_ * o).buffer(r_buoy, quad_segs=4) for o in offsets]
        reach = float(rng.uniform(0.35, 0.6)) * config.waterway_width
        x = float(rng.uniform(inner_lo + 1.5, inner_hi - 1.5))
        count = max(2, int(reach / spacing))
        ys = side * (half - 0.3 - spacing * np.arange(count))
        return [Point(x, float(y)).buffer(r_buoy, quad_segs=4) for y in ys]
    if kind == "mole":
        # A narrowed entrance in one end basin: two moles from the quay faces, one gap.
        west = (x0 + wt + 1.5, -0.8)
        east = (row + 0.8, x1 - wt - 1.5)
        lo, hi = west if rng.uniform() < 0.5 else east
        if hi - lo < 0.6:
            return None
        x = float(rng.uniform(lo, hi))
        gap = float(rng.uniform(2 * radius + 0.6, 2 * radius + 1.5))
        if gap > config.waterway_width - 1.0:
            return None
        centre = float(rng.uniform(-half + 0.5 + gap / 2, half - 0.5 - gap / 2))
        t = 0.5
        return [
            box(x - t / 2, -half, x + t / 2, centre - gap / 2),
            box(x - t / 2, centre + gap / 2, x + t / 2, half),
        ]
    raise ConfigurationError(f"unknown clutter kind {kind!r}; known: {', '.join(CLUTTER_KINDS)}")


def draw_varied(seed: int, vessel: VesselParams = CYBERSHIP_II) -> Draw:
    """A scenario of the varied family from ``seed``, with the rejections on the way.

    Order of the draw: layout and occupancy; a spawn that is clear of the structure and
    reaches a free bay; clutter (with probability :data:`BLOCK_SHARE` one item across the
    straight way from the spawn to that bay's pre-docking point); then the checks again with
    the clutter, and the goal by shortest path.

    Raises
    ------
    ScenarioError
        :data:`HARBOUR_TRIES` harbours in a row gave no solvable scenario.
    """
    _check_seed(seed)
    rng = np.random.default_rng(seed)
    rejected: Counter = Counter()
    for _ in range(HARBOUR_TRIES):
        layout = varied_layout(rng, VARIED)
        bare = _Prepared(layout, layout.occupied, vessel)
        for _ in range(VARIED_SPAWN_TRIES):
            pose, nu0 = _spawn(layout.spawn_region, rng, layout)
            if not bare.spawn_clear(pose):
                rejected["spawn"] += 1
                continue
            first = bare.scenario(seed, pose, nu0)
            if first is None:
                rejected["unreachable"] += 1
                continue
            approach = bare.approach_of(first)
            block = (pose[:2], approach) if rng.uniform() < BLOCK_SHARE else None
            keep_clear = hull_polygon(vessel.length, vessel.beam, pose).buffer(
                max(layout.config.spawn_clearance, bare.radius)
            )
            clutter = _clutter(layout.config, layout.occupied, rng, bare.radius, keep_clear, block)
            spec = dataclasses.replace(layout, clutter=clutter)
            cluttered = _Prepared(spec, layout.occupied, vessel)
            if not cluttered.spawn_clear(pose):
                rejected["spawn"] += 1
                continue
            scenario = cluttered.scenario(seed, pose, nu0)
            if scenario is None:
                rejected["unreachable"] += 1
                continue
            return Draw(scenario, dict(rejected))
        rejected["harbour"] += 1
    raise ScenarioError(
        f"varied family, seed {seed}: no solvable scenario in {HARBOUR_TRIES} harbours "
        f"({dict(rejected)})"
    )


def _check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ConfigurationError(f"a scenario seed must be an integer >= 0, got {seed!r}")


# ------------------------------------------------------------------------------- registry
def _paper(seed: int, vessel: VesselParams) -> Scenario:
    return make_scenario(seed, None, vessel)


def _varied(seed: int, vessel: VesselParams) -> Scenario:
    return draw_varied(seed, vessel).scenario


#: Harbour families by name: ``FAMILIES[name](seed, vessel) -> Scenario``.
FAMILIES: dict[str, Callable[[int, VesselParams], Scenario]] = {
    "paper": _paper,
    "varied": _varied,
}
#: What ``asvdock generate --family`` takes: a family, or ``mixed`` (half and half by index).
DATASET_FAMILIES = (*FAMILIES, "mixed")


def family_scenario(family: str, seed: int, vessel: VesselParams = CYBERSHIP_II) -> Scenario:
    """Scenario ``seed`` of the harbour family ``family`` (a name in :data:`FAMILIES`).

    Examples
    --------
    >>> family_scenario("paper", 0) == make_scenario(0)
    True
    """
    if family not in FAMILIES:
        raise ConfigurationError(f"unknown harbour family {family!r}; known: {', '.join(FAMILIES)}")
    return FAMILIES[family](seed, vessel)


#: s, the episode time limit of each family's runs (``asvdock generate`` and ``bench`` when
#: ``--max-time`` is not given). The expert's reference flies bending paths slowly (turns at
#: 0.1 rad/s, stops where a corner admits no arc): on the varied family it takes up to 163 s
#: (docs/harbours.md), beyond the paper's 150 s, so its runs get twice that.
PAPER_MAX_TIME = 150.0
OTHER_MAX_TIME = 300.0


def episode_time_limit(family: str, harbour: HarbourSpec | None = None) -> float:
    """The default episode time limit (s) of runs in ``family`` (or a user's ``harbour``)."""
    return PAPER_MAX_TIME if family == "paper" and harbour is None else OTHER_MAX_TIME


def family_of_index(family: str, index: int) -> str:
    """The family of item ``index`` of a dataset of ``family``: ``mixed`` alternates paper
    (even indices) and varied (odd), so any prefix of a split is half and half."""
    if family == "mixed":
        return "paper" if index % 2 == 0 else "varied"
    if family not in FAMILIES:
        raise ConfigurationError(
            f"unknown harbour family {family!r}; known: {', '.join(DATASET_FAMILIES)}"
        )
    return family


def scenario_for(
    family: str,
    seed: int,
    index: int = 0,
    harbour: HarbourSpec | None = None,
    config: HarbourConfig | None = None,
    vessel: VesselParams = CYBERSHIP_II,
) -> Scenario:
    """The scenario of dataset or benchmark item ``index`` with scenario seed ``seed``.

    A user's ``harbour`` wins over ``family``; ``config`` is the paper family's layout (None:
    the paper's own), kept so that a generation config with its own ``HarbourConfig`` works
    as before.
    """
    if harbour is not None:
        return draw_harbour(harbour, seed, vessel).scenario
    name = family_of_index(family, index)
    if name == "paper":
        return make_scenario(seed, config, vessel)
    return family_scenario(name, seed, vessel)
