"""Harbour rules: what a careful skipper keeps to, as data, and the geometry they imply.

The rules (:class:`HarbourRules`, each one on or off with its thresholds):

* **lane** - right-hand traffic: keep to the starboard half of the waterway wherever the way
  allows. Going east (+x) the starboard half is the south one (y < 0), going west the north one.
  The way allows it (:func:`lane_applies`) in the waterway, farther than ``release_m`` along it
  from the goal bay's axis (where the vessel must cross to its bay), and where the starboard
  half's centre line has room for the hull (a pontoon or mole there leaves no lane).
* **clearance** - pass moored, alongside and anchored vessels (:data:`VESSEL_KINDS`) with at
  least ``vessels_m`` between the hulls. Piers, walls and buoys keep the planner's margin.
* **slow_zone** - at most ``speed_mps`` within ``radius_m`` of those vessels and inside the goal
  bay (:func:`slow_zone`).
* **approach** - enter the bay along its axis from a set-up point at least ``setup_m`` outside
  its mouth.

The expert that keeps them (:mod:`asv.expert_rules`) and the metrics that measure them
(:func:`asv.metrics.rule_metrics`) read the same :class:`HarbourRules` and the same geometry
from here, so a rule means one thing everywhere. A ``[rules]`` TOML table
(:func:`rules_from_table`, :func:`load_rules`) sets them; the file is untrusted input
(:mod:`asv.untrusted`), every value bounded.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point

from asv.errors import ConfigurationError
from asv.harbour import VESSEL_KINDS, Scenario
from asv.planner import footprint_radius
from asv.untrusted import read_toml

#: Largest threshold a rules file may set (m or m/s): beyond it a rule covers the whole basin.
MAX_RULE_VALUE = 50.0


def _check(rule: object, name: str, low: float, strict: bool) -> None:
    value = getattr(rule, name)
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real)
    ok = ok and math.isfinite(value) and value <= MAX_RULE_VALUE
    ok = ok and (value > low if strict else value >= low)
    if not ok:
        bound = f"> {low}" if strict else f">= {low}"
        raise ConfigurationError(
            f"rules.{type(rule).KEY}.{name} must be a number {bound} and <= {MAX_RULE_VALUE:g}, "
            f"got {value!r}"
        )


@dataclass(frozen=True)
class LaneRule:
    """Keep to the starboard half of the waterway (right-hand traffic)."""

    KEY = "lane"
    enabled: bool = True
    release_m: float = 3.0  # m along the waterway from the goal bay's axis where it lapses
    min_speed_mps: float = 0.05  # m/s along the waterway below which there is no direction

    def __post_init__(self) -> None:
        _check(self, "release_m", 0.0, strict=False)
        _check(self, "min_speed_mps", 0.0, strict=True)


@dataclass(frozen=True)
class ClearanceRule:
    """Least hull-to-hull distance to moored, alongside and anchored vessels."""

    KEY = "clearance"
    enabled: bool = True
    vessels_m: float = 1.0  # m

    def __post_init__(self) -> None:
        _check(self, "vessels_m", 0.0, strict=False)


@dataclass(frozen=True)
class SlowZoneRule:
    """A speed limit near vessels and inside the goal bay."""

    KEY = "slow_zone"
    enabled: bool = True
    radius_m: float = 2.0  # m around each vessel's hull
    speed_mps: float = 0.25  # m/s over ground
    in_bay: bool = True  # the goal bay is a slow zone too

    def __post_init__(self) -> None:
        _check(self, "radius_m", 0.0, strict=False)
        _check(self, "speed_mps", 0.0, strict=True)


@dataclass(frozen=True)
class ApproachRule:
    """Enter the bay along its axis from a set-up point outside the mouth."""

    KEY = "approach"
    enabled: bool = True
    setup_m: float = 1.5  # m, least distance of the set-up point from the bay's mouth

    def __post_init__(self) -> None:
        _check(self, "setup_m", 0.0, strict=True)


@dataclass(frozen=True)
class HarbourRules:
    """Every rule of the harbour (the defaults: all on, the thresholds above)."""

    lane: LaneRule = LaneRule()
    clearance: ClearanceRule = ClearanceRule()
    slow_zone: SlowZoneRule = SlowZoneRule()
    approach: ApproachRule = ApproachRule()


DEFAULT_RULES = HarbourRules()
_RULE_CLASSES = {"lane": LaneRule, "clearance": ClearanceRule}
_RULE_CLASSES |= {"slow_zone": SlowZoneRule, "approach": ApproachRule}


def rules_from_table(table: object, where: str = "rules") -> HarbourRules:
    """:class:`HarbourRules` from a ``[rules]`` table: ``{"lane": {"enabled": false}, ...}``.

    Rules and keys left out keep their defaults; an unknown rule or key, or a value of the
    wrong type, is one :class:`~asv.errors.ConfigurationError` line naming ``where``.
    """
    if not isinstance(table, dict):
        raise ConfigurationError(f"{where}: [rules] must be a table")
    unknown = sorted(set(table) - set(_RULE_CLASSES))
    if unknown:
        raise ConfigurationError(
            f"{where}: unknown rule {unknown[0]!r}; known: {', '.join(_RULE_CLASSES)}"
        )
    rules = {}
    for name, cls in _RULE_CLASSES.items():
        entry = table.get(name, {})
        if not isinstance(entry, dict):
            raise ConfigurationError(f"{where}: [rules.{name}] must be a table")
        keys = {f.name: f for f in dataclasses.fields(cls)}
        bad = sorted(set(entry) - set(keys))
        if bad:
            raise ConfigurationError(
                f"{where}: unknown key rules.{name}.{bad[0]}; known: {', '.join(keys)}"
            )
        for key, value in entry.items():
            is_flag = keys[key].type in ("bool", bool)
            if is_flag != isinstance(value, bool):
                kind = "true or false" if is_flag else "a number"
                raise ConfigurationError(f"{where}: rules.{name}.{key} must be {kind}")
        try:
            rules[name] = cls(**entry)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{where}: {exc}") from None
    return HarbourRules(**rules)


def load_rules(path: str | Path) -> HarbourRules:
    """The ``[rules]`` table of a TOML file (a rules file, or a harbour file that has one)."""
    data = read_toml(path, "rules file")
    return rules_from_table(data.get("rules", {}), str(path))


def rules_to_table(rules: HarbourRules) -> dict:
    """The inverse of :func:`rules_from_table` (every key written)."""
    return dataclasses.asdict(rules)


# ---------------------------------------------------------------------------- geometry
def vessel_polygons(scenario: Scenario) -> list:
    """Hull polygons of the moored, alongside and anchored vessels of ``scenario``."""
    return [o.polygon for o in scenario.obstacles if o.kind in VESSEL_KINDS]


def goal_direction(scenario: Scenario, x: np.ndarray) -> np.ndarray:
    """Direction of travel along the waterway towards the goal at ``x``: +1 east, -1 west."""
    return np.where(np.asarray(x, dtype=float) <= scenario.target[0], 1.0, -1.0)


def in_starboard_half(y: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """True where ``y`` is in the starboard half for travel in ``direction`` (+1 east)."""
    return np.asarray(y, dtype=float) * np.asarray(direction, dtype=float) < 0.0


def lane_applies(
    scenario: Scenario, x: np.ndarray, y: np.ndarray, direction: np.ndarray, rule: LaneRule
) -> np.ndarray:
    """Where the lane rule holds for a vessel at (``x``, ``y``) going ``direction`` (+1 east).

    In the waterway (``|y|`` within its half width), farther than ``rule.release_m`` along
    it from the goal bay's axis, and where the starboard half's centre line, at
    ``y = -direction * width / 4``, is at least the hull's circumscribed radius from every
    obstacle (else the way does not allow the lane). False everywhere when the rule is off.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    direction = np.broadcast_to(np.asarray(direction, dtype=float), x.shape)
    if not rule.enabled:
        return np.zeros(x.shape, dtype=bool)
    half = scenario.config.waterway_width / 2
    radius = footprint_radius(scenario.vessel_length, scenario.vessel_beam)
    lane_y = -direction * half / 2
    room = shapely.distance(scenario.obstacle_union, shapely.points(x, lane_y)) >= radius
    return (np.abs(y) < half) & (np.abs(x - scenario.target[0]) > rule.release_m) & room


def slow_zone(scenario: Scenario, rule: SlowZoneRule):
    """The slow zones of ``scenario`` as one shapely geometry (empty when the rule is off)."""
    if not rule.enabled:
        return shapely.GeometryCollection()
    zones = [shapely.buffer(p, rule.radius_m) for p in vessel_polygons(scenario)]
    if rule.in_bay:
        zones.append(scenario.goal_polygon)
    return shapely.union_all(zones) if zones else shapely.GeometryCollection()


def in_slow_zone(scenario: Scenario, xy: np.ndarray, rule: SlowZoneRule) -> np.ndarray:
    """(N,) True where the hull centre at ``xy`` (N, 2) is inside a slow zone."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    zone = slow_zone(scenario, rule)
    if zone.is_empty:
        return np.zeros(len(xy), dtype=bool)
    shapely.prepare(zone)
    return shapely.contains_xy(zone, xy[:, 0], xy[:, 1]) | shapely.intersects_xy(
        zone.boundary, xy[:, 0], xy[:, 1]
    )


def bay_mouth_y(scenario: Scenario) -> float:
    """y of the goal bay's mouth (where it opens onto the waterway), m."""
    side = 1.0 if scenario.target[1] > 0 else -1.0
    return side * scenario.config.waterway_width / 2


def setup_point(scenario: Scenario, rule: ApproachRule) -> tuple[float, float]:
    """The set-up point on the goal bay's axis, ``rule.setup_m`` out from its mouth."""
    mouth = bay_mouth_y(scenario)
    return scenario.target[0], mouth - math.copysign(rule.setup_m, mouth)


def point_clearance_to_vessels(scenario: Scenario, x: float, y: float) -> float:
    """Distance (m) from the point (x, y) to the nearest vessel hull; inf without vessels."""
    polygons = vessel_polygons(scenario)
    if not polygons:
        return math.inf
    return float(min(shapely.distance(p, Point(x, y)) for p in polygons))
