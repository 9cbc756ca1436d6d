"""The harbour of the paper, its random scenarios and the geometry questions asked of them.

Frame and layout (one place for the conventions; SI units throughout; the figure in
docs/harbours.md, "The frame", draws them):

* World frame: x east along the waterway, y north, heading psi from the x axis
  counter-clockwise, wrapped to (-pi, pi].
* The waterway is ``waterway_width`` wide (8 m), centred on y = 0. Along each side a row of
  ``n_bays_per_side`` bays (3 m x 3 m) opens onto it; the rows face each other. Bays are
  separated by rectangular piers (``pier_width`` wide, as deep as a bay) and closed at the back
  by a quay wall. The first pier's west face is at x = 0.
* The basin is closed: the quay face continues ``end_margin`` beyond the outer piers and end
  walls close the waterway, so everything a vessel can hit is a polygon in
  ``Scenario.obstacles``.
* Bays are numbered 0..n-1 west to east on the north side, then n..2n-1 west to east on the
  south side. The docking target is the bay centre with the bow pointing into the bay
  (psi = +pi/2 on the north side, -pi/2 on the south side).
* The goal is the free bay whose docking target is nearest (Euclidean distance, metres) to the
  spawn position; ties go to the lower bay index. (This is the ``paper`` family's rule, kept
  so that its scenarios stay bit-for-bit those of the paper's experiments; the other families,
  whose waterways hold clutter, measure the shortest path instead: :mod:`asv.families`.)
* The vessel starts with the body-frame velocity ``Scenario.spawn_velocity`` (u, v in m/s,
  r in rad/s); the paper family starts at rest.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from asv.errors import ConfigurationError, ScenarioError
from asv.hull import Pose, hull_polygon
from asv.traffic import TrafficVessel, traffic_from_list, vessel_to_dict
from asv.vessel import CYBERSHIP_II, VesselParams, wrap_angle

# Bounds of a layout, checked before any geometry is built: a harbour comes from a user's
# file (asv.harbour_file), and a huge count or length would allocate without bound, overflow
# to inf in shapely or run for hours.
#: Most bays per side. The varied family draws up to 6; with 16 per side (32 bays) a user's
#: harbour draws a scenario in about 1.5 s (the shortest path's visibility graph grows with
#: the square of the number of corners, :data:`asv.families.MAX_FREE_CORNERS`).
MAX_BAYS_PER_SIDE = 16
#: m, the largest value of any length field of :class:`HarbourConfig` (a 100 m waterway or
#: bay is far beyond a marina for a 1-2 m model vessel; the varied family stays under 12 m).
MAX_LENGTH_M = 100.0
#: m, the farthest any coordinate of a harbour (its basin, clutter, spawn region) may lie
#: from the origin.
MAX_EXTENT_M = 1000.0
#: Most spawn draws ``make_scenario`` may try (each costs about 0.1 ms).
MAX_SPAWN_TRIES = 100_000


@dataclass(frozen=True)
class HarbourConfig:
    """Dimensions of the harbour and of the random scenarios drawn in it.

    The defaults follow the paper: eight 3 m x 3 m bays, four on each side of an 8 m waterway,
    four of them occupied at random.
    """

    n_bays_per_side: int = 4
    bay_width: float = 3.0  # m, along the waterway (x)
    bay_depth: float = 3.0  # m, away from the waterway (y)
    waterway_width: float = 8.0  # m
    pier_width: float = 0.4  # m, the rectangular piers between (and beside) the bays
    wall_thickness: float = 0.3  # m, quay and end walls
    end_margin: float = 2.0  # m of waterway beyond the outer piers before the end walls
    n_occupied: int = 4  # bays taken by moored vessels in each scenario
    moored_length: float = 2.2  # m, the moored vessels' hull
    moored_beam: float = 0.9  # m
    spawn_x_margin: float = 1.0  # m, spawn x range is [margin, row length - margin]
    spawn_y_half_width: float = 2.5  # m, spawn y range is [-w, w] in the waterway
    spawn_clearance: float = 0.5  # m, least distance of the spawn footprint to any obstacle
    spawn_max_tries: int = 2000  # rejection-sampling attempts before giving up

    def __post_init__(self) -> None:
        def fail(name: str, rule: str) -> ConfigurationError:
            return ConfigurationError(
                f"HarbourConfig.{name} must be {rule}, got {getattr(self, name)!r}"
            )

        counts = {"n_bays_per_side": MAX_BAYS_PER_SIDE, "spawn_max_tries": MAX_SPAWN_TRIES}
        for name in ("n_bays_per_side", "n_occupied", "spawn_max_tries"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise fail(name, "an integer")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise fail(f.name, "a number")
            # Integers first: math.isfinite of an int beyond a float's range overflows.
            if f.name not in counts and f.name != "n_occupied" and not abs(value) <= MAX_LENGTH_M:
                raise fail(f.name, f"finite and at most {MAX_LENGTH_M:g} m (MAX_LENGTH_M)")
        for name, limit in counts.items():
            if not 1 <= getattr(self, name) <= limit:
                raise fail(name, f"in 1..{limit}")
        for name in (
            "bay_width",
            "bay_depth",
            "waterway_width",
            "pier_width",
            "wall_thickness",
            "moored_length",
            "moored_beam",
        ):
            if getattr(self, name) <= 0:
                raise fail(name, "> 0 m")
        for name in ("end_margin", "spawn_x_margin", "spawn_clearance"):
            if getattr(self, name) < 0:
                raise fail(name, ">= 0 m")
        n_bays = 2 * self.n_bays_per_side
        if not 0 <= self.n_occupied <= n_bays - 1:
            raise ConfigurationError(
                f"HarbourConfig.n_occupied={self.n_occupied} leaves no free bay: at most "
                f"{n_bays - 1} of {n_bays} bays can be occupied"
            )
        if self.moored_length >= self.bay_depth or self.moored_beam >= self.bay_width:
            raise ConfigurationError(
                f"HarbourConfig: moored vessel {self.moored_length} m x {self.moored_beam} m "
                f"does not fit a {self.bay_depth} m deep, {self.bay_width} m wide bay"
            )
        if self.spawn_y_half_width <= 0 or self.spawn_y_half_width >= self.waterway_width / 2:
            raise fail(
                "spawn_y_half_width",
                f"in (0, {self.waterway_width / 2}) m to stay in the waterway",
            )
        if max(map(abs, self.bounds)) > MAX_EXTENT_M:
            raise ConfigurationError(
                f"HarbourConfig: the basin {[round(b, 3) for b in self.bounds]} m reaches beyond "
                f"{MAX_EXTENT_M:g} m from the origin (MAX_EXTENT_M)"
            )
        if 2 * self.spawn_x_margin >= self.row_length:
            raise ConfigurationError(
                f"HarbourConfig: spawn x range [{self.spawn_x_margin}, "
                f"{self.row_length - self.spawn_x_margin}] is empty (spawn_x_margin="
                f"{self.spawn_x_margin} m of a {self.row_length} m row)"
            )

    @property
    def n_bays(self) -> int:
        return 2 * self.n_bays_per_side

    @property
    def row_length(self) -> float:
        """Length of one row of bays and piers along x, m."""
        return self.n_bays_per_side * self.bay_width + (self.n_bays_per_side + 1) * self.pier_width

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the basin including its walls, m."""
        wt = self.wall_thickness
        y_out = self.waterway_width / 2 + self.bay_depth + wt
        return (-self.end_margin - wt, -y_out, self.row_length + self.end_margin + wt, y_out)


@dataclass(frozen=True)
class Bay:
    """One docking bay: its outline and its docking target pose."""

    index: int
    side: int  # +1 north row, -1 south row
    polygon: Polygon = field(repr=False)
    target: Pose  # (x, y, psi): bay centre, bow pointing into the bay


#: What an obstacle can be. Piers and walls are the layout's own structure
#: (:func:`static_structure`); everything else lies in the water of a particular scenario:
#: vessels moored in bays or alongside the quay, anchored boats, pontoons, buoys and the
#: moles of a narrowed entrance (:mod:`asv.families`).
STATIC_KINDS = ("pier", "wall")
OBSTACLE_KINDS = (*STATIC_KINDS, "moored", "alongside", "anchored", "pontoon", "buoy", "mole")
#: The kinds that are vessels (the harbour rules' clearance and slow zones: asv.rules).
VESSEL_KINDS = ("moored", "alongside", "anchored")


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: a polygon and what it is (for figures and features)."""

    kind: str  # one of OBSTACLE_KINDS
    polygon: Polygon = field(repr=False)

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_KINDS:
            raise ConfigurationError(
                f"unknown obstacle kind {self.kind!r}; known: {', '.join(OBSTACLE_KINDS)}"
            )


def harbour_bays(config: HarbourConfig) -> tuple[Bay, ...]:
    """All bays of the layout, in index order (north row west to east, then south row)."""
    bays = []
    half = config.waterway_width / 2
    for side_index, side in enumerate((+1, -1)):
        for k in range(config.n_bays_per_side):
            x0 = config.pier_width + k * (config.bay_width + config.pier_width)
            y_near, y_far = side * half, side * (half + config.bay_depth)
            poly = box(x0, min(y_near, y_far), x0 + config.bay_width, max(y_near, y_far))
            centre = (x0 + config.bay_width / 2, side * (half + config.bay_depth / 2))
            bays.append(
                Bay(
                    index=side_index * config.n_bays_per_side + k,
                    side=side,
                    polygon=poly,
                    target=(centre[0], centre[1], side * math.pi / 2),
                )
            )
    return tuple(bays)


def static_structure(config: HarbourConfig) -> tuple[Obstacle, ...]:
    """Piers, quay walls and end walls: the obstacles every scenario shares."""
    half, depth, wt = config.waterway_width / 2, config.bay_depth, config.wall_thickness
    x_lo, _, x_hi, _ = config.bounds
    obstacles = []
    for side in (+1, -1):
        for k in range(config.n_bays_per_side + 1):
            x0 = k * (config.bay_width + config.pier_width)
            y_a, y_b = side * half, side * (half + depth)
            obstacles.append(
                Obstacle("pier", box(x0, min(y_a, y_b), x0 + config.pier_width, max(y_a, y_b)))
            )
        # Back wall of the bays, along the whole basin.
        y_a, y_b = side * (half + depth), side * (half + depth + wt)
        obstacles.append(Obstacle("wall", box(x_lo, min(y_a, y_b), x_hi, max(y_a, y_b))))
        # Quay face beside the rows of bays, out to the end walls.
        y_a, y_b = side * half, side * (half + depth)
        obstacles.append(Obstacle("wall", box(x_lo, min(y_a, y_b), 0.0, max(y_a, y_b))))
        obstacles.append(
            Obstacle("wall", box(config.row_length, min(y_a, y_b), x_hi, max(y_a, y_b)))
        )
    # End walls across the waterway.
    obstacles.append(Obstacle("wall", box(x_lo, -half, x_lo + wt, half)))
    obstacles.append(Obstacle("wall", box(x_hi - wt, -half, x_hi, half)))
    return tuple(obstacles)


@dataclass(frozen=True)
class Scenario:
    """Everything needed to rebuild one docking scenario, and the geometry it implies.

    Build one with :func:`make_scenario`; the record is complete on its own (the obstacle
    polygons are stored, not only the seed), so a dataset can rebuild it without the code that
    drew it.
    """

    seed: int
    config: HarbourConfig
    occupied: tuple[int, ...]  # indices of bays with a moored vessel, ascending
    goal_bay: int
    spawn: Pose  # (x, y, psi) of the vessel at t = 0
    obstacles: tuple[Obstacle, ...] = field(repr=False)
    goal_polygon: Polygon = field(repr=False)
    target: Pose  # docking target pose in the goal bay
    vessel_length: float  # m, the docking vessel's footprint
    vessel_beam: float  # m
    spawn_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # u, v (m/s), r (rad/s), body
    family: str = "paper"  # the harbour family that drew it (asv.families)
    # Moving vessels (asv.traffic), and the seed that drew them (None: none drawn, or given
    # by a harbour file). The simulator moves them; controllers only observe them.
    traffic: tuple[TrafficVessel, ...] = ()
    traffic_seed: int | None = None

    def __post_init__(self) -> None:
        nu0 = tuple(float(v) for v in self.spawn_velocity)
        if len(nu0) != 3 or not all(math.isfinite(v) for v in nu0):
            raise ScenarioError(
                f"spawn_velocity must be 3 finite numbers (u, v, r), got {self.spawn_velocity!r}"
            )
        object.__setattr__(self, "spawn_velocity", nu0)
        # Derived geometry, cached: the union and its prepared form make collision tests cheap.
        union = shapely.union_all([o.polygon for o in self.obstacles])
        shapely.prepare(union)
        object.__setattr__(self, "_union", union)

    @property
    def obstacle_union(self) -> shapely.Geometry:
        """Union of all obstacle polygons."""
        return self._union  # type: ignore[attr-defined]

    @property
    def bays(self) -> tuple[Bay, ...]:
        return harbour_bays(self.config)

    def footprint(self, pose: Pose | np.ndarray) -> Polygon:
        """The docking vessel's outline at ``pose`` (x, y, psi)."""
        return hull_polygon(self.vessel_length, self.vessel_beam, tuple(map(float, pose[:3])))

    def in_collision(self, pose: Pose | np.ndarray) -> bool:
        """True when the vessel's footprint at ``pose`` touches any obstacle or leaves the basin."""
        foot = self.footprint(pose)
        if not box(*self.config.bounds).contains(foot):
            return True
        return bool(self.obstacle_union.intersects(foot))

    def clearance(self, pose: Pose | np.ndarray) -> float:
        """Least distance (m) from the footprint at ``pose`` to any obstacle; 0 when touching."""
        return float(self.footprint(pose).distance(self.obstacle_union))

    def is_docked(
        self, eta: np.ndarray, nu: np.ndarray, tolerance: DockingTolerance | None = None
    ) -> bool:
        """The docked predicate: in the goal bay, at the target, slow.

        Parameters
        ----------
        eta : (3,) array
            Pose x, y (m), psi (rad).
        nu : (3,) array
            Body velocities u, v (m/s), r (rad/s).
        tolerance : DockingTolerance, optional
            Thresholds; the defaults when omitted.
        """
        tol = tolerance or DockingTolerance()
        pos_err = math.hypot(eta[0] - self.target[0], eta[1] - self.target[1])
        heading_err = abs(wrap_angle(eta[2] - self.target[2]))
        speed = math.hypot(nu[0], nu[1])
        return bool(
            pos_err <= tol.position_m
            and heading_err <= tol.heading_rad
            and speed <= tol.speed_mps
            and abs(nu[2]) <= tol.yaw_rate_radps
            and self.goal_polygon.contains(self.footprint(eta))
        )

    def target_errors(self, eta: np.ndarray) -> tuple[float, float]:
        """Position error (m) and absolute heading error (rad) to the docking target."""
        pos_err = math.hypot(eta[0] - self.target[0], eta[1] - self.target[1])
        return pos_err, abs(wrap_angle(eta[2] - self.target[2]))


@dataclass(frozen=True)
class DockingTolerance:
    """When a vessel counts as docked."""

    position_m: float = 0.2  # distance of the hull centre to the target
    heading_rad: float = math.radians(10.0)
    speed_mps: float = 0.05  # |(u, v)|: slow enough to be moored, not passing through
    yaw_rate_radps: float = 0.05


def make_scenario(
    seed: int, config: HarbourConfig | None = None, vessel: VesselParams = CYBERSHIP_II
) -> Scenario:
    """Draw a scenario: occupied bays, a collision-free spawn pose and the goal bay.

    Every random choice flows from ``seed`` (``numpy.random.default_rng``), so the same seed
    and configuration always give the same scenario.

    Raises
    ------
    ConfigurationError
        A negative seed, or the vessel is longer than a bay is deep or wider than a bay is wide.
    ScenarioError
        No spawn pose with the required clearance was found in ``spawn_max_tries`` draws.
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ConfigurationError(f"a scenario seed must be an integer >= 0, got {seed!r}")
    config = config or HarbourConfig()
    if vessel.length >= config.bay_depth or vessel.beam >= config.bay_width:
        raise ConfigurationError(
            f"the vessel ({vessel.length} m x {vessel.beam} m) does not fit a "
            f"{config.bay_depth} m x {config.bay_width} m bay"
        )
    rng = np.random.default_rng(seed)
    bays = harbour_bays(config)
    occupied = tuple(sorted(int(i) for i in rng.choice(config.n_bays, config.n_occupied, False)))
    moored = tuple(
        Obstacle("moored", hull_polygon(config.moored_length, config.moored_beam, bays[i].target))
        for i in occupied
    )
    obstacles = static_structure(config) + moored
    union = shapely.union_all([o.polygon for o in obstacles])
    shapely.prepare(union)
    x_lo, x_hi = config.spawn_x_margin, config.row_length - config.spawn_x_margin
    spawn = None
    for _ in range(config.spawn_max_tries):
        pose = (
            float(rng.uniform(x_lo, x_hi)),
            float(rng.uniform(-config.spawn_y_half_width, config.spawn_y_half_width)),
            float(wrap_angle(rng.uniform(-math.pi, math.pi))),
        )
        foot = hull_polygon(vessel.length, vessel.beam, pose)
        # Exact distance: a polygonal buffer lies inside the true offset region.
        if union.distance(foot) >= config.spawn_clearance and not union.intersects(foot):
            spawn = pose
            break
    if spawn is None:
        raise ScenarioError(
            f"seed {seed}: no spawn pose with {config.spawn_clearance} m clearance in "
            f"{config.spawn_max_tries} draws; reduce spawn_clearance or widen the spawn region"
        )
    free = [b for b in bays if b.index not in occupied]
    goal = min(free, key=lambda b: math.hypot(b.target[0] - spawn[0], b.target[1] - spawn[1]))
    return Scenario(
        seed=int(seed),
        config=config,
        occupied=occupied,
        goal_bay=goal.index,
        spawn=spawn,
        obstacles=obstacles,
        goal_polygon=goal.polygon,
        target=goal.target,
        vessel_length=vessel.length,
        vessel_beam=vessel.beam,
    )


def occupancy_grid(
    geometry: shapely.Geometry,
    x_centres: np.ndarray,
    y_centres: np.ndarray,
    subsamples: int = 1,
) -> np.ndarray:
    """Rasterise a geometry onto a grid of cells.

    Parameters
    ----------
    geometry : shapely geometry
        What to rasterise (for example ``scenario.obstacle_union`` or a bay polygon).
    x_centres : (W,) array
        x of the cell centres, m, evenly spaced and increasing.
    y_centres : (H,) array
        y of the cell centres, m, evenly spaced and increasing.
    subsamples : int
        Points per cell side: 1 tests the cell centre; k > 1 returns the covered fraction from a
        k x k lattice of points inside each cell.

    Returns
    -------
    (H, W) float array
        1.0 where covered (or the covered fraction), 0.0 elsewhere; row i is ``y_centres[i]``.
    """
    x_centres = np.asarray(x_centres, dtype=float)
    y_centres = np.asarray(y_centres, dtype=float)
    if x_centres.ndim != 1 or y_centres.ndim != 1 or len(x_centres) < 1 or len(y_centres) < 1:
        raise ConfigurationError("x_centres and y_centres must be non-empty 1-D arrays")
    if subsamples < 1:
        raise ConfigurationError(f"subsamples must be >= 1, got {subsamples}")
    if len(x_centres) < 2 or len(y_centres) < 2:
        raise ConfigurationError("occupancy_grid needs at least two cell centres per axis")
    dx, dy = x_centres[1] - x_centres[0], y_centres[1] - y_centres[0]
    for name, axis, step in (("x_centres", x_centres, dx), ("y_centres", y_centres, dy)):
        if step <= 0 or not np.allclose(np.diff(axis), step, rtol=1e-6, atol=1e-9):
            raise ConfigurationError(f"{name} must be evenly spaced and increasing")
    offsets = (np.arange(subsamples) + 0.5) / subsamples - 0.5
    xs = (x_centres[:, None] + offsets[None, :] * dx).ravel()
    ys = (y_centres[:, None] + offsets[None, :] * dy).ravel()
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    inside = shapely.intersects_xy(geometry, xx, yy)  # boundary counts as covered
    h, w = len(y_centres), len(x_centres)
    return inside.reshape(h, subsamples, w, subsamples).mean(axis=(1, 3))


def scenario_to_dict(scenario: Scenario) -> dict:
    """A JSON-ready description of ``scenario`` (floats round-trip exactly)."""
    return {
        "seed": scenario.seed,
        "config": dataclasses.asdict(scenario.config),
        "occupied": list(scenario.occupied),
        "goal_bay": scenario.goal_bay,
        "spawn": list(scenario.spawn),
        "target": list(scenario.target),
        "vessel_length": scenario.vessel_length,
        "vessel_beam": scenario.vessel_beam,
        "spawn_velocity": list(scenario.spawn_velocity),
        "family": scenario.family,
        "obstacles": [
            {"kind": o.kind, "exterior": [list(c) for c in o.polygon.exterior.coords]}
            for o in scenario.obstacles
        ],
        "goal_polygon": [list(c) for c in scenario.goal_polygon.exterior.coords],
        # Written only when there is traffic, so that dicts without it stay as they were.
        **(
            {
                "traffic": [vessel_to_dict(v) for v in scenario.traffic],
                "traffic_seed": scenario.traffic_seed,
            }
            if scenario.traffic
            else {}
        ),
    }


def scenario_from_dict(data: dict) -> Scenario:
    """Inverse of :func:`scenario_to_dict`; raises KeyError/TypeError/ValueError when malformed.

    Dicts written before families existed (no ``spawn_velocity``, no ``family``) load as paper
    scenarios starting at rest; dicts without ``traffic`` have none.
    """
    return Scenario(
        seed=int(data["seed"]),
        config=HarbourConfig(**data["config"]),
        occupied=tuple(int(i) for i in data["occupied"]),
        goal_bay=int(data["goal_bay"]),
        spawn=tuple(float(v) for v in data["spawn"]),
        obstacles=tuple(
            Obstacle(str(o["kind"]), Polygon([tuple(c) for c in o["exterior"]]))
            for o in data["obstacles"]
        ),
        goal_polygon=Polygon([tuple(c) for c in data["goal_polygon"]]),
        target=tuple(float(v) for v in data["target"]),
        vessel_length=float(data["vessel_length"]),
        vessel_beam=float(data["vessel_beam"]),
        spawn_velocity=tuple(float(v) for v in data.get("spawn_velocity", (0.0, 0.0, 0.0))),
        family=str(data.get("family", "paper")),
        traffic=traffic_from_list(data.get("traffic", []), "scenario traffic"),
        traffic_seed=None if data.get("traffic_seed") is None else int(data["traffic_seed"]),
    )
