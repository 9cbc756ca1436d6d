"""Per-episode metrics of a closed-loop docking run: pure functions of arrays (SI units).

Floor 1, so that every command measures an episode the same way: ``asvdock dock``'s summary
(:func:`mpc.cli.episode_summary`) and ``asvdock bench``'s rows (:mod:`benchmarks.docking`)
both start from :func:`episode_metrics`. (:mod:`benchmarks.metrics` re-exports this module:
its old home.)

Trajectory similarity (discrete Frechet distance, dynamic time warping) comes from the
maintained ``similaritymeasures`` library; everything else is a few lines of numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
import similaritymeasures

from asv.harbour import Scenario
from asv.rules_of_the_road import BOW_ZONE_M, ENCOUNTER_M, encounter_kind

#: Per-step diagnostics keys that report a solver failure, and the test that flags a failed step.
#: Controllers report one of them from ``step_diagnostics()`` (asv.sim records every key).
SOLVER_FAILURE_KEYS: dict[str, object] = {
    "solver_success": lambda v: v == 0,  # 1 when the solver converged, 0 when it did not
    "success": lambda v: v == 0,
    "solver_failed": lambda v: v != 0,  # 1 when the solver failed
    "failed": lambda v: v != 0,
    "fallback": lambda v: v != 0,  # non-zero when a fallback force replaced a failed solve
}


def path_length(xy: np.ndarray) -> float:
    """Length (m) of the polyline through the points ``xy`` (N, 2); 0 for fewer than two."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))


def control_energy(tau: np.ndarray, dt: float) -> float:
    """Integral of |tau|^2 dt for a force held constant over each step.

    Parameters
    ----------
    tau : (N, 3) array
        Applied generalised force per step, [X N, Y N, N N m].
    dt : float
        Step length, s.

    Returns
    -------
    float
        sum_k |tau_k|^2 dt, in N^2 s (the moment counted as if in N: the components are summed
        as they are, which is what an effort cost on tau does).
    """
    tau = np.asarray(tau, dtype=float).reshape(-1, 3)
    return float(np.sum(tau * tau) * dt)


def subsample(t: np.ndarray, values: np.ndarray, every: float) -> tuple[np.ndarray, np.ndarray]:
    """Every sample at least ``every`` seconds after the previous kept one, plus the last.

    Parameters
    ----------
    t : (N,) array
        Sample times, s, increasing and evenly spaced.
    values : (N, ...) array
    every : float
        Spacing, s (>= the sample spacing).

    Returns
    -------
    t_sub : (M,) array, values_sub : (M, ...) array
    """
    t = np.asarray(t, dtype=float)
    values = np.asarray(values)
    if len(t) < 2:
        return t.copy(), values.copy()
    stride = max(1, int(round(every / (t[1] - t[0]))))
    idx = np.arange(0, len(t), stride)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return t[idx], values[idx]


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Discrete Frechet distance (m) between two curves (N, 2) and (M, 2) (similaritymeasures)."""
    return float(similaritymeasures.frechet_dist(np.asarray(a, float), np.asarray(b, float)))


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (m) between matched samples on the optimal dynamic-time-warping path.

    ``similaritymeasures.dtw`` returns the summed distance along the warping path; dividing by
    the path's number of matched pairs makes curves of different lengths comparable.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    total, cumulative = similaritymeasures.dtw(a, b)
    path = similaritymeasures.dtw_path(cumulative)
    return float(total) / len(path)


#: A stall: ground speed |(u, v)| below STALL_SPEED (m/s) and |r| below STALL_YAW_RATE (rad/s)
#: for at least STALL_MIN_S (s), farther than STALL_DISTANCE (m) from the docking target. The
#: yaw-rate and duration bounds keep manoeuvres out: a turn on the spot, and the passage through
#: zero speed when the vessel reverses (about 0.5 s at its accelerations), are not sitting still.
STALL_SPEED = 0.02
STALL_YAW_RATE = 0.02
STALL_DISTANCE = 0.3
STALL_MIN_S = 1.0


def longest_stall(
    t: np.ndarray,
    eta: np.ndarray,
    nu: np.ndarray,
    target: tuple[float, float] | np.ndarray,
    speed: float = STALL_SPEED,
    distance: float = STALL_DISTANCE,
    yaw_rate: float = STALL_YAW_RATE,
    min_duration: float = STALL_MIN_S,
) -> float:
    """Longest time (s) the vessel sat still away from the target.

    A stall is a run of consecutive samples with ``|(u, v)| < speed``, ``|r| < yaw_rate`` and a
    hull centre more than ``distance`` from ``target``, lasting (from its first sample to its
    last) at least ``min_duration``. The run from the start at rest is the vessel getting under
    way, not a stall, unless it never moves faster than ``speed`` in the whole episode.

    Parameters
    ----------
    t : (N,) array
        Sample times, s.
    eta, nu : (N, 3) arrays
        Poses [x m, y m, psi rad] and body velocities [u m/s, v m/s, r rad/s].
    target : (2,) or (3,) sequence
        Docking target; its x, y (m) are used.

    Returns
    -------
    float
        Duration of the longest stall, s; 0.0 when there is none.
    """
    t = np.asarray(t, dtype=float)
    eta, nu = np.asarray(eta, dtype=float), np.asarray(nu, dtype=float)
    ground_speed = np.hypot(nu[:, 0], nu[:, 1])
    far = np.hypot(eta[:, 0] - target[0], eta[:, 1] - target[1]) > distance
    stalled = (ground_speed < speed) & (np.abs(nu[:, 2]) < yaw_rate) & far
    moving = ground_speed >= speed
    if moving.any():
        stalled[: int(np.argmax(moving))] = False
    longest, start = 0.0, None
    for k, still in enumerate(stalled):
        if still and start is None:
            start = k
        if start is not None and (not still or k == len(stalled) - 1):
            end = k if still else k - 1
            duration = float(t[end] - t[start])
            if duration >= min_duration - 1e-9:
                longest = max(longest, duration)
            start = None
    return longest


def min_clearance(scenario: Scenario, eta: np.ndarray) -> float:
    """Least footprint-to-obstacle distance (m) over the poses ``eta`` (N, 3); 0 when touching."""
    return float(min(scenario.clearance(pose) for pose in np.asarray(eta)))


def traffic_gaps(scenario: Scenario, episode: Any) -> np.ndarray | None:
    """Distance (m) from the footprint to each traffic vessel's hull at each step, (N+1, M),
    from the recorded poses (``Episode.traffic``; 0 when they touch, inf once a vessel is
    gone); None without traffic. Every traffic measure below is read from it."""
    poses = getattr(episode, "traffic", None)
    if poses is None or not scenario.traffic:
        return None
    gaps = np.full((len(episode.eta), len(scenario.traffic)), np.inf)
    for k, pose in enumerate(episode.eta):
        foot = scenario.footprint(pose)
        for m, (vessel, p) in enumerate(zip(scenario.traffic, poses[k], strict=True)):
            if np.all(np.isfinite(p)):
                gaps[k, m] = foot.distance(vessel.hull(tuple(p)))
    return gaps


def min_traffic_distance(
    scenario: Scenario, episode: Any, gaps: np.ndarray | None = None
) -> float | None:
    """Least distance (m) from the footprint to any traffic vessel's hull over the episode
    (:func:`traffic_gaps`, computed unless given); None without traffic."""
    gaps = traffic_gaps(scenario, episode) if gaps is None else gaps
    if gaps is None or not np.isfinite(gaps).any():
        return None
    return float(gaps.min())


@dataclass(frozen=True)
class Encounter:
    """One traffic vessel met in an episode (:func:`traffic_encounters`).

    ``kind``: :func:`asv.rules_of_the_road.encounter_kind` when they met:
    ``crossing-give-way`` (the vessel comes from the docking vessel's starboard side: the
    docking vessel gives way), ``crossing-stand-on`` (from port), ``head-on``, ``overtaking``
    or ``stopped`` (one of the two was not under way). ``kept``:
    whether the docking vessel kept the rule, for the first two kinds that bind it
    (``crossing-give-way``: it never crossed ahead of the vessel's bow, within 3 m of it;
    ``head-on``: the vessel passed on its port side); None for the others.
    """

    vessel: int
    t: float  # s, when they came within ENCOUNTER_M
    kind: str
    kept: bool | None


def _course(xy: np.ndarray, k: int, dt: float, span: int) -> np.ndarray:
    """Velocity (2,) at step k from the positions ``span`` steps either side (m/s)."""
    a, b = max(k - span, 0), min(k + span, len(xy) - 1)
    return (xy[b] - xy[a]) / max((b - a) * dt, 1e-9)


def traffic_encounters(
    scenario: Scenario, episode: Any, dt: float, gaps: np.ndarray | None = None
) -> list[Encounter]:
    """Every traffic vessel that came within :data:`ENCOUNTER_M` of the hull, classified by
    the rules of the road at the moment they met (see :class:`Encounter`).

    Courses are the recorded positions' differences over 1 s; the bearing of the vessel is
    taken in the docking vessel's course frame (y > 0: port)."""
    gaps = traffic_gaps(scenario, episode) if gaps is None else gaps
    if gaps is None:
        return []
    poses = episode.traffic
    eta, span = np.asarray(episode.eta), max(1, int(round(0.5 / dt)))
    out = []
    for m, vessel in enumerate(scenario.traffic):
        near = np.flatnonzero(gaps[:, m] < ENCOUNTER_M)
        if not len(near):
            continue
        k0 = int(near[0])
        mine, theirs = _course(eta[:, :2], k0, dt, span), _course(poses[:, m, :2], k0, dt, span)
        out.append(_classify(m, k0 * dt, eta, poses[:, m], near, mine, theirs, scenario, vessel))
    return out


def _classify(m, t, eta, theirs_xy, near, mine, theirs, scenario, vessel) -> Encounter:
    """The encounter's kind from the courses when they met, and whether the rule was kept."""
    k0 = int(near[0])
    kind = encounter_kind(mine, theirs_xy[k0, :2] - eta[k0, :2], theirs)
    if kind == "head-on":
        closest = int(near[np.argmin([np.hypot(*(theirs_xy[k, :2] - eta[k, :2])) for k in near])])
        rel = theirs_xy[closest, :2] - eta[closest, :2]
        c_k = np.array([math.cos(eta[closest, 2]), math.sin(eta[closest, 2])])
        port = c_k[0] * rel[1] - c_k[1] * rel[0] > 0
        return Encounter(m, t, kind, bool(port))
    if kind != "crossing-give-way":
        return Encounter(m, t, kind, None)
    ahead = any(
        scenario.footprint(eta[k]).intersects(_bow_zone(vessel, tuple(theirs_xy[k]))) for k in near
    )
    return Encounter(m, t, kind, not ahead)


def _bow_zone(vessel, pose) -> Any:
    """The water :data:`~asv.rules_of_the_road.BOW_ZONE_M` ahead of a traffic vessel's bow, as
    wide as its hull."""
    x, y, psi = pose
    c, s = math.cos(psi), math.sin(psi)
    a, b, half = 0.5 * vessel.length, 0.5 * vessel.length + BOW_ZONE_M, 0.5 * vessel.beam
    corners = ((a, -half), (b, -half), (b, half), (a, half))
    return shapely.Polygon([(x + c * u - s * v, y + s * u + c * v) for u, v in corners])


#: The rules-of-the-road measures of :func:`give_way_metrics`, in record order.
GIVE_WAY_KEYS = (
    "give_way_encounters",
    "give_way_kept",
    "head_on_encounters",
    "head_on_kept",
    "give_way_s",
)
#: Every traffic measure of :func:`episode_metrics` (None without traffic).
TRAFFIC_METRIC_KEYS = ("min_traffic_distance_m", *GIVE_WAY_KEYS)


def give_way_metrics(
    scenario: Scenario, episode: Any, dt: float, gaps: np.ndarray | None = None
) -> dict[str, Any]:
    """The rules of the road over one episode (:data:`GIVE_WAY_KEYS`).

    ``give_way_encounters``: vessels that crossed from the docking vessel's starboard side
    (it gives way: the issue's "crossing encounters"), ``give_way_kept``: of those, the ones
    it never crossed ahead of; ``head_on_encounters``, ``head_on_kept``: vessels met head-on,
    and those passed port to port; ``give_way_s``: time stopped (speed below 0.05 m/s) while
    a traffic vessel was within :data:`ENCOUNTER_M`, s (time lost to giving way). None
    without traffic. Head-on meetings are counted apart: the rules of the road treat them
    apart from crossings (head-on: both turn; crossing: one gives way).
    """
    gaps = traffic_gaps(scenario, episode) if gaps is None else gaps
    if gaps is None:
        return dict.fromkeys(GIVE_WAY_KEYS)
    encounters = traffic_encounters(scenario, episode, dt, gaps)
    crossing = [e for e in encounters if e.kind == "crossing-give-way"]
    head_on = [e for e in encounters if e.kind == "head-on"]
    nu = np.asarray(episode.nu)[:-1]
    still = np.hypot(nu[:, 0], nu[:, 1]) < 0.05
    stopped = int(np.sum(still & (gaps[:-1] < ENCOUNTER_M).any(axis=1)))
    return {
        "give_way_encounters": len(crossing),
        "give_way_kept": sum(bool(e.kept) for e in crossing),
        "head_on_encounters": len(head_on),
        "head_on_kept": sum(bool(e.kept) for e in head_on),
        "give_way_s": stopped * dt,
    }


def percentiles(values: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(median, 95th percentile, max) of ``values``; Nones when empty or all NaN."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, None, None
    return (
        float(np.median(values)),
        float(np.percentile(values, 95)),
        float(np.max(values)),
    )


def count_solver_failures(diagnostics: dict[str, np.ndarray]) -> int:
    """Steps whose diagnostics flag a solver failure (see :data:`SOLVER_FAILURE_KEYS`).

    The first key of :data:`SOLVER_FAILURE_KEYS` that the controller reports is used; a
    controller that reports none of them (the PD expert) has no solver and no failures.
    """
    for key, failed in SOLVER_FAILURE_KEYS.items():
        if key in diagnostics:
            values = np.asarray(diagnostics[key], dtype=float)
            return int(np.sum([bool(failed(v)) for v in values if math.isfinite(v)]))
    return 0


def median_or_none(values) -> float | None:
    """Median of the finite values, or None when there are none."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(finite)) if finite else None


# ----------------------------------------------------------------------- one episode
def episode_metrics(scenario: Scenario, episode: Any, dt: float) -> dict[str, Any]:
    """What every command reports about one closed-loop episode (dock's summary, bench's row).

    Parameters
    ----------
    scenario : asv.harbour.Scenario
        The episode's scenario (its target and obstacles).
    episode : asv.sim.Episode
        The run: ``t``, ``eta``, ``nu``, ``tau``, ``diagnostics``, ``step_seconds``, ``outcome``.
    dt : float
        Control period, s (the step over which each ``tau`` is held).

    Returns
    -------
    dict
        ``outcome``, ``docked``, ``time_to_dock_s`` (None unless docked), ``duration_s``,
        ``n_steps``, ``final_pos_err_m``, ``final_heading_err_deg``, ``final_speed_mps``
        (``|(u, v)|`` at the end), ``path_length_m``, ``energy`` (:func:`control_energy` of the
        applied force, N^2 s), ``min_clearance_m``, ``longest_stall_s``, ``solver_failures``,
        ``step_ms`` ((N,) wall time of each ``act`` call, ms), ``solve_ms`` ((N,) the
        controller's reported solve time, ms, or None when it reports none), and the
        :func:`percentiles` of each as ``step_ms_median``, ``step_ms_p95``, ``step_ms_max``,
        ``solve_ms_median``, ``solve_ms_p95``, ``solve_ms_max`` (the solve time's are the
        ``act`` time's for a controller without one), and the harbour rules' measures
        (:func:`rule_metrics`, the default rules: :data:`RULE_METRIC_KEYS`), and
        ``min_traffic_distance_m`` (:func:`min_traffic_distance`, None without traffic) and
        the rules of the road (:func:`give_way_metrics`).
    """
    eta, nu = episode.eta, episode.nu
    pos_err, heading_err = scenario.target_errors(eta[-1])
    step_ms = np.asarray(episode.step_seconds, dtype=float) * 1e3
    solve = episode.diagnostics.get("solve_ms")
    solve_ms = np.asarray(solve, dtype=float) if solve is not None else None
    step_stats = percentiles(step_ms)
    solve_stats = percentiles(step_ms if solve_ms is None else solve_ms)
    docked = episode.outcome == "docked"
    return {
        "outcome": episode.outcome,
        "docked": docked,
        "time_to_dock_s": episode.duration if docked else None,
        "duration_s": episode.duration,
        "n_steps": len(episode.tau),
        "final_pos_err_m": float(pos_err),
        "final_heading_err_deg": math.degrees(heading_err),
        "final_speed_mps": float(math.hypot(nu[-1, 0], nu[-1, 1])),
        "path_length_m": path_length(eta[:, :2]),
        "energy": control_energy(episode.tau, dt),
        "min_clearance_m": min_clearance(scenario, eta),
        "longest_stall_s": longest_stall(episode.t, eta, nu, scenario.target),
        "solver_failures": count_solver_failures(episode.diagnostics),
        "step_ms": step_ms,
        "solve_ms": solve_ms,
        "step_ms_median": step_stats[0],
        "step_ms_p95": step_stats[1],
        "step_ms_max": step_stats[2],
        "solve_ms_median": solve_stats[0],
        "solve_ms_p95": solve_stats[1],
        "solve_ms_max": solve_stats[2],
        **rule_metrics(scenario, episode.t, eta),
        **_traffic_metrics(scenario, episode, dt),
    }


def _traffic_metrics(scenario: Scenario, episode: Any, dt: float) -> dict[str, Any]:
    """``min_traffic_distance_m`` and :func:`give_way_metrics`, from one :func:`traffic_gaps`."""
    gaps = traffic_gaps(scenario, episode)
    return {
        "min_traffic_distance_m": min_traffic_distance(scenario, episode, gaps),
        **give_way_metrics(scenario, episode, dt, gaps),
    }


# ------------------------------------------------------------------ trajectory comparison
@dataclass(frozen=True)
class Separation:
    """Where a trajectory is farthest from a reference trajectory (SI units)."""

    distance_m: float  # m, from the trajectory's sample to the nearest point of the reference
    index: int  # the trajectory's sample where that happens
    point: tuple[float, float]  # (x, y) m, that sample
    nearest: tuple[float, float]  # (x, y) m, the nearest point on the reference polyline


def max_separation(xy: np.ndarray, reference_xy: np.ndarray) -> Separation | None:
    """The sample of ``xy`` farthest from the polyline through ``reference_xy``.

    This is the one-sided (directed) Hausdorff distance from the samples to the reference
    *polyline* (not to its samples), and where it is attained: the place along the trajectory
    where it strays farthest from the reference's route, whatever the two speeds. It is a
    closed-loop measure between executed trajectories, not the IRL evaluation's Hausdorff
    distance between a policy's rollouts and a demonstration (docs/irl.md).

    Parameters
    ----------
    xy : (N, 2) array
        Trajectory positions, m.
    reference_xy : (M, 2) array
        Reference positions, m (one point is a point reference).

    Returns
    -------
    Separation or None
        None when either array is empty.
    """
    import shapely
    from shapely.geometry import LineString, Point

    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    ref = np.asarray(reference_xy, dtype=float).reshape(-1, 2)
    if not len(xy) or not len(ref):
        return None
    line = LineString(ref) if len(ref) > 1 and path_length(ref) > 0 else Point(ref[0])
    distances = shapely.distance(line, shapely.points(xy))
    k = int(np.argmax(distances))
    if isinstance(line, Point):
        nearest = (float(ref[0, 0]), float(ref[0, 1]))
    else:
        on = line.interpolate(line.project(Point(xy[k])))
        nearest = (float(on.x), float(on.y))
    return Separation(float(distances[k]), k, (float(xy[k, 0]), float(xy[k, 1])), nearest)


#: m/s: below this ground speed the direction of travel is undefined (heading_to_course NaN).
COURSE_MIN_SPEED = 0.02


def ground_velocity(t: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """World-frame velocity over ground (N, 2), m/s, from the poses' positions.

    Central differences of ``eta[:, :2]`` over ``t`` (one-sided at the ends): over ground, so
    a current is included, unlike the body velocity ``nu`` (through the water's frame of the
    model only when there is no current).
    """
    t = np.asarray(t, dtype=float)
    xy = np.asarray(eta, dtype=float)[:, :2]
    if len(t) < 2:
        return np.zeros((len(t), 2))
    return np.gradient(xy, t, axis=0)


def heading_to_course(
    t: np.ndarray, eta: np.ndarray, min_speed: float = COURSE_MIN_SPEED
) -> np.ndarray:
    """Heading against the direction of travel, rad in (-pi, pi], per sample (N,).

    ``wrap(course - psi)`` with the course the direction of the ground velocity
    (:func:`ground_velocity`): 0 going bow first, +-pi/2 crabbing sideways, pi astern. NaN
    where the ground speed is below ``min_speed`` m/s (no direction of travel).
    """
    from asv.vessel import wrap_angle

    velocity = ground_velocity(t, eta)
    course = np.arctan2(velocity[:, 1], velocity[:, 0])
    offset = np.asarray(wrap_angle(course - np.asarray(eta, dtype=float)[:, 2]), dtype=float)
    offset[np.hypot(velocity[:, 0], velocity[:, 1]) < min_speed] = np.nan
    return offset


# ------------------------------------------------------------------------- harbour rules
#: Keys of :func:`rule_metrics`, in the table's order (docs/benchmark.md explains each).
RULE_METRIC_KEYS = (
    "lane_share",
    "vessel_clearance_m",
    "slow_zone_speed_p95_mps",
    "slow_zone_share",
    "mouth_heading_err_deg",
)


def sample_weights(t: np.ndarray) -> np.ndarray:
    """Time each sample stands for (N,), s: half the interval on each side of it."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.ones(len(t))
    dt = np.diff(t)
    return np.concatenate([[dt[0] / 2], (dt[:-1] + dt[1:]) / 2, [dt[-1] / 2]])


def rule_metrics(scenario: Scenario, t: np.ndarray, eta: np.ndarray, rules=None) -> dict:
    """How well the trajectory (``t`` (N,) s, ``eta`` (N, 3)) keeps the harbour rules.

    Defined once, here, for the expert's tests, ``asvdock bench`` and ``asvdock evaluate``
    (the rules and their geometry: :mod:`asv.rules`). Shares are of time (:func:`sample_weights`);
    a measure is None where the trajectory gives it nothing to measure (or its rule is off).

    Returns
    -------
    dict
        ``lane_share``: of the time the lane applies (:func:`asv.rules.lane_applies`, the
        direction of travel from the ground velocity's x, moving at least the rule's
        ``min_speed_mps`` along the waterway and faster along it than across), the share in
        the starboard half. ``vessel_clearance_m``: least hull-to-hull distance to moored,
        alongside and anchored vessels, m. ``slow_zone_speed_p95_mps``: 95th percentile of the
        ground speed with the hull centre in a slow zone, m/s; ``slow_zone_share``: the share
        of that time at or below the limit. ``mouth_heading_err_deg``: |heading - the bay
        axis' heading| when the hull centre first crosses the goal bay's mouth, degrees.
    """
    from asv import rules as harbour_rules  # noqa: PLC0415 (asv.rules imports asv.planner)
    from asv.vessel import wrap_angle  # noqa: PLC0415

    rules = rules or harbour_rules.DEFAULT_RULES
    t = np.asarray(t, dtype=float)
    eta = np.asarray(eta, dtype=float).reshape(-1, 3)
    out: dict[str, float | None] = dict.fromkeys(RULE_METRIC_KEYS)
    if len(t) == 0 or not np.all(np.isfinite(eta)):
        return out
    weight = sample_weights(t)
    velocity = ground_velocity(t, eta)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])

    lane = rules.lane
    direction = np.sign(velocity[:, 0])
    moving = (np.abs(velocity[:, 0]) >= lane.min_speed_mps) & (
        np.abs(velocity[:, 0]) > np.abs(velocity[:, 1])
    )
    counted = moving & harbour_rules.lane_applies(scenario, eta[:, 0], eta[:, 1], direction, lane)
    if counted.any():
        starboard = harbour_rules.in_starboard_half(eta[:, 1], direction)
        out["lane_share"] = float(np.sum(weight[counted & starboard]) / np.sum(weight[counted]))

    vessels = harbour_rules.vessel_polygons(scenario)
    if rules.clearance.enabled and vessels:
        union = shapely.union_all(vessels)
        out["vessel_clearance_m"] = float(
            min(scenario.footprint(pose).distance(union) for pose in eta)
        )

    zone = harbour_rules.in_slow_zone(scenario, eta[:, :2], rules.slow_zone)
    if zone.any():
        limit = rules.slow_zone.speed_mps
        out["slow_zone_speed_p95_mps"] = float(np.percentile(speed[zone], 95))
        slow = zone & (speed <= limit + 1e-9)
        out["slow_zone_share"] = float(np.sum(weight[slow]) / np.sum(weight[zone]))

    if rules.approach.enabled:
        mouth = harbour_rules.bay_mouth_y(scenario)
        inside = eta[:, 1] * math.copysign(1.0, mouth) >= abs(mouth)
        bay = scenario.goal_polygon.bounds
        inside &= (eta[:, 0] >= bay[0]) & (eta[:, 0] <= bay[2])
        if inside.any():
            k = int(np.argmax(inside))
            err = wrap_angle(eta[k, 2] - scenario.target[2])
            out["mouth_heading_err_deg"] = math.degrees(abs(float(err)))
    return out


def rule_summary(measures) -> dict:
    """The rule measures of many episodes in one: medians, and the least vessel clearance.

    ``measures`` are :func:`rule_metrics` dicts (Nones skipped). Keys: ``lane_share_median``,
    ``vessel_clearance_m_min``, ``slow_zone_speed_p95_mps_median``,
    ``slow_zone_share_median``, ``mouth_heading_err_deg_median`` (None where no episode
    measured it). ``asvdock bench`` (per controller) and ``asvdock evaluate`` (the test
    demonstrations) both report these.
    """
    measures = list(measures)
    gaps = [m["vessel_clearance_m"] for m in measures if m.get("vessel_clearance_m") is not None]
    out = {}
    for key in RULE_METRIC_KEYS:
        if key == "vessel_clearance_m":
            out["vessel_clearance_m_min"] = min(gaps) if gaps else None
        else:
            out[f"{key}_median"] = median_or_none(m.get(key) for m in measures)
    return out
