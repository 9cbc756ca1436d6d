"""Demonstrations from a vessel's logs: rosbag2 odometry and commanded wrench, resampled.

One bag becomes one demonstration of the dataset schema (:mod:`asv.dataset`), in a harbour the
user describes as a TOML file (:mod:`asv.harbour_file`, its ``occupied`` bays fixed: the
moment of the log) and a goal bay (given, or ``auto``: the free bay the vessel docks in first).

The steps, each with its own report (:class:`Problem`), in this order:

1. **Read** the two topics (:func:`asv.logs.rosbag_io.read_log`): a wrong message type, a
   missing topic, an unreadable or oversized bag is always refused.
2. **Stamps**: ``header.stamp`` of ``Odometry`` and ``WrenchStamped`` (``stamps="header"``,
   the default) or the bag's receive time (``"log"``; a plain ``Wrench`` has only that). A
   stamp not later than an earlier one of its topic is a ``backwards`` problem; cut: the
   message is dropped.
3. **Frames** (:mod:`asv.logs.frames`): poses into the harbour frame, twist and wrench into the
   project's body axes.
4. **Outliers** of the odometry: a non-finite value or a quaternion far from unit length; a
   twist faster than ``max_speed_mps`` or ``max_yaw_rate``; a spike (a position farther than
   ``spike_m``, or a heading more than ``spike_rad``, from the median of its two neighbours on
   each side); a jump between two samples (more than ``max_speed * dt + spike_m``, or
   ``max_yaw_rate * dt + spike_rad``). A non-finite wrench is an outlier too. Cut: the
   sample is dropped (a jump breaks the log there, as a gap does).
5. **Outside the harbour**: an odometry position outside the basin's bounds (walls included).
   Cut: dropped, which breaks the log where it is more than ``max_gap_s`` long.
6. **Gaps**: two consecutive messages of a topic more than ``max_gap_s`` apart. Cut: the log is
   broken there.
7. **Resampling** onto the control period ``dt`` from the first time both topics are there,
   in the phase of the commands (the median of their stamps modulo ``dt``): the
   state at ``t_k`` linearly interpolated between the odometry samples around it (heading
   along the shorter way round), the force over step k the command in effect at the middle of
   the step (the latest wrench stamped at or before ``t_k + dt / 2``, held at most
   ``max_gap_s``): a zero-order hold sampled where a jitter of up to ``dt / 2`` cannot move
   it to another message. Where the log is broken (cuts) it falls into stretches; the **last**
   one is kept (it holds the docking), and the seconds cut before it are reported.
8. **Docking**: the demonstration ends at the first control step at which the harbour's docked
   predicate holds (:meth:`asv.harbour.Scenario.is_docked`, ``tolerance``); the rest of the
   log (the vessel lying in its bay) is dropped. A log that never docks in the goal bay is
   the ``no_dock`` problem; cut: the bag is left out of the dataset, and said so.

``on_problem="refuse"`` (the default) turns the first problem into one
:class:`~asv.errors.DatasetError` line; ``"cut"`` applies the cuts above and lists every one
in the bag's report (the manifest's ``import`` section, and the command's output): nothing is
kept silently.

What a log cannot tell: the applied force. ``tau`` is the commanded wrench saturated to the
vessel's limits (the plant's saturation, no thruster lag); ``tau_cmd`` is the command itself.
``path`` (the expert's plan) is empty, and no force noise or replans are recorded.

Resampling tolerance. With stamps that jitter by up to ``j`` s, the imported state at ``t_k``
differs from the logged trajectory at ``t_k`` by the motion over ``j`` (under 1 cm at the
vessel's 0.5 m/s and 20 ms) plus the linear interpolation's error over a sample interval
(``a h^2 / 8``: under 1 mm at 0.2 m/s^2 and 0.1 s, a dropped sample doubling ``h``); the force
is the logged command of the step, or its neighbour's where that message was dropped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv.errors import ConfigurationError, DatasetError
from asv.families import HarbourSpec
from asv.harbour import (
    DockingTolerance,
    Obstacle,
    Scenario,
    harbour_bays,
    hull_polygon,
    static_structure,
)
from asv.logs.frames import LogFrame, quaternion_yaw
from asv.logs.rosbag_io import WRENCH, LogLimits, RawLog, read_log
from asv.vessel import CYBERSHIP_II, VesselParams, vessel_model, wrap_angle

#: The problems a log can have, each refused or cut (see the module docstring).
PROBLEMS = ("backwards", "outlier", "outside", "gap", "no_dock")
POLICIES = ("refuse", "cut")
STAMPS = ("header", "log")
#: Most bags of one import (a dataset split holds at most 100 000 demonstrations).
MAX_BAGS = 10_000
_QUAT_NORM = (0.5, 1.5)  # a quaternion's length outside this is no orientation


@dataclass(frozen=True)
class ImportConfig:
    """How logs become demonstrations (see the module docstring for each step)."""

    odometry_topic: str = "/odom"
    wrench_topic: str = "/cmd_wrench"
    frame: LogFrame = field(default_factory=LogFrame)
    stamps: str = "header"  # header | log
    dt: float = 0.1  # s, the control period of the demonstrations (the plant's)
    max_gap_s: float = 1.0  # s, longest silence of a topic that is still interpolated over
    max_speed_mps: float = 2.0  # m/s, faster is an outlier (CyberShip II: 0.58 m/s top speed)
    max_yaw_rate: float = 1.5  # rad/s
    spike_m: float = 0.5  # m, a position this far from its neighbours' median is an outlier
    spike_rad: float = 0.5  # rad, the same for the heading
    on_problem: str = "refuse"  # refuse | cut
    goal_bay: int | None = None  # None: the free bay the vessel docks in first
    tolerance: DockingTolerance = field(default_factory=DockingTolerance)
    vessel: VesselParams = CYBERSHIP_II
    limits: LogLimits = field(default_factory=LogLimits)

    def __post_init__(self) -> None:
        if self.on_problem not in POLICIES:
            raise ConfigurationError(f"on_problem {self.on_problem!r}; known: {POLICIES}")
        if self.stamps not in STAMPS:
            raise ConfigurationError(f"stamps {self.stamps!r}; known: {STAMPS}")
        for name in ("dt", "max_gap_s", "max_speed_mps", "max_yaw_rate", "spike_m", "spike_rad"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigurationError(f"ImportConfig.{name} must be > 0, got {value!r}")
        if self.max_gap_s < self.dt:
            raise ConfigurationError(
                f"max_gap_s ({self.max_gap_s} s) must be at least the control period dt "
                f"({self.dt} s)"
            )
        for topic in (self.odometry_topic, self.wrench_topic):
            if not topic.startswith("/") or len(topic) > 256:
                raise ConfigurationError(f"topic {topic[:60]!r} must start with / (256 chars)")


@dataclass(frozen=True)
class Problem:
    """One problem found in a log, and what was done about it."""

    kind: str  # one of PROBLEMS
    topic: str  # the topic, or "" for the whole log
    t_s: float  # s after the log's first stamp, where it (first) happens
    count: int  # messages (or seconds, for "gap", rounded) concerned
    detail: str  # what it is, in words

    def line(self) -> str:
        where = f"{self.topic} " if self.topic else ""
        when = "" if self.kind == "no_dock" else f" at t={self.t_s:.2f} s"
        return f"{where}{self.detail}{when}"


@dataclass(frozen=True)
class BagReport:
    """What importing one bag found and did."""

    path: str
    problems: tuple[Problem, ...]
    messages: dict[str, int]  # per topic, as read
    kept_s: tuple[float, float] | None  # start and end (s after the first stamp) kept
    cut_s: float  # s of log before the kept stretch (from the log's first stamp)
    goal_bay: int | None
    steps: int  # control steps of the demonstration (0 when left out)
    contacts: int  # states whose footprint touches an obstacle (kept; reported)
    outcome: str  # "docked" or "left out"
    frame_ids: tuple[str, ...] = ()
    start_ns: int = 0  # the log's time (its stamps, ns) of the demonstration's t = 0

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["problems"] = [dataclasses.asdict(p) for p in self.problems]
        return data


@dataclass(frozen=True)
class ImportedLog:
    """One bag's demonstration (None when left out) with its report."""

    demonstration: object | None  # asv.dataset.Demonstration
    report: BagReport
    start_ns: int  # the time of the demonstration's t = 0, in the log's nanoseconds


# ------------------------------------------------------------------------------ harbour
def check_harbour(harbour: HarbourSpec, config: ImportConfig) -> None:
    """Refuse, before any log is read, a harbour without fixed occupancy or a bad goal bay."""
    if harbour.occupied is None:
        raise ConfigurationError(
            f"harbour {harbour.name!r}: give its occupied bays (occupied = [...] in the file, "
            "[] for none): a log is one moment of the harbour"
        )
    n = harbour.config.n_bays
    if config.goal_bay is not None:
        if not 0 <= config.goal_bay < n:
            raise ConfigurationError(
                f"--goal-bay {config.goal_bay}: the harbour has bays 0-{n - 1}"
            )
        if config.goal_bay in harbour.occupied:
            raise ConfigurationError(
                f"--goal-bay {config.goal_bay} is occupied in the harbour file "
                f"(occupied = {list(harbour.occupied)})"
            )
    vessel = config.vessel
    if vessel.length >= harbour.config.bay_depth or vessel.beam >= harbour.config.bay_width:
        raise ConfigurationError(
            f"the vessel ({vessel.length} m x {vessel.beam} m) does not fit the harbour's bays"
        )


def scenario_in(
    harbour: HarbourSpec, goal_bay: int, eta0, nu0, seed: int, vessel: VesselParams
) -> Scenario:
    """The scenario of a log: the harbour with its moored vessels, the goal bay, the log's
    first state as the spawn."""
    config = harbour.config
    bays = harbour_bays(config)
    moored = tuple(
        Obstacle("moored", hull_polygon(config.moored_length, config.moored_beam, bays[i].target))
        for i in harbour.occupied
    )
    goal = bays[goal_bay]
    return Scenario(
        seed=int(seed),
        config=config,
        occupied=tuple(harbour.occupied),
        goal_bay=goal.index,
        spawn=tuple(float(v) for v in eta0),
        obstacles=static_structure(config) + moored + harbour.clutter,
        goal_polygon=goal.polygon,
        target=goal.target,
        vessel_length=vessel.length,
        vessel_beam=vessel.beam,
        spawn_velocity=tuple(float(v) for v in nu0),
        family=harbour.name,
    )


# ------------------------------------------------------------------------------ one bag
class _Log:
    """The problems of one bag, raised at once or collected, as the policy says."""

    def __init__(self, path: Path, config: ImportConfig) -> None:
        self.path, self.config = path, config
        self.problems: list[Problem] = []

    def problem(self, kind: str, topic: str, t_s: float, count: int, detail: str) -> None:
        found = Problem(kind, topic, float(t_s), int(count), detail)
        if self.config.on_problem == "refuse":
            raise DatasetError(
                f"{self.path}: {found.line()}; give --on-problem cut to "
                f"{'leave such logs out' if kind == 'no_dock' else 'cut it'} (docs/logs.md)"
            )
        self.problems.append(found)


def import_log(
    path: str | Path, harbour: HarbourSpec, config: ImportConfig, seed: int = 0
) -> ImportedLog:
    """One bag as a demonstration in ``harbour`` (see the module docstring).

    Parameters
    ----------
    path : path
        A rosbag2 directory, ``.mcap`` or ``.db3`` file.
    harbour : HarbourSpec
        The harbour, with fixed ``occupied`` bays (:func:`check_harbour`).
    config : ImportConfig
    seed : int
        Recorded as the scenario's seed (the bag's position in its import).

    Raises
    ------
    DatasetError
        One line: the bag cannot be read, or (``on_problem="refuse"``) its first problem.
    """
    check_harbour(harbour, config)
    path = Path(path)
    raw = read_log(path, config.odometry_topic, config.wrench_topic, config.limits)
    log = _Log(path, config)
    if len(raw.odometry) < 2 or len(raw.wrench) < 1:
        raise DatasetError(
            f"{path}: {len(raw.odometry)} odometry and {len(raw.wrench)} wrench messages; a "
            "demonstration needs at least 2 and 1"
        )
    zero = _zero_ns(raw, config)
    t_o, odo = _monotonic(log, raw.odometry, _stamps(raw.odometry, config), zero)
    t_w, wre = _monotonic(log, raw.wrench, _stamps(raw.wrench, config), zero)
    t_o, state, breaks_o = _odometry(log, raw.odometry.topic, t_o, odo, harbour)
    t_w, force = _wrench(log, raw.wrench.topic, t_w, wre)
    breaks_o |= _gaps(log, raw.odometry.topic, t_o)
    breaks_w = _gaps(log, raw.wrench.topic, t_w)
    if len(t_o) < 2 or len(t_w) < 1:
        return _left_out(log, raw, zero, "too few messages are left after the cuts")
    grid_t, states, forces, valid = _resample(t_o, state, breaks_o, t_w, force, breaks_w, config)
    run = _last_run(valid)
    if run is None:
        return _left_out(log, raw, zero, "no stretch of two control steps is left")
    first, last = run
    states, forces = states[first : last + 1], forces[first:last]
    goal, k_dock = _docking(harbour, config, states)
    if goal is None or k_dock is None:
        log.problem(
            "no_dock", "", grid_t[last], 1,
            _no_dock_detail(harbour, config, states, goal),
        )  # fmt: skip
        return _left_out(log, raw, zero, "it never docks", kept=(grid_t[first], grid_t[last]))
    states, forces = states[: k_dock + 1], forces[:k_dock]
    demo = _demonstration(harbour, config, goal, states, forces, seed)
    contacts = sum(demo.scenario.in_collision(s) for s in states[:, :3])
    start_ns = zero + int(round(grid_t[first] * 1e9))
    report = BagReport(
        path=str(path),
        problems=tuple(log.problems),
        messages={raw.odometry.topic: len(raw.odometry), raw.wrench.topic: len(raw.wrench)},
        kept_s=(float(grid_t[first]), float(grid_t[first + k_dock])),
        cut_s=float(grid_t[first]),
        goal_bay=goal,
        steps=len(forces),
        contacts=int(contacts),
        outcome="docked",
        frame_ids=raw.odometry.frame_ids + raw.wrench.frame_ids,
        start_ns=start_ns,
    )
    return ImportedLog(demo, report, start_ns)


def _left_out(log: _Log, raw: RawLog, zero: int, why: str, kept=None) -> ImportedLog:
    if not any(p.kind == "no_dock" for p in log.problems):
        log.problem("no_dock", "", 0.0, 1, f"no demonstration is left: {why}")
    report = BagReport(
        path=str(log.path),
        problems=tuple(log.problems),
        messages={raw.odometry.topic: len(raw.odometry), raw.wrench.topic: len(raw.wrench)},
        kept_s=None if kept is None else (float(kept[0]), float(kept[1])),
        cut_s=0.0,
        goal_bay=None,
        steps=0,
        contacts=0,
        outcome="left out",
        frame_ids=raw.odometry.frame_ids + raw.wrench.frame_ids,
    )
    return ImportedLog(None, report, zero)


def _stamps(series, config: ImportConfig) -> np.ndarray:
    if config.stamps == "log" or series.msgtype == WRENCH:
        return series.log_ns
    return series.header_ns


def _zero_ns(raw: RawLog, config: ImportConfig) -> int:
    """The log's time origin: its earliest stamp of either topic (integer ns)."""
    return int(min(_stamps(raw.odometry, config).min(), _stamps(raw.wrench, config).min()))


def _monotonic(log: _Log, series, stamps: np.ndarray, zero: int):
    """Seconds after ``zero`` and values of the messages whose stamps increase."""
    t = (stamps - np.int64(zero)).astype(np.float64) * 1e-9
    earlier_max = np.maximum.accumulate(t)
    bad = np.zeros(len(t), dtype=bool)
    bad[1:] = t[1:] <= earlier_max[:-1]
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        hint = " (all header stamps equal: try --stamps log)" if np.ptp(stamps) == 0 else ""
        log.problem(
            "backwards", series.topic, t[first], int(bad.sum()),
            f"{int(bad.sum())} stamps not later than an earlier one{hint}",
        )  # fmt: skip
    return t[~bad], series.values[~bad]


def _odometry(log: _Log, topic: str, t: np.ndarray, values: np.ndarray, harbour: HarbourSpec):
    """Outlier and harbour checks of the odometry; times, states (n, 6) in the project's
    frames and the breaks (n,) (True: the log is broken between sample i and i + 1)."""
    cfg = log.config
    quat = values[:, 2:6]
    norm = np.linalg.norm(quat, axis=1)
    speed = np.hypot(values[:, 6], values[:, 7])
    invalid = ~np.isfinite(values).all(axis=1) | ~((norm > _QUAT_NORM[0]) & (norm < _QUAT_NORM[1]))
    fast = ~invalid & ((speed > cfg.max_speed_mps) | (np.abs(values[:, 8]) > cfg.max_yaw_rate))
    _outliers(log, topic, t, invalid, "non-finite values or no orientation")
    _outliers(log, topic, t, fast, f"a twist beyond {cfg.max_speed_mps:g} m/s or "
              f"{cfg.max_yaw_rate:g} rad/s")  # fmt: skip
    keep = ~(invalid | fast)
    t, values = t[keep], values[keep]
    eta = cfg.frame.pose_to_world(values[:, 0], values[:, 1], quaternion_yaw(values[:, 2:6]))
    nu = cfg.frame.body_to_project(values[:, 6:9])
    spikes = _spikes(eta, cfg)
    _outliers(log, topic, t, spikes, f"a position {cfg.spike_m:g} m or heading {cfg.spike_rad:g} "
              "rad off its neighbours")  # fmt: skip
    t, eta, nu = t[~spikes], eta[~spikes], nu[~spikes]
    x0, y0, x1, y1 = harbour.config.bounds
    outside = ~((eta[:, 0] >= x0) & (eta[:, 0] <= x1) & (eta[:, 1] >= y0) & (eta[:, 1] <= y1))
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        log.problem(
            "outside", topic, t[k], int(outside.sum()),
            f"{int(outside.sum())} poses outside the harbour's bounds "
            f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m (first at {eta[k, 0]:.1f}, {eta[k, 1]:.1f}; "
            "check the harbour file and --origin)",
        )  # fmt: skip
    t, eta, nu = t[~outside], eta[~outside], nu[~outside]
    breaks = np.zeros(len(t), dtype=bool)
    if len(t) > 1:
        h = np.diff(t)
        step = np.hypot(*np.diff(eta[:, :2], axis=0).T)
        turn = np.abs(wrap_angle(np.diff(eta[:, 2])))
        jumps = (step > cfg.max_speed_mps * h + cfg.spike_m) | (
            turn > cfg.max_yaw_rate * h + cfg.spike_rad
        )
        if jumps.any():
            k = int(np.flatnonzero(jumps)[0])
            log.problem(
                "outlier", topic, t[k], int(jumps.sum()),
                f"{int(jumps.sum())} jumps of the pose ({step[k]:.2f} m, {turn[k]:.2f} rad in "
                f"{h[k]:.3f} s)",
            )  # fmt: skip
            breaks[:-1] |= jumps
    return t, np.column_stack([eta, nu]), breaks


def _outliers(log: _Log, topic: str, t: np.ndarray, mask: np.ndarray, what: str) -> None:
    if mask.any():
        k = int(np.flatnonzero(mask)[0])
        count = int(mask.sum())
        log.problem("outlier", topic, t[k], count, f"{count} samples with {what}")


def _spikes(eta: np.ndarray, cfg: ImportConfig) -> np.ndarray:
    """Samples farther than the spike thresholds from the median of their neighbours (two on
    each side, fewer at the ends; a log of fewer than 3 samples has none)."""
    n = len(eta)
    if n < 3:
        return np.zeros(n, dtype=bool)
    idx = np.arange(n)[:, None] + np.array([-2, -1, 1, 2])[None, :]
    inside = (idx >= 0) & (idx < n)
    idx = np.clip(idx, 0, n - 1)
    # Offsets of the neighbours from each sample: their median is robust to one bad neighbour.
    dx = np.where(inside, eta[idx, 0] - eta[:, None, 0], np.nan)
    dy = np.where(inside, eta[idx, 1] - eta[:, None, 1], np.nan)
    dpsi = np.where(inside, wrap_angle(eta[idx, 2] - eta[:, None, 2]), np.nan)
    off = np.hypot(np.nanmedian(dx, axis=1), np.nanmedian(dy, axis=1))
    return (off > cfg.spike_m) | (np.abs(np.nanmedian(dpsi, axis=1)) > cfg.spike_rad)


def _wrench(log: _Log, topic: str, t: np.ndarray, values: np.ndarray):
    bad = ~np.isfinite(values).all(axis=1)
    _outliers(log, topic, t, bad, "non-finite values")
    return t[~bad], log.config.frame.body_to_project(values[~bad])


def _gaps(log: _Log, topic: str, t: np.ndarray) -> np.ndarray:
    """Breaks (n,) where consecutive messages are more than ``max_gap_s`` apart."""
    breaks = np.zeros(len(t), dtype=bool)
    if len(t) < 2:
        return breaks
    h = np.diff(t)
    gaps = h > log.config.max_gap_s
    if gaps.any():
        k = int(np.flatnonzero(gaps)[0])
        log.problem(
            "gap", topic, t[k], int(round(h[gaps].sum())),
            f"{int(gaps.sum())} gaps longer than {log.config.max_gap_s:g} s (the first "
            f"{h[k]:.2f} s long)",
        )  # fmt: skip
        breaks[:-1] = gaps
    return breaks


def _resample(t_o, state, breaks_o, t_w, force, breaks_w, config: ImportConfig):
    """States (K+1, 6), forces (K+1, 3) on the control grid and which steps are valid (K,)."""
    dt, half = config.dt, 0.5 * config.dt
    # The grid keeps the phase of the commands (the median of their stamps modulo dt): a
    # controller's ticks are the control instants, and on them a jitter of up to dt / 2
    # cannot move the middle of a step onto another command.
    phase = t_w[0] + float(np.median((t_w - t_w[0] + half) % dt - half))
    start = max(t_o[0], t_w[0] - half)
    t0 = phase + dt * math.ceil((start - phase) / dt - 1e-9)
    t_end = min(t_o[-1], t_w[-1] + config.max_gap_s)
    n = int(math.floor((t_end - t0) / dt + 1e-9)) + 1 if t_end >= t0 else 0
    grid = t0 + dt * np.arange(max(n, 0))
    # The odometry pair around each grid time: linear interpolation, heading the short way.
    i = np.clip(np.searchsorted(t_o, grid, side="right") - 1, 0, len(t_o) - 2)
    h = t_o[i + 1] - t_o[i]
    w = np.clip((grid - t_o[i]) / h, 0.0, 1.0)[:, None]
    a, b = state[i], state[i + 1]
    states = a + w * (b - a)
    states[:, 2] = wrap_angle(a[:, 2] + w[:, 0] * wrap_angle(b[:, 2] - a[:, 2]))
    ok_state = (grid >= t_o[i] - 1e-12) & (grid <= t_o[i + 1] + 1e-12) & ~breaks_o[i]
    ok_state &= h <= config.max_gap_s
    # The command in effect at the middle of each step, held at most max_gap_s.
    j = np.searchsorted(t_w, grid + half, side="right") - 1
    ok_force = (j >= 0) & (grid + half - t_w[np.maximum(j, 0)] <= config.max_gap_s)
    # A command followed by a gap of its topic ends the stretch (the log is cut there).
    ok_force &= ~breaks_w[np.maximum(j, 0)]
    forces = force[np.maximum(j, 0)]
    valid = ok_state[:-1] & ok_state[1:] & ok_force[:-1] if n > 1 else np.zeros(0, dtype=bool)
    return grid, states, forces, valid


def _last_run(valid: np.ndarray) -> tuple[int, int] | None:
    """(first, last) grid state of the last run of valid steps, or None."""
    if not valid.any():
        return None
    last_step = int(np.flatnonzero(valid)[-1])
    invalid_before = np.flatnonzero(~valid[:last_step])
    first = int(invalid_before[-1]) + 1 if len(invalid_before) else 0
    return first, last_step + 1


def _docking(harbour: HarbourSpec, config: ImportConfig, states: np.ndarray):
    """The goal bay and the first grid state docked in it (None, None: never docks)."""
    candidates = (
        [config.goal_bay]
        if config.goal_bay is not None
        else [b.index for b in harbour_bays(harbour.config) if b.index not in harbour.occupied]
    )
    best: tuple[int | None, int | None] = (config.goal_bay, None)
    for bay in candidates:
        scenario = _bay_scenario(harbour, config, bay)
        k = _first_docked(scenario, states, config.tolerance)
        if k is not None and (best[1] is None or k < best[1]):
            best = (bay, k)
    return best


def _bay_scenario(harbour: HarbourSpec, config: ImportConfig, bay: int) -> Scenario:
    return scenario_in(harbour, bay, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, config.vessel)


def _first_docked(scenario: Scenario, states: np.ndarray, tol: DockingTolerance) -> int | None:
    """The first state at which the docked predicate holds; the cheap tests first."""
    tx, ty, tpsi = scenario.target
    near = (
        (np.hypot(states[:, 0] - tx, states[:, 1] - ty) <= tol.position_m)
        & (np.abs(wrap_angle(states[:, 2] - tpsi)) <= tol.heading_rad)
        & (np.hypot(states[:, 3], states[:, 4]) <= tol.speed_mps)
        & (np.abs(states[:, 5]) <= tol.yaw_rate_radps)
    )
    for k in np.flatnonzero(near):
        if scenario.is_docked(states[k, :3], states[k, 3:], tol):
            return int(k)
    return None


def _no_dock_detail(harbour: HarbourSpec, config: ImportConfig, states, goal) -> str:
    bays = harbour_bays(harbour.config)
    if goal is None:
        free = [b for b in bays if b.index not in harbour.occupied]
        end = states[-1, :2]
        nearest = min(free, key=lambda b: math.dist(b.target[:2], end))
        goal_text, bay = "any free bay", nearest
    else:
        goal_text, bay = f"bay {goal}", bays[goal]
    d = np.hypot(states[:, 0] - bay.target[0], states[:, 1] - bay.target[1])
    k = int(np.argmin(d))
    return (
        f"the log never docks in {goal_text} (closest to bay {bay.index}'s target: "
        f"{d[k]:.2f} m at speed {math.hypot(*states[k, 3:5]):.2f} m/s; docked means within "
        f"{config.tolerance.position_m:g} m, {math.degrees(config.tolerance.heading_rad):g} deg, "
        f"{config.tolerance.speed_mps:g} m/s; check the goal bay, --origin and --frame)"
    )


def _demonstration(harbour, config: ImportConfig, goal: int, states, forces, seed: int):
    from asv.dataset import Demonstration  # noqa: PLC0415 - asv.dataset imports the expert

    scenario = scenario_in(harbour, goal, states[0, :3], states[0, 3:], seed, config.vessel)
    n = len(states)
    tau_cmd = np.asarray(forces, dtype=float).reshape(-1, 3)
    return Demonstration(
        scenario=scenario,
        t=config.dt * np.arange(n),
        eta=states[:, :3].copy(),
        nu=states[:, 3:].copy(),
        tau=vessel_model(config.vessel).saturate(tau_cmd),
        path=np.zeros((0, 2)),
        outcome="docked",
        index=0,
        attempt=0,
        tau_cmd=tau_cmd,
        tau_injected=np.zeros_like(tau_cmd),
        noise_windows=np.zeros((0, 2)),
        replan_t=np.zeros(0),
    )


# ------------------------------------------------------------------------------ many bags
@dataclass(frozen=True)
class _Fingerprint:
    """What :func:`asv.dataset._write_split` needs of a configuration: seed and fingerprint."""

    seed: int
    sha256: str

    def fingerprint(self) -> str:
        return self.sha256


def import_bags(
    bags: Sequence[str | Path],
    out_dir: str | Path,
    harbour: HarbourSpec,
    config: ImportConfig,
    n_test: int = 0,
    progress: bool = False,
) -> tuple[dict, list[BagReport]]:
    """Import ``bags`` into a dataset at ``out_dir``; returns its manifest and the reports.

    The last ``n_test`` bags, in the order given, make the test split (a chronological list
    tests on the latest logs); the others the training split. Nothing is written unless every
    bag is read (``refuse``: and has no problem); the directory is replaced as a whole, as
    :func:`asv.dataset.generate` replaces it.

    Raises
    ------
    ConfigurationError
        ``out_dir`` cannot take a dataset, too many bags, ``n_test`` beyond their number, a
        harbour without fixed occupancy or a bad goal bay (all before any bag is read).
    DatasetError
        A bag that cannot be read, or the first problem of one under ``refuse``.
    """
    from tqdm import tqdm  # noqa: PLC0415

    from asv.dataset import check_dataset_dir  # noqa: PLC0415

    out = check_dataset_dir(out_dir)
    check_harbour(harbour, config)
    if not 1 <= len(bags) <= MAX_BAGS:
        raise ConfigurationError(f"give 1 to {MAX_BAGS} bags, got {len(bags)}")
    if not 0 <= n_test <= len(bags):
        raise ConfigurationError(f"--n-test {n_test}: there are {len(bags)} bags")
    start = time.perf_counter()
    results: list[ImportedLog] = []
    # No bar where stderr is no terminal (disable=None): an error stays the only line there.
    with tqdm(bags, desc="logs", unit="bag", disable=None if progress else True) as bar:
        for k, bag in enumerate(bar):
            results.append(import_log(bag, harbour, config, seed=k))
    sha = _fingerprint(bags, harbour, config, n_test)
    splits = {"train": [], "test": []}
    for k, result in enumerate(results):
        split = "test" if k >= len(bags) - n_test else "train"
        if result.demonstration is not None:
            splits[split].append((k, result))
    manifest = _write(out, splits, harbour, config, sha, results, n_test, start)
    return manifest, [r.report for r in results]


def _fingerprint(bags, harbour: HarbourSpec, config: ImportConfig, n_test: int) -> str:
    """SHA-256 of the bags' bytes and everything the import did with them."""
    from asv.harbour_file import spec_to_dict  # noqa: PLC0415

    digest = hashlib.sha256()
    settings = {
        "config": dataclasses.asdict(config),
        "harbour": spec_to_dict(harbour),
        "n_test": n_test,
    }
    digest.update(json.dumps(settings, sort_keys=True, default=str).encode())
    for bag in bags:
        for f in sorted(Path(bag).rglob("*")) if Path(bag).is_dir() else [Path(bag)]:
            if f.is_file():
                digest.update(f.name.encode())
                with open(f, "rb") as fh:
                    for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                        digest.update(block)
    return digest.hexdigest()


def _write(out: Path, splits, harbour, config, sha, results, n_test, start) -> dict:
    """The imported demonstrations as a dataset (:func:`asv.dataset.write_dataset`), the
    manifest carrying the import's configuration and every bag's report."""
    from asv.atomic import remove_stale_temporaries  # noqa: PLC0415
    from asv.dataset import pack_episode, write_dataset  # noqa: PLC0415
    from asv.harbour_file import spec_to_dict  # noqa: PLC0415
    from asv.sim import PlantConfig  # noqa: PLC0415

    remove_stale_temporaries(out.parent, out.name)
    records_by_split, split_info = {}, {}
    for split, items in splits.items():
        records = []
        for index, (_, result) in enumerate(items):
            demo = result.demonstration
            episode = _as_episode(demo)
            records.append(pack_episode(episode, demo.scenario, index, 0, demo.replan_t))
        records_by_split[split] = records
        split_info[split] = {
            "outcomes": {"docked": len(records)} if records else {},
            "planner_failures": 0,
            "resampled_scenarios": 0,
            "docked_fraction": 1.0 if records else None,
            "replans": 0,
            "bags": [str(r.report.path) for _, r in items],
        }
    manifest = {
        "seed": 0,
        "config_sha256": sha,
        "planner": None,
        "vessel": dataclasses.asdict(config.vessel),
        "harbour": dataclasses.asdict(harbour.config),
        "family": harbour.name,
        "harbour_file": spec_to_dict(harbour),
        "plant": dataclasses.asdict(PlantConfig(dt=config.dt)),
        "workers": 1,
        "wall_time_s": round(time.perf_counter() - start, 3),
        "source": "rosbag2",
        "import": {
            "config": json.loads(json.dumps(dataclasses.asdict(config), default=str)),
            "n_test": n_test,
            "bags": [r.report.to_dict() for r in results],
            "left_out": [r.report.path for r in results if r.demonstration is None],
        },
    }
    fingerprint = _Fingerprint(seed=0, sha256=sha)
    return write_dataset(out, records_by_split, manifest, fingerprint, split_info)


def _as_episode(demo):
    """A demonstration as the :class:`asv.sim.Episode` that
    :func:`asv.dataset.pack_episode` packs."""
    from asv.sim import Episode  # noqa: PLC0415

    return Episode(
        t=demo.t,
        eta=demo.eta,
        nu=demo.nu,
        tau=demo.tau,
        tau_cmd=demo.tau_cmd,
        outcome=demo.outcome,
        path=demo.path,
        diagnostics={},
        tau_injected=demo.tau_injected,
        noise_windows=demo.noise_windows,
    )
