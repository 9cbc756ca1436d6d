"""Named plant conditions: what the plant applies and the controllers never see.

A :class:`Condition` is a frozen record with a name: a current (speed, and a fixed direction or
one drawn per scenario from a seeded generator), force gusts, a thruster lag, plant parameters
that differ from the controllers' model (mass and damping scale factors) and measurement noise.
:meth:`Condition.plant_config` turns it into the :class:`asv.sim.PlantConfig` of one scenario;
only the plant is built from that, so a controller meets the condition but is never given it.

:data:`ROBUSTNESS` is the robustness suite's matrix of conditions (``asvdock bench --suite
robustness``), :data:`GENERALISATION` the generalisation suite's (run on both harbour
families); :func:`load_conditions` reads more, combinations included, from a TOML file;
:data:`PRESETS` are the conditions of ``asvdock bench --disturbance calm|current|gusts``, which
give exactly the plants those presets always gave.

Examples
--------
>>> from asv.conditions import Condition
>>> c = Condition("current+lag", current_speed=0.1, thrust_time_constant=0.3)
>>> plant = c.plant_config(seed=7)  # the current's direction is drawn from seed 7
"""

from __future__ import annotations

import dataclasses
import math
import re
import reprlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asv.errors import ConfigurationError
from asv.sim import Disturbance, MeasurementNoise, PlantConfig
from asv.traffic import drawn_count
from asv.untrusted import check_shape, parse_toml, read_text

#: Stream of the current's direction: ``default_rng((scenario seed, CURRENT_STREAM))``. The
#: direction depends on the scenario only, so the current conditions of one scenario differ in
#: speed alone.
CURRENT_STREAM = 2

#: Yaw-rate noise of the suite's noise condition, rad/s (0.57 deg/s): the same share of the
#: vessel's yaw-rate range (about 0.5 rad/s) as 0.01 m/s of its 0.58 m/s top speed, a little
#: below the noise of a MEMS gyro sampled at 10 Hz.
YAW_RATE_NOISE = 0.01

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")  # also a directory name of the suite's results
#: Most characters of a condition's name (a directory name of the suite's results).
MAX_NAME_CHARS = 64
#: Most ``[[condition]]`` tables in a conditions file: each one reruns the whole benchmark (the
#: robustness suite has 10).
MAX_CONDITIONS = 64
#: The closed range of each field (SI units; ``gust_std`` bounds each of its three entries).
#: Beyond it a condition makes no physical sense for CyberShip II (1.255 m, top speed
#: 0.58 m/s, thrust at most 2 N) or overflows the plant: a current 3.4 times the top speed,
#: gusts ten times the largest thrust, a lag or gust period beyond any episode (a period of
#: 1e308 s overflows the plant's step count), noise larger than the harbour's bays or half a
#: turn. The plant's mass and damping stay within half and twice the model's: the plant's
#: RK4 step diverges to nan at mass x0.2 with damping x5 (the damping's time constant falls
#: under the step), and is stable at every corner of [0.5, 2] x [0.5, 2] with the largest
#: current and gusts, from 3 m/s.
BOUNDS: dict[str, tuple[float, float]] = {
    "current_speed": (0.0, 2.0),  # m/s
    "current_direction_deg": (-360.0, 360.0),  # deg
    "gust_std": (0.0, 20.0),  # N, N, N m
    "gust_period": (0.0, 3600.0),  # s, > 0
    "thrust_time_constant": (0.0, 60.0),  # s
    "mass_scale": (0.5, 2.0),
    "damping_scale": (0.5, 2.0),
    "position_noise": (0.0, 10.0),  # m
    "heading_noise": (0.0, math.pi),  # rad
    "velocity_noise": (0.0, 2.0),  # m/s
    "yaw_rate_noise": (0.0, 2.0),  # rad/s
}


@dataclass(frozen=True)
class Condition:
    """One plant condition (SI units); the defaults are calm water and the nominal vessel.

    Raises
    ------
    asv.errors.ConfigurationError
        A field that is not a finite number, out of range (negative speeds, stds or lag,
        scale factors <= 0, a gust period <= 0) or a name that is empty or holds other
        characters than letters, digits and ``_ . + -``; the message names the field and value.
    """

    name: str
    current_speed: float = 0.0  # m/s, constant current in the world frame
    # deg, direction the current flows to (from the x axis, counter-clockwise); None: drawn
    # uniformly per scenario from default_rng((scenario seed, CURRENT_STREAM)).
    current_direction_deg: float | None = None
    gust_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, N, N m, body-frame gust std
    gust_period: float = 2.0  # s, a new gust force is drawn this often
    thrust_time_constant: float | None = None  # s, first-order thruster lag; None: the vessel's
    mass_scale: float = 1.0  # plant's M (rigid body and added mass) / the controllers'
    damping_scale: float = 1.0  # plant's D(nu) / the controllers'
    position_noise: float = 0.0  # m, std of the measured x and y
    heading_noise: float = 0.0  # rad, std of the measured psi
    velocity_noise: float = 0.0  # m/s, std of the measured u and v
    yaw_rate_noise: float = 0.0  # rad/s, std of the measured r
    # Moving vessels drawn into each scenario (asv.traffic_draw), 0..asv.traffic.MAX_DRAWN_TRAFFIC:
    # not the plant's, but a condition of the harbour the suite runs the controllers in.
    traffic: int = 0

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str) or not _NAME.fullmatch(name) or len(name) > MAX_NAME_CHARS:
            raise ConfigurationError(
                f"Condition.name must be 1-{MAX_NAME_CHARS} letters, digits and _ . + - (not "
                f"starting with a sign), got {reprlib.repr(name)}"
            )
        try:
            gust = tuple(_number(self, "gust_std", g) for g in self.gust_std)
        except TypeError:
            gust = ()
        if len(gust) != 3:
            raise ConfigurationError(
                f"condition {self.name!r}: gust_std must be 3 numbers (N, N, N m), got "
                f"{reprlib.repr(self.gust_std)}"
            )
        object.__setattr__(self, "gust_std", gust)
        drawn_count(self.traffic, f"condition {self.name!r}: traffic")
        for f in dataclasses.fields(self):
            if f.name in ("name", "gust_std", "traffic"):
                continue
            value = getattr(self, f.name)
            if value is None and f.name in ("current_direction_deg", "thrust_time_constant"):
                continue
            object.__setattr__(self, f.name, _number(self, f.name, value))
        positive = ("gust_period", "mass_scale", "damping_scale")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigurationError(
                    f"condition {self.name!r}: {name} must be > 0, got {getattr(self, name)!r}"
                )
        for name in (
            "current_speed",
            "thrust_time_constant",
            "position_noise",
            "heading_noise",
            "velocity_noise",
            "yaw_rate_noise",
        ):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigurationError(
                    f"condition {self.name!r}: {name} must be >= 0, got {value!r}"
                )
        if min(gust) < 0:
            raise ConfigurationError(
                f"condition {self.name!r}: gust_std must be >= 0, got {self.gust_std!r}"
            )
        for name, (lo, hi) in BOUNDS.items():
            values = gust if name == "gust_std" else (getattr(self, name),)
            for value in values:
                if value is not None and not lo <= value <= hi:
                    raise ConfigurationError(
                        f"condition {self.name!r}: {name} must be in [{lo:g}, {hi:g}] "
                        f"(asv.conditions.BOUNDS), got {value!r}"
                    )

    def current(self, seed: int) -> tuple[float, float]:
        """World-frame current [Vx, Vy] (m/s) of the scenario with ``seed``.

        Rounded to 1e-12 m/s, so that a direction of 90 deg is exactly north (and the preset's
        0.05 m/s east, 0.05 m/s south is exactly that).
        """
        if self.current_speed == 0:
            return (0.0, 0.0)
        if self.current_direction_deg is None:
            angle = float(np.random.default_rng((seed, CURRENT_STREAM)).uniform(-math.pi, math.pi))
        else:
            angle = math.radians(self.current_direction_deg)
        speed = self.current_speed
        vx, vy = round(speed * math.cos(angle), 12), round(speed * math.sin(angle), 12)
        return (vx + 0.0, vy + 0.0)  # + 0.0 turns a rounded -0.0 into 0.0

    def plant_config(self, seed: int, dt: float = 0.1, max_time: float = 150.0) -> PlantConfig:
        """The plant of the scenario with ``seed``: gusts, noise and the current's direction
        seeded by it, so every controller meets the same realisation there."""
        return PlantConfig(
            dt=dt,
            max_time=max_time,
            thrust_time_constant=self.thrust_time_constant,
            disturbance=Disturbance(
                current=self.current(seed),
                gust_std=self.gust_std,
                gust_period=self.gust_period,
                seed=seed,
            ),
            mass_scale=self.mass_scale,
            damping_scale=self.damping_scale,
            noise=MeasurementNoise(
                position=self.position_noise,
                heading=self.heading_noise,
                velocity=self.velocity_noise,
                yaw_rate=self.yaw_rate_noise,
                seed=seed,
            ),
        )

    def describe(self) -> str:
        """The fields that differ from calm water, as ``key=value`` text (``calm`` if none)."""
        calm = Condition("calm")
        parts = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name != "name" and value != getattr(calm, f.name):
                parts.append(f"{f.name}={_short(value)}")
        if self.current_speed and self.current_direction_deg is None:
            parts.append("current direction per scenario")
        return ", ".join(parts) or "calm"


def _number(condition: Condition, name: str, value: object) -> float:
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    try:
        number = float(value) if is_number else math.nan
    except OverflowError:  # an integer beyond a float's range
        number = math.inf
    if not math.isfinite(number):
        raise ConfigurationError(
            f"condition {condition.name!r}: {name} must be a finite number, got "
            f"{reprlib.repr(value)}"
        )
    return number


def _short(value: object) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(_short(v) for v in value) + ")"
    return f"{value:g}" if isinstance(value, float) else str(value)


#: Conditions of the ``--disturbance`` presets (:meth:`asv.sim.Disturbance.named`): their plant
#: configs equal the presets' exactly, so the benchmark's rows do not change.
PRESETS: dict[str, Condition] = {
    "calm": Condition("calm"),
    "current": Condition(
        "current", current_speed=math.hypot(0.05, 0.05), current_direction_deg=-45.0
    ),
    "gusts": Condition("gusts", gust_std=(0.3, 0.2, 0.1)),
}

#: The robustness suite: calm; a current of 0.05, 0.10 and 0.15 m/s from a direction drawn per
#: scenario; the gusts preset; thruster lag 0.3 and 0.6 s; the plant's mass and damping both
#: x0.7 and x1.3; two traffic vessels in every scenario (docs/traffic.md); measurement noise
#: (0.02 m, 1 deg, 0.01 m/s, :data:`YAW_RATE_NOISE`).
ROBUSTNESS: tuple[Condition, ...] = (
    Condition("calm"),
    Condition("current-0.05", current_speed=0.05),
    Condition("current-0.10", current_speed=0.10),
    Condition("current-0.15", current_speed=0.15),
    PRESETS["gusts"],
    Condition("lag-0.3", thrust_time_constant=0.3),
    Condition("lag-0.6", thrust_time_constant=0.6),
    Condition("mass-damping-0.7", mass_scale=0.7, damping_scale=0.7),
    Condition("mass-damping-1.3", mass_scale=1.3, damping_scale=1.3),
    Condition(
        "noise",
        position_noise=0.02,
        heading_noise=math.radians(1.0),
        velocity_noise=0.01,
        yaw_rate_noise=YAW_RATE_NOISE,
    ),
    Condition("traffic-2", traffic=2),
)

#: The generalisation suite's conditions, each run on both harbour families (``asvdock bench
#: --suite generalisation``; the families: :data:`benchmarks.settings.SUITE_FAMILIES`): calm,
#: a current of 0.10 m/s, the gusts preset, thruster lag 0.3 s and mass and damping x1.3, the
#: very conditions of :data:`ROBUSTNESS` of those names.
GENERALISATION: tuple[Condition, ...] = tuple(
    next(c for c in ROBUSTNESS if c.name == name)
    for name in ("calm", "current-0.10", "gusts", "lag-0.3", "mass-damping-1.3")
)

#: Named suites of ``asvdock bench --suite``.
SUITES: dict[str, tuple[Condition, ...]] = {
    "robustness": ROBUSTNESS,
    "generalisation": GENERALISATION,
}


def load_conditions(path: str | Path) -> tuple[Condition, ...]:
    """Read conditions from a TOML file: a list of tables ``[[condition]]``, each with a
    ``name`` and any :class:`Condition` fields (SI units, angles in rad except
    ``current_direction_deg``), so a table can combine several effects.

    Example file::

        [[condition]]
        name = "current-0.10+lag-0.3"
        current_speed = 0.10
        thrust_time_constant = 0.3

        [[condition]]
        name = "east-current"
        current_speed = 0.1
        current_direction_deg = 0.0

    The file is untrusted input: read within the bounds of :mod:`asv.untrusted` (size,
    nesting, string length), at most :data:`MAX_CONDITIONS` tables, every value within
    :data:`BOUNDS`.

    Raises
    ------
    asv.errors.ConfigurationError
        One line naming the file: it cannot be read or is not TOML, it has keys other than
        ``condition`` or no condition or too many, a table has an unknown key or a bad value,
        or two tables share a name.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigurationError(f"{path}: cannot read conditions (no such file)")
    return conditions_from_data(parse_toml(read_text(path, "conditions file"), str(path)), path)


def conditions_from_data(data: dict, path: str | Path) -> tuple[Condition, ...]:
    """The conditions of the parsed TOML ``data`` of a conditions file (see
    :func:`load_conditions`); ``path`` names the file in messages.

    Raises
    ------
    asv.errors.ConfigurationError
        One line starting with ``path``.
    """
    check_shape(data, str(path))
    if not isinstance(data, dict):
        raise ConfigurationError(f"{path}: a conditions file is a table of [[condition]] tables")
    extra = sorted(set(data) - {"condition"})
    if extra:
        raise ConfigurationError(
            f"{path}: unknown top-level key(s) {reprlib.repr(extra)}; conditions are "
            "[[condition]] tables"
        )
    tables = data.get("condition")
    if not isinstance(tables, list) or not tables:
        raise ConfigurationError(f"{path}: no [[condition]] table")
    if len(tables) > MAX_CONDITIONS:
        raise ConfigurationError(
            f"{path}: {len(tables)} [[condition]] tables, at most {MAX_CONDITIONS} (MAX_CONDITIONS)"
        )
    known = {f.name for f in dataclasses.fields(Condition)}
    conditions: list[Condition] = []
    for number, table in enumerate(tables, start=1):
        where = f"{path}: condition {number}"
        if not isinstance(table, dict):
            raise ConfigurationError(f"{where} is not a table")
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigurationError(
                f"{where}: unknown key(s) {reprlib.repr(unknown)}; known: {sorted(known)}"
            )
        if "name" not in table:
            raise ConfigurationError(f"{where} has no name")
        values = dict(table)
        if isinstance(values.get("gust_std"), list):
            values["gust_std"] = tuple(values["gust_std"])
        try:
            conditions.append(Condition(**values))
        except ConfigurationError as exc:
            raise ConfigurationError(f"{where}: {exc}") from exc
    check_distinct(conditions, str(path))
    return tuple(conditions)


def check_distinct(conditions: list[Condition] | tuple[Condition, ...], where: str) -> None:
    """Refuse two conditions with one name (their results would share a directory)."""
    seen: set[str] = set()
    for c in conditions:
        if c.name in seen:
            raise ConfigurationError(f"{where}: condition name {c.name!r} appears twice")
        seen.add(c.name)
