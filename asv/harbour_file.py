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

Every problem is one :class:`~asv.errors.ConfigurationError` line that names the file and the
key: not TOML, an unknown key, a wrong type, impossible geometry (a layout HarbourConfig
refuses, clutter outside the waterway or over a bay, a spawn region outside the basin), or a
harbour in which no scenario can be drawn (checked by drawing seed 0).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from pathlib import Path

import shapely
from shapely.geometry import Point, Polygon, box

from asv.errors import ConfigurationError, ScenarioError
from asv.families import CLUTTER_KINDS, HarbourSpec, SpawnRegion, draw_harbour
from asv.harbour import HarbourConfig, Obstacle, hull_polygon

_TOP_KEYS = ("name", "occupied", "harbour", "spawn", "clutter")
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
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigurationError(f"--harbour {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"--harbour {path}: cannot read it ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"--harbour {path}: not TOML ({exc})") from None
    try:
        spec = spec_from_dict(data, default_name=path.stem)
        if check:
            draw_harbour(spec, 0)
    except (ConfigurationError, ScenarioError) as exc:
        raise ConfigurationError(f"--harbour {path}: {exc}") from None
    return spec


def spec_from_dict(data: dict, default_name: str = "harbour") -> HarbourSpec:
    """A :class:`HarbourSpec` from the parsed TOML (or JSON) of a harbour file."""
    _known(data, _TOP_KEYS, "the top level")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ConfigurationError(f"name must be a non-empty string, got {name!r}")
    if name in ("paper", "varied", "mixed"):
        raise ConfigurationError(f"name {name!r} is a built-in family's; choose another")
    fields = data.get("harbour", {})
    _table(fields, "[harbour]")
    _known(fields, [f.name for f in dataclasses.fields(HarbourConfig)], "[harbour]")
    try:
        config = HarbourConfig(**fields)
    except ConfigurationError as exc:
        raise ConfigurationError(f"[harbour]: {exc}") from None
    occupied = data.get("occupied")
    if occupied is not None:
        if not isinstance(occupied, list) or not all(_is_int(i) for i in occupied):
            raise ConfigurationError(f"occupied must be a list of bay indices, got {occupied!r}")
        occupied = tuple(occupied)
    spawn = _spawn(data.get("spawn"), config)
    clutter = tuple(_clutter(item, k, config) for k, item in enumerate(_items(data)))
    try:
        return HarbourSpec(config, clutter, occupied, spawn, name=name)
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
    if spec.spawn is not None:
        data["spawn"] = dataclasses.asdict(spec.spawn)
        data["spawn"] = {
            k: list(v) if isinstance(v, tuple) else v for k, v in data["spawn"].items()
        }
    return data


# ------------------------------------------------------------------------------ helpers
def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _table(value, where: str) -> None:
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where} must be a table, got {value!r}")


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
            if not (isinstance(pair, list) and len(pair) == 2 and all(map(_is_number, pair))):
                raise ConfigurationError(
                    f"[spawn] {key} must be two numbers [lo, hi], got {pair!r}"
                )
            values[key] = tuple(float(v) for v in pair)
    yaw = table.get("yaw_rate", 0.0)
    if not _is_number(yaw):
        raise ConfigurationError(f"[spawn] yaw_rate must be a number (rad/s), got {yaw!r}")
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
            and len(value) >= 3
            and all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in value)
        )
        if not ok:
            raise ConfigurationError(f"{where} must be a list of at least 3 [x, y] points")
        polygon = Polygon([tuple(map(float, p)) for p in value])
        if not polygon.is_valid or polygon.area <= 0:
            raise ConfigurationError(
                f"{where} is not a simple polygon ({shapely.is_valid_reason(polygon)})"
            )
        return polygon
    if not (isinstance(value, list) and len(value) == n and all(map(_is_number, value))):
        raise ConfigurationError(f"{where} must be {n} numbers, got {value!r}")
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
    return hull_polygon(v[3], v[4], (v[0], v[1], v[2]))
