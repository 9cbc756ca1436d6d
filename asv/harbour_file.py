"""A user's harbour from a TOML file (``--harbour FILE``).

The file (all tables optional; ``examples/harbours/marina.toml`` is a complete example)::

    name = "marina"            # recorded as the scenarios' family (default: the file's stem)
    occupied = [1, 4]          # fixed occupied bays (default: [harbour] n_occupied at random)

    [harbour]                  # any asv.harbour.HarbourConfig field (default: the paper's)
    n_bays_per_side = 3
    waterway_width = 9.0

    [spawn]                    # where the vessel starts (default: anywhere in the waterway)
    x = [-4.0, -1.0]           # m, world frame
    y = [-2.0, 2.0]            # m
    speed = [0.0, 0.15]        # m/s, |(u, v)|, any direction in the body frame (default 0)
    yaw_rate = 0.05            # rad/s, |r| at most (default 0)

    [[clutter]]                # zero or more items in the waterway
    kind = "pontoon"           # alongside | anchored | pontoon | buoy | mole
    box = [4.0, -1.0, 8.0, 0.5]          # xmin, ymin, xmax, ymax (m); or exactly one of:
    # polygon = [[x, y], [x, y], ...]    # a simple polygon (m)
    # circle = [x, y, radius]            # a buoy (m)
    # hull = [x, y, psi, length, beam]   # a boat outline (m, rad), as asv.harbour.hull_polygon

    [[traffic]]                # zero or more moving vessels (docs/traffic.md, asv.traffic)
    kind = "transit"           # transit | leave | enter (a label)
    path = [[-4.0, -2.0], [14.0, -2.0]]  # waypoints, m
    speed = 0.25               # m/s; optional: length, beam, start_s, pause_at_m, pause_s,
                               # vanish, yields

``occupied``, when given, sets ``n_occupied`` itself (a different ``[harbour] n_occupied``
beside it is refused).

The file is untrusted input: it is read within the bounds of :mod:`asv.untrusted` (size,
nesting, string length) and every count and number is bounded before any geometry is built
(:data:`MAX_CLUTTER_ITEMS`, :data:`MAX_POLYGON_VERTICES`, :data:`MAX_CLUTTER_VERTICES`,
:data:`MAX_NAME_CHARS`, the spawn limits here; :data:`asv.harbour.MAX_BAYS_PER_SIDE`,
:data:`~asv.harbour.MAX_LENGTH_M` and :data:`~asv.harbour.MAX_EXTENT_M` for the layout and
every coordinate). Every problem is one :class:`~asv.errors.ConfigurationError` line that
names the file and the key: not TOML, an unknown key, a wrong type, a value beyond its bound,
impossible geometry (a layout HarbourConfig refuses, clutter outside the waterway or over a
bay, a spawn region outside the basin), or a harbour in which no scenario can be drawn
(checked by drawing seed 0).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import reprlib
from pathlib import Path

import shapely
from shapely.geometry import Point, Polygon, box

from asv.errors import ConfigurationError, PlanningFailure, ScenarioError
from asv.families import CLUTTER_KINDS, HarbourSpec, SpawnRegion, draw_harbour
from asv.harbour import (
    MAX_BAYS_PER_SIDE,
    MAX_EXTENT_M,
    HarbourConfig,
    Obstacle,
    hull_polygon,
)
from asv.traffic import traffic_from_list, vessel_to_dict
from asv.untrusted import bounded_number, check_shape, parse_toml, read_text

#: Most characters of a harbour's name, which becomes part of file and directory names; its
#: characters are letters, digits and ``_ . -``, the first a letter or digit (no hidden file,
#: no option, no path separator, no space).
MAX_NAME_CHARS = 64
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
#: Most ``[[clutter]]`` items, vertices of one ``polygon`` and vertices of all clutter (a
#: circle counts 16, a hull 5, a box 4). Every clutter corner becomes corners of the planner's
#: free space, and the shortest path's visibility graph grows with their square: at these
#: bounds a scenario still draws in a few seconds.
MAX_CLUTTER_ITEMS = 32
MAX_POLYGON_VERTICES = 64
MAX_CLUTTER_VERTICES = 512
#: m/s and rad/s: the largest spawn speed |(u, v)| and yaw rate (CyberShip II's top speed is
#: 0.58 m/s; a faster start is not a docking scenario, and a huge one overflows the plant).
MAX_SPAWN_SPEED = 1.0
MAX_SPAWN_YAW_RATE = 1.0
#: m2, the smallest area of a clutter item (1 cm2): a sliver is no obstacle and degenerates in
#: GEOS.
MIN_CLUTTER_AREA = 1e-4
#: rad, the largest |psi| of a ``hull`` (one turn either way admits both usual conventions).
MAX_HULL_HEADING = 2 * math.pi

_TOP_KEYS = ("name", "occupied", "harbour", "spawn", "clutter", "traffic")
_SPAWN_KEYS = ("x", "y", "speed", "yaw_rate")
_SHAPES = {"box": 4, "polygon": None, "circle": 3, "hull": 5}


def load_harbour(path: str | Path, check: bool = True) -> HarbourSpec:
    """Read a harbour file; see the module docstring for its keys.

    Parameters
    ----------
    path : path
        The TOML file.
    check : bool
        Draw scenario seed 0 in it, so that a harbour in which nothing can be drawn is refused
        now, not in the middle of a run.

    Raises
    ------
    ConfigurationError
        One line: the file, the key and what is wrong with it.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigurationError(f"--harbour {path}: no such file")
    try:
        text = read_text(path, "harbour file")  # its messages start with the path
    except ConfigurationError as exc:
        raise ConfigurationError(f"--harbour {exc}") from None
    data = parse_toml(text, f"--harbour {path}")
    return harbour_from_data(data, f"--harbour {path}", path.stem, check)


def harbour_from_data(
    data: dict, where: str, default_name: str = "harbour", check: bool = True
) -> HarbourSpec:
    """The harbour of the parsed TOML (or JSON) ``data`` of a harbour file: what
    :func:`load_harbour` does once the file is parsed.

    Parameters
    ----------
    data : dict
        The parsed file.
    where : str
        What every message starts with (``--harbour PATH``).
    default_name : str
        The name when ``data`` gives none.
    check : bool
        Draw scenario seed 0, as :func:`load_harbour`.

    Raises
    ------
    ConfigurationError
        One line starting with ``where``.
    """
    check_shape(data, where)
    try:
        spec = spec_from_dict(data, default_name=default_name)
        if check:
            draw_harbour(spec, 0)
    except (ConfigurationError, ScenarioError, PlanningFailure) as exc:
        raise ConfigurationError(f"{where}: {exc}") from None
    return spec


def spec_from_dict(data: dict, default_name: str = "harbour") -> HarbourSpec:
    """A :class:`HarbourSpec` from the parsed TOML (or JSON) of a harbour file."""
    _table(data, "a harbour")
    _known(data, _TOP_KEYS, "the top level")
    name = _name(data["name"]) if "name" in data else _name(default_name, "the file's stem ")
    fields = data.get("harbour", {})
    _table(fields, "[harbour]")
    _known(fields, [f.name for f in dataclasses.fields(HarbourConfig)], "[harbour]")
    for key, value in fields.items():
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigurationError(
                f"[harbour]: HarbourConfig.{key} must be a number, got {_short(value)}"
            )
    occupied = _occupied(data.get("occupied"), fields)
    try:
        # A fixed occupancy sets the count itself: the layout is checked without it first.
        config = HarbourConfig(**(fields if occupied is None else {**fields, "n_occupied": 0}))
    except ConfigurationError as exc:
        raise ConfigurationError(f"[harbour]: {exc}") from None
    if occupied is not None:
        try:
            HarbourSpec(config, occupied=occupied)  # distinct indices of bays, one left free
        except ConfigurationError as exc:
            raise ConfigurationError(f"occupied: {exc}") from None
        config = dataclasses.replace(config, n_occupied=len(occupied))
    spawn = _spawn(data.get("spawn"), config)
    clutter = tuple(_clutter(item, k, config) for k, item in enumerate(_items(data)))
    vertices = sum(len(o.polygon.exterior.coords) - 1 for o in clutter)
    if vertices > MAX_CLUTTER_VERTICES:
        raise ConfigurationError(
            f"clutter: {vertices} vertices in all, at most {MAX_CLUTTER_VERTICES} "
            "(MAX_CLUTTER_VERTICES; a circle counts 16, a hull 5, a box 4)"
        )
    traffic = traffic_from_list(data.get("traffic", []), "[[traffic]]")
    try:
        return HarbourSpec(config, clutter, occupied, spawn, name=name, traffic=traffic)
    except ConfigurationError as exc:
        key = "occupied" if occupied is not None and "occupied" in str(exc) else "clutter"
        raise ConfigurationError(f"{key}: {exc}") from None


def spec_to_dict(spec: HarbourSpec) -> dict:
    """A JSON-ready description of ``spec`` that :func:`spec_from_dict` reads back (clutter as
    polygons); what manifests and benchmark settings record."""
    data: dict = {
        "name": spec.name,
        "harbour": dataclasses.asdict(spec.config),
        "clutter": [
            {"kind": o.kind, "polygon": [list(c) for c in o.polygon.exterior.coords[:-1]]}
            for o in spec.clutter
        ],
    }
    if spec.occupied is not None:
        data["occupied"] = list(spec.occupied)
    if spec.traffic:  # only when there is some: harbours without traffic keep their record
        data["traffic"] = [vessel_to_dict(v) for v in spec.traffic]
    if spec.spawn is not None:
        data["spawn"] = dataclasses.asdict(spec.spawn)
        data["spawn"] = {
            k: list(v) if isinstance(v, tuple) else v for k, v in data["spawn"].items()
        }
    return data


# ------------------------------------------------------------------------------ helpers
def _short(value) -> str:
    """``repr`` cut to a few items and characters: a message stays one short line."""
    return reprlib.repr(value)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value, limit: float = MAX_EXTENT_M) -> bool:
    """:func:`asv.untrusted.bounded_number`, within the basin's extent by default."""
    return bounded_number(value, limit)


def _table(value, where: str) -> None:
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where} must be a table, got {_short(value)}")


def _name(name, origin: str = "") -> str:
    """The harbour's name: :data:`MAX_NAME_CHARS` of letters, digits and ``_ . -``."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or len(name) > MAX_NAME_CHARS:
        hint = '; set name = "..." in the file' if origin else ""
        raise ConfigurationError(
            f"name ({origin}{_short(name)}) must be 1-{MAX_NAME_CHARS} letters, digits and "
            f"_ . - starting with a letter or digit (it becomes part of file names){hint}"
        )
    if name in ("paper", "varied", "mixed"):
        raise ConfigurationError(f"name {name!r} is a built-in family's; choose another")
    return name


def _occupied(occupied, fields: dict) -> tuple[int, ...] | None:
    """The fixed occupied bays, or None; a different ``[harbour] n_occupied`` is refused."""
    if occupied is None:
        return None
    if (
        not isinstance(occupied, list)
        or len(occupied) >= 2 * MAX_BAYS_PER_SIDE
        or not all(_is_int(i) for i in occupied)
    ):
        raise ConfigurationError(
            f"occupied must be a list of fewer than {2 * MAX_BAYS_PER_SIDE} bay indices, "
            f"got {_short(occupied)}"
        )
    if "n_occupied" in fields and fields["n_occupied"] != len(occupied):
        raise ConfigurationError(
            f"occupied {_short(occupied)} holds {len(occupied)} bays but [harbour] n_occupied "
            f"= {_short(fields['n_occupied'])}; leave n_occupied out (occupied sets it)"
        )
    return tuple(occupied)


def _known(table: dict, keys, where: str) -> None:
    unknown = sorted(set(table) - set(keys))
    if unknown:
        raise ConfigurationError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(keys)}")


def _spawn(table, config: HarbourConfig) -> SpawnRegion | None:
    if table is None:
        return None
    _table(table, "[spawn]")
    _known(table, _SPAWN_KEYS, "[spawn]")
    x0, y0, x1, y1 = config.bounds
    wt = config.wall_thickness
    values = {}
    for key in ("x", "y", "speed"):
        if key in table:
            pair = table[key]
            limit, unit = (MAX_SPAWN_SPEED, "m/s") if key == "speed" else (MAX_EXTENT_M, "m")
            ok = isinstance(pair, list) and len(pair) == 2
            if not (ok and all(_is_number(v, limit) for v in pair)):
                raise ConfigurationError(
                    f"[spawn] {key} must be two numbers [lo, hi] within +-{limit:g} {unit}, "
                    f"got {_short(pair)}"
                )
            values[key] = tuple(float(v) for v in pair)
    yaw = table.get("yaw_rate", 0.0)
    if not _is_number(yaw, MAX_SPAWN_YAW_RATE):
        raise ConfigurationError(
            f"[spawn] yaw_rate must be a number in [0, {MAX_SPAWN_YAW_RATE:g}] rad/s, "
            f"got {_short(yaw)}"
        )
    half = config.waterway_width / 2
    region = SpawnRegion(
        x=values.get("x", (x0 + wt, x1 - wt)),
        y=values.get("y", (-half, half)),
        speed=values.get("speed", (0.0, 0.0)),
        yaw_rate=float(yaw),
    )
    if region.x[0] < x0 + wt or region.x[1] > x1 - wt:
        raise ConfigurationError(
            f"[spawn] x {list(region.x)} leaves the basin's water [{x0 + wt}, {x1 - wt}] m"
        )
    if region.y[0] < -half or region.y[1] > half:
        raise ConfigurationError(
            f"[spawn] y {list(region.y)} leaves the waterway [{-half}, {half}] m"
        )
    return region


def _items(data: dict) -> list:
    items = data.get("clutter", [])
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ConfigurationError("clutter must be an array of tables ([[clutter]])")
    if len(items) > MAX_CLUTTER_ITEMS:
        raise ConfigurationError(
            f"clutter: {len(items)} items, at most {MAX_CLUTTER_ITEMS} (MAX_CLUTTER_ITEMS)"
        )
    return items


def _clutter(item: dict, k: int, config: HarbourConfig) -> Obstacle:
    where = f"clutter[{k}]"
    _known(item, ("kind", *_SHAPES), where)
    kind = item.get("kind")
    if kind not in CLUTTER_KINDS:
        raise ConfigurationError(
            f"{where} kind must be one of {', '.join(CLUTTER_KINDS)}, got {kind!r}"
        )
    shapes = [s for s in _SHAPES if s in item]
    if len(shapes) != 1:
        raise ConfigurationError(
            f"{where} needs exactly one of {', '.join(_SHAPES)}, got {shapes or 'none'}"
        )
    shape = shapes[0]
    polygon = _polygon(shape, item[shape], f"{where} {shape}")
    # A sliver (a box 1e-300 m wide, a tiny circle) is no obstacle and degenerates in GEOS.
    if not polygon.is_valid or polygon.area < MIN_CLUTTER_AREA:
        raise ConfigurationError(
            f"{where} ({kind}) {shape} has an area of {polygon.area:.3g} m2, under "
            f"{MIN_CLUTTER_AREA:g} m2 (MIN_CLUTTER_AREA)"
        )
    half = config.waterway_width / 2
    x0, _, x1, _ = config.bounds
    water = box(x0 + config.wall_thickness, -half, x1 - config.wall_thickness, half)
    if not water.buffer(1e-9).covers(polygon):
        raise ConfigurationError(
            f"{where} ({kind}) at {[round(b, 3) for b in polygon.bounds]} leaves the waterway "
            f"x [{x0 + config.wall_thickness}, {x1 - config.wall_thickness}], "
            f"y [{-half}, {half}] m"
        )
    # Bays lie beyond the waterway's edges, so clutter in the waterway never covers one.
    return Obstacle(kind, polygon)


def _polygon(shape: str, value, where: str) -> Polygon:
    n = _SHAPES[shape]
    if shape == "polygon":
        ok = (
            isinstance(value, list)
            and 3 <= len(value) <= MAX_POLYGON_VERTICES
            and all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in value)
        )
        if not ok:
            raise ConfigurationError(
                f"{where} must be a list of 3-{MAX_POLYGON_VERTICES} [x, y] points "
                f"(MAX_POLYGON_VERTICES) within +-{MAX_EXTENT_M:g} m"
            )
        polygon = Polygon([tuple(map(float, p)) for p in value])
        if not polygon.is_valid or polygon.area <= 0:
            raise ConfigurationError(
                f"{where} is not a simple polygon ({shapely.is_valid_reason(polygon)})"
            )
        return polygon
    if not (isinstance(value, list) and len(value) == n and all(map(_is_number, value))):
        raise ConfigurationError(
            f"{where} must be {n} numbers within +-{MAX_EXTENT_M:g}, got {_short(value)}"
        )
    v = [float(x) for x in value]
    if shape == "box":
        if v[2] <= v[0] or v[3] <= v[1]:
            raise ConfigurationError(f"{where} {v} is empty: needs xmin < xmax and ymin < ymax")
        return box(*v)
    if shape == "circle":
        if v[2] <= 0:
            raise ConfigurationError(f"{where} radius must be > 0 m, got {v[2]}")
        return Point(v[0], v[1]).buffer(v[2], quad_segs=4)
    if v[3] <= 0 or v[4] <= 0:
        raise ConfigurationError(f"{where} length and beam must be > 0 m, got {v[3:]}")
    if abs(v[2]) > MAX_HULL_HEADING:
        raise ConfigurationError(
            f"{where} psi must be within +-2 pi rad (MAX_HULL_HEADING), got {v[2]}"
        )
    return hull_polygon(v[3], v[4], (v[0], v[1], v[2]))
