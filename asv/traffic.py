"""Harbour traffic: other vessels that move through the basin on seeded, replayable plans.

The motion model (one :class:`TrafficVessel` per vessel; :class:`TrafficState` steps them):

* A vessel follows a polyline ``path`` (waypoints, m) at a constant ``speed`` (m/s), bow
  along the path; round each inner waypoint its heading turns linearly over
  :data:`BLEND_M` of arc length either side, so the hull swings through a corner instead of
  jumping.
* Each vessel keeps **its own clock**. It waits at ``path[0]`` until its clock reaches
  ``start_s``, moves, and, when ``pause_at_m`` is set, stops there for ``pause_s`` (a vessel
  that stops for a while). Its progress along the path is a pure function of its clock
  (:meth:`TrafficVessel.progress_at`), so with nothing in its way a vessel's pose at time
  ``t`` is :meth:`TrafficVessel.pose_at_time` exactly: hand-computable.
* A vessel that ``yields`` (all drawn ones do) holds, its clock stopped, while another hull
  (the docking vessel's or another vessel's) lies in the corridor :data:`LOOKAHEAD_M` ahead of
  its bow: a cautious skipper does not ram a vessel stopped in its way. A held vessel resumes
  where it was, so the motion stays deterministic: the same scenario and the same docking
  trajectory give the same traffic, step for step.
* A yielding vessel that ``leave``-s a bay waits in it (before its second waypoint, the
  mouth) while another hull is within :data:`LEAVE_CLEAR_M` of the mouth: a vessel leaving a
  bay waits for the traffic in the waterway.
* A yielding vessel held for :data:`GIVE_UP_S` in a row gives up and leaves the harbour
  (it is gone from then on): a vessel that waits for another that waits for it, or that never
  moves out of its way, would otherwise hold both for ever.
* At the end of its path a vessel that ``vanish``-es has left the harbour (it is gone from
  collision checks and observations); one that does not stays there (it has moored).

Kinds (:data:`TRAFFIC_KINDS`), as :mod:`asv.traffic_draw` draws them: ``transit`` (along the
waterway on its own starboard side, out at the far end), ``leave`` (out of a bay, into the
waterway, away) and ``enter`` (in from the end of the basin, into a bay). The kind is a label
for figures and metrics; the motion is the path's.

Controllers never see the plans: the simulator gives them :class:`TrafficObservation` (the
poses and hull sizes of the vessels present now, no velocity, no future) at every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from asv.errors import ConfigurationError
from asv.hull import Pose, hull_polygon
from asv.untrusted import bounded_number

TRAFFIC_KINDS = ("transit", "leave", "enter")
#: Most traffic vessels in one scenario (``--traffic``, a harbour file's ``[[traffic]]``).
MAX_TRAFFIC = 8
#: Most vessels drawn into a scenario by a count (``--traffic N``, a condition's or the
#: env's ``traffic``, a dataset's): :func:`drawn_count`.
MAX_DRAWN_TRAFFIC = 3
#: Most waypoints of one vessel's path.
MAX_WAYPOINTS = 32
#: m, the heading blends over this arc length on each side of an inner waypoint (at most half
#: of each adjacent segment).
BLEND_M = 0.6
#: m, the corridor ahead of a yielding vessel's bow in which another hull makes it hold.
LOOKAHEAD_M = 1.0
#: m, a vessel leaving a bay waits while another hull is this near its bay's mouth.
LEAVE_CLEAR_M = 3.0
#: s, a yielding vessel held this long in a row gives up and leaves the harbour (no deadlock
#: with a vessel that does not move out of its way, or waits for it in turn).
GIVE_UP_S = 30.0
#: m/s, the fastest a traffic vessel may be given (a file's value above it is refused).
MAX_SPEED = 1.0
#: s, the latest start and the longest pause a file may give.
MAX_WAIT_S = 3600.0
#: m, the largest hull dimension and coordinate a file may give.
MAX_SIZE_M = 20.0
MAX_COORD_M = 1000.0


@dataclass(frozen=True)
class TrafficVessel:
    """One moving vessel's plan (see the module docstring); SI units.

    Attributes
    ----------
    kind : str
        One of :data:`TRAFFIC_KINDS`.
    path : tuple of (x, y)
        Waypoints, m, at least two and at most :data:`MAX_WAYPOINTS`; no zero-length segment.
    speed : float
        m/s along the path, in (0, :data:`MAX_SPEED`].
    length, beam : float
        Hull, m (:func:`asv.hull.hull_polygon`).
    start_s : float
        Own-clock time it sets off, s.
    pause_at_m, pause_s : float or None, float
        Arc length (m) where it stops, and for how long (s); None: no stop.
    vanish : bool
        Gone at the end of its path (it left the harbour); else it stays there.
    yields : bool
        Holds while a hull lies in the corridor ahead of its bow.
    """

    kind: str
    path: tuple[tuple[float, float], ...]
    speed: float
    length: float = 2.0
    beam: float = 0.8
    start_s: float = 0.0
    pause_at_m: float | None = None
    pause_s: float = 0.0
    vanish: bool = True
    yields: bool = True
    _s: np.ndarray = field(init=False, repr=False, compare=False)
    _headings: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in TRAFFIC_KINDS:
            raise ConfigurationError(
                f"traffic kind must be one of {', '.join(TRAFFIC_KINDS)}, got {self.kind!r}"
            )
        path = tuple((float(x), float(y)) for x, y in self.path)
        if not 2 <= len(path) <= MAX_WAYPOINTS:
            raise ConfigurationError(
                f"a traffic path needs 2..{MAX_WAYPOINTS} waypoints, got {len(path)}"
            )
        xy = np.array(path)
        if not np.all(np.isfinite(xy)) or np.abs(xy).max() > MAX_COORD_M:
            raise ConfigurationError(f"traffic waypoints must be finite and within {MAX_COORD_M} m")
        steps = np.diff(xy, axis=0)
        seg = np.hypot(steps[:, 0], steps[:, 1])
        if seg.min() < 1e-6:
            raise ConfigurationError("a traffic path has two equal waypoints in a row")
        _check("speed", self.speed, 0.0, MAX_SPEED, open_low=True)
        _check("length", self.length, 0.0, MAX_SIZE_M, open_low=True)
        _check("beam", self.beam, 0.0, MAX_SIZE_M, open_low=True)
        _check("start_s", self.start_s, 0.0, MAX_WAIT_S)
        _check("pause_s", self.pause_s, 0.0, MAX_WAIT_S)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        if self.pause_at_m is not None:
            _check("pause_at_m", self.pause_at_m, 0.0, float(s[-1]))
        for name in ("vanish", "yields"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigurationError(f"traffic {name} must be true or false")
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "_s", s)
        object.__setattr__(self, "_headings", np.arctan2(steps[:, 1], steps[:, 0]))

    @property
    def path_length(self) -> float:
        """Arc length of the path, m."""
        return float(self._s[-1])

    @property
    def mouth_m(self) -> float:
        """Arc length (m) of the second waypoint: for a ``leave`` vessel, its bay's mouth."""
        return float(self._s[1])

    def progress_at(self, clock: float) -> float:
        """Arc length (m) covered when the vessel's own clock reads ``clock`` (s)."""
        moving = max(0.0, clock - self.start_s)
        if self.pause_at_m is not None:
            reach = self.pause_at_m / self.speed
            if moving > reach:
                moving = max(reach, moving - self.pause_s)
        return min(self.speed * moving, self.path_length)

    def moving_at(self, clock: float) -> bool:
        """Whether the vessel is under way at own-clock time ``clock`` (not waiting, paused or
        at its path's end)."""
        if clock < self.start_s:
            return False
        s = self.progress_at(clock)
        if s >= self.path_length:
            return False
        if self.pause_at_m is not None:
            reach = self.start_s + self.pause_at_m / self.speed
            if reach <= clock < reach + self.pause_s:
                return False
        return True

    def present_at(self, clock: float) -> bool:
        """Whether the vessel is in the harbour (not yet gone through the end of its path)."""
        return not (self.vanish and self.progress_at(clock) >= self.path_length)

    def pose(self, s: float) -> Pose:
        """(x, y, psi) at arc length ``s`` (m, clipped to the path)."""
        s = min(max(float(s), 0.0), self.path_length)
        i = int(np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._headings) - 1))
        frac = (s - self._s[i]) / (self._s[i + 1] - self._s[i])
        (x0, y0), (x1, y1) = self.path[i], self.path[i + 1]
        return (x0 + frac * (x1 - x0), y0 + frac * (y1 - y0), self._heading(s, i))

    def _heading(self, s: float, i: int) -> float:
        """Heading at ``s`` on segment ``i``, blended round the inner waypoints."""
        h, sv = self._headings, self._s
        for j in (i, i + 1):  # the waypoints at the start and end of segment i
            if not 1 <= j <= len(h) - 1:
                continue
            b = min(BLEND_M, 0.5 * (sv[j] - sv[j - 1]), 0.5 * (sv[j + 1] - sv[j]))
            if abs(s - sv[j]) < b:
                turn = math.remainder(h[j] - h[j - 1], 2 * math.pi)
                return float(
                    math.remainder(h[j - 1] + turn * (s - sv[j] + b) / (2 * b), 2 * math.pi)
                )
        return float(h[i])

    def pose_at_time(self, clock: float) -> Pose:
        """Pose at own-clock time ``clock`` (s): the pose of :meth:`progress_at`."""
        return self.pose(self.progress_at(clock))

    def hull(self, pose: Pose) -> Polygon:
        """The hull's outline at ``pose``."""
        return hull_polygon(self.length, self.beam, pose)

    def corridor(self, pose: Pose) -> Polygon:
        """The corridor ahead of the bow at ``pose`` in which another hull makes it hold."""
        x, y, psi = pose
        c, s = math.cos(psi), math.sin(psi)
        a, b, half = 0.5 * self.length, 0.5 * self.length + LOOKAHEAD_M, 0.5 * self.beam + 0.1
        body = ((a, -half), (b, -half), (b, half), (a, half))
        return Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])


def drawn_count(value: object, where: str = "traffic") -> int:
    """``value`` as a count of vessels to draw: an integer in 0..:data:`MAX_DRAWN_TRAFFIC`.

    Raises
    ------
    ConfigurationError
        Anything else, named by ``where``.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigurationError(f"{where} must be an integer, got {value!r:.60}")
    if not 0 <= value <= MAX_DRAWN_TRAFFIC:
        raise ConfigurationError(
            f"{where} must be an integer in 0..{MAX_DRAWN_TRAFFIC}, got {value}"
        )
    return value


def _check(name: str, value, low: float, high: float, open_low: bool = False) -> None:
    ok = bounded_number(value, max(abs(low), abs(high)))  # a huge integer too: no overflow
    if not ok or value > high or value < low or (open_low and value <= low):
        rule = f"{'>' if open_low else '>='} {low:g} and <= {high:g}"
        raise ConfigurationError(f"traffic {name} must be a number {rule}, got {value!r:.60}")


@dataclass(frozen=True)
class TrafficObservation:
    """What a controller is told about traffic at one step: the vessels present now.

    Attributes
    ----------
    t : float
        Time, s.
    ids : (K,) int array
        Index of each present vessel in the scenario's traffic (stable over the episode).
    poses : (K, 3) array
        x, y (m), psi (rad) of each.
    sizes : (K, 2) array
        Hull length and beam, m.
    """

    t: float
    ids: np.ndarray
    poses: np.ndarray
    sizes: np.ndarray


class TrafficState:
    """The traffic of one episode as it moves: each vessel's own clock (module docstring).

    Parameters
    ----------
    vessels : sequence of TrafficVessel
    """

    def __init__(self, vessels: Sequence[TrafficVessel]) -> None:
        self.vessels = tuple(vessels)
        self.clocks = np.zeros(len(self.vessels))
        self.held = np.zeros(len(self.vessels))  # s held in a row
        self.gave_up = np.zeros(len(self.vessels), dtype=bool)
        self.t = 0.0
        # This step's poses and hulls: the plant, its collision check, the record and the
        # observation all ask for them between two steps.
        self._now: tuple[np.ndarray, dict[int, Polygon]] | None = None

    def __len__(self) -> int:
        return len(self.vessels)

    def present(self) -> list[int]:
        """Indices of the vessels in the harbour now."""
        return [
            i
            for i, v in enumerate(self.vessels)
            if v.present_at(self.clocks[i]) and not self.gave_up[i]
        ]

    def _poses_and_hulls(self) -> tuple[np.ndarray, dict[int, Polygon]]:
        if self._now is None:
            poses, hulls = np.full((len(self.vessels), 3), np.nan), {}
            for i in self.present():
                poses[i] = self.vessels[i].pose_at_time(self.clocks[i])
                hulls[i] = self.vessels[i].hull(tuple(poses[i]))
            self._now = (poses, hulls)
        return self._now

    def poses(self) -> np.ndarray:
        """(M, 3) pose of every vessel now, NaN rows for those gone."""
        return self._poses_and_hulls()[0].copy()

    def hulls(self) -> dict[int, Polygon]:
        """Hull outlines of the present vessels, by index."""
        return dict(self._poses_and_hulls()[1])

    def observe(self) -> TrafficObservation:
        """The observation of this step (no velocity, no plan)."""
        ids = np.array(self.present(), dtype=int)
        poses = self.poses()[ids] if len(ids) else np.zeros((0, 3))
        sizes = np.array([[self.vessels[i].length, self.vessels[i].beam] for i in ids]).reshape(
            -1, 2
        )
        return TrafficObservation(t=self.t, ids=ids, poses=poses, sizes=sizes)

    def step(self, dt: float, ego: Polygon | None = None) -> None:
        """Advance by ``dt`` (s): every clock runs, except a yielding vessel's that is under
        way with a hull (``ego``, or another present vessel's) in its corridor."""
        hulls = self.hulls()
        others = list(hulls.values()) + ([ego] if ego is not None else [])
        for i in hulls:
            v, clock = self.vessels[i], self.clocks[i]
            if v.yields and self._holds(v, clock, hulls[i], others):
                self.held[i] += dt
                self.gave_up[i] = self.held[i] >= GIVE_UP_S - 1e-9
                continue
            self.held[i] = 0.0
            self.clocks[i] = clock + dt
        self.t += dt
        self._now = None

    @staticmethod
    def _holds(v: TrafficVessel, clock: float, own: Polygon, others: list[Polygon]) -> bool:
        """A yielding vessel holds: under way with a hull in its corridor, or, leaving a bay
        (before its second waypoint, the mouth), while a hull is within
        :data:`LEAVE_CLEAR_M` of the mouth (it waits for the traffic in the waterway)."""
        if v.kind == "leave" and v.progress_at(clock) < v.mouth_m and clock + 1e-9 >= v.start_s:
            mouth = shapely.Point(v.path[1])
            if any(h is not own and h.distance(mouth) < LEAVE_CLEAR_M for h in others):
                return True
        if not v.moving_at(clock):
            return False
        corridor = v.corridor(v.pose_at_time(clock))
        return any(h is not own and shapely.intersects(corridor, h) for h in others)


# ------------------------------------------------------------------------- files and dicts
_KEYS = {
    "kind", "path", "speed", "length", "beam", "start_s", "pause_at_m", "pause_s", "vanish",
    "yields",
}  # fmt: skip


def vessel_to_dict(vessel: TrafficVessel) -> dict:
    """A JSON/TOML-ready description of ``vessel`` (floats round-trip exactly)."""
    out = {
        "kind": vessel.kind,
        "path": [list(p) for p in vessel.path],
        "speed": vessel.speed,
        "length": vessel.length,
        "beam": vessel.beam,
        "start_s": vessel.start_s,
        "pause_s": vessel.pause_s,
        "vanish": vessel.vanish,
        "yields": vessel.yields,
    }
    if vessel.pause_at_m is not None:
        out["pause_at_m"] = vessel.pause_at_m
    return out


def vessel_from_dict(data: object, where: str = "traffic") -> TrafficVessel:
    """Inverse of :func:`vessel_to_dict`, for untrusted input: every key known, every value
    typed and bounded before anything is built.

    Raises
    ------
    ConfigurationError
        With ``where`` in the message.
    """
    if not isinstance(data, dict):
        raise ConfigurationError(f"{where} must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ConfigurationError(f"{where}: unknown key(s) {unknown}; known: {sorted(_KEYS)}")
    path = data.get("path")
    if not isinstance(path, list) or not 2 <= len(path) <= MAX_WAYPOINTS:
        raise ConfigurationError(f"{where}.path must be a list of 2..{MAX_WAYPOINTS} [x, y] pairs")
    for p in path:
        pair = isinstance(p, list | tuple) and len(p) == 2
        if not (pair and all(bounded_number(c, MAX_COORD_M) for c in p)):
            raise ConfigurationError(f"{where}.path must hold [x, y] number pairs, got {p!r:.60}")
    kwargs = {k: v for k, v in data.items() if k != "path"}
    for key in ("kind", "speed"):
        if key not in kwargs:
            raise ConfigurationError(f"{where} lacks {key!r}")
    try:
        return TrafficVessel(path=tuple((float(x), float(y)) for x, y in path), **kwargs)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{where}: {exc}") from None


def traffic_from_list(items: object, where: str = "traffic") -> tuple[TrafficVessel, ...]:
    """Vessels from a list of tables (a harbour file's ``[[traffic]]``, a scenario dict's)."""
    if not isinstance(items, list):
        raise ConfigurationError(f"{where} must be a list of tables")
    if len(items) > MAX_TRAFFIC:
        raise ConfigurationError(f"{where}: at most {MAX_TRAFFIC} vessels, got {len(items)}")
    return tuple(vessel_from_dict(item, f"{where}[{k}]") for k, item in enumerate(items))
