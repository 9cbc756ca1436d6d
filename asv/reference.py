"""From a planned polyline to a time-parameterised reference the vessel can actually fly.

Steps, each a small pure function:

1. **Corner rounding.** Every interior corner of the polyline is replaced by a circular arc
   (a fillet) whose radius is as large as the neighbouring edges and the obstacles allow; the
   arc is checked with the planner's exact edge checker. A corner that admits no arc becomes a
   stop: the vessel halts there and turns on the spot (it is fully actuated).
2. **Speed profile.** Along the arc length: at most ``max_speed``, at most
   ``sqrt(max_lateral_accel * radius)`` and ``max_yaw_rate * radius`` on arcs, acceleration
   limited forwards and backwards, zero at the start, at stops and at the end.
3. **Heading.** The path tangent (bow first); turns on the spot at the start (from the spawn
   heading; or on the way, ``turn_while_moving``) and at stops. The final edge runs along the
   bay axis into the bay, so the tangent there is the docking heading. The heading is
   low-pass filtered in time so that the yaw rate has no jumps where straight edges meet arcs.
4. **Thrust check.** The feedforward force M nu_dot + C(nu) nu + D(nu) nu of the reference is
   computed; if it needs more than ``thrust_budget`` of any force limit, all limits are scaled
   down and the profile is rebuilt (time scaling), so the reference respects the thrust limits
   with room left for feedback.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from asv.errors import ConfigurationError
from asv.planner import EdgeChecker
from asv.vessel import VesselModel, wrap_angle


@dataclass(frozen=True)
class ReferenceConfig:
    """Limits of the time parameterisation."""

    max_speed: float = 0.3  # m/s along the path
    max_accel: float = 0.03  # m/s^2 along the path
    max_lateral_accel: float = 0.03  # m/s^2 on arcs
    max_yaw_rate: float = 0.1  # rad/s; turning faster needs more sway force than 1.5 N (Y_r)
    max_yaw_accel: float = 0.05  # rad/s^2, turns on the spot
    max_fillet_radius: float = 2.0  # m
    min_fillet_radius: float = 0.1  # m; a corner that admits no larger arc becomes a stop
    final_straight: float = (
        0.65  # m of the final approach kept straight before the pre-docking point
    )
    heading_filter_s: float = 0.6  # s, standard deviation of the heading's Gaussian filter
    thrust_budget: float = 0.6  # fraction of each force limit the feedforward may use
    sample_ds: float = 0.01  # m, arc-length sampling
    dt: float = 0.05  # s, time sampling of the reference
    # False (the paper's expert): turn on the spot from the spawn heading to the path, then go.
    # True: set off at once and turn to the path on the way, at the same yaw-rate profile (the
    # hull is fully actuated: it crabs for the first metres; asv.expert_rules).
    turn_while_moving: bool = False

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if isinstance(value, bool):
                continue
            if value <= 0:
                raise ConfigurationError(f"ReferenceConfig.{name} must be positive, got {value}")
        if self.thrust_budget > 1:
            raise ConfigurationError(f"thrust_budget must be <= 1, got {self.thrust_budget}")


@dataclass(frozen=True)
class Reference:
    """A reference trajectory sampled in time.

    After ``t[-1]`` the reference holds its final pose at rest.
    """

    t: np.ndarray  # (N,) s, from 0
    eta: np.ndarray  # (N, 3) x, y (m), psi (rad, unwrapped: continuous in time)
    eta_dot: np.ndarray  # (N, 3) world-frame velocity, m/s and rad/s
    nu: np.ndarray  # (N, 3) body-frame velocity u, v (m/s), r (rad/s)
    nu_dot: np.ndarray  # (N, 3) body-frame acceleration
    tau_ff: np.ndarray  # (N, 3) feedforward force X, Y (N), N (N m)
    config: ReferenceConfig  # the (possibly time-scaled) limits it was built with

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, world velocity and feedforward force at time ``t`` (linear interpolation)."""
        if t >= self.t[-1]:
            return self.eta[-1].copy(), np.zeros(3), np.zeros(3)
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        k = min(max(k, 0), len(self.t) - 2)
        w = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        mix = lambda a: (1 - w) * a[k] + w * a[k + 1]  # noqa: E731
        return mix(self.eta), mix(self.eta_dot), mix(self.tau_ff)


def _fillet(p0, p1, p2, radius):
    """Arc replacing the corner p1 between edges p0-p1 and p1-p2; None when collinear."""
    d1, d2 = p1 - p0, p2 - p1
    d1, d2 = d1 / np.linalg.norm(d1), d2 / np.linalg.norm(d2)
    turn = math.atan2(d1[0] * d2[1] - d1[1] * d2[0], float(d1 @ d2))
    if abs(turn) < 1e-6:
        return None
    tangent_len = radius * math.tan(abs(turn) / 2)
    a, b = p1 - d1 * tangent_len, p1 + d2 * tangent_len
    normal = np.array([-d1[1], d1[0]]) * math.copysign(1.0, turn)  # towards the centre
    centre = a + normal * radius
    return a, b, centre, turn, tangent_len


def _arc_points(a, centre, turn, radius, ds):
    start_angle = math.atan2(a[1] - centre[1], a[0] - centre[0])
    n = max(2, int(math.ceil(abs(turn) * radius / ds)) + 1)
    phis = start_angle + np.linspace(0.0, turn, n)
    return centre + radius * np.stack([np.cos(phis), np.sin(phis)], axis=1)


def round_corners(
    points: np.ndarray, checker: EdgeChecker | None, config: ReferenceConfig
) -> list[tuple[np.ndarray, float, bool]]:
    """Replace corners by checked arcs.

    Returns
    -------
    list of (samples (K, 2), radius, stop_after)
        Pieces of the rounded path in order: straight pieces have radius ``inf``; an arc's
        samples are ``config.sample_ds`` apart. ``stop_after`` marks a corner that admits no
        arc, where the vessel stops and turns on the spot.
    """
    points = np.asarray(points, dtype=float)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    points = points[keep]
    if len(points) < 2:
        raise ConfigurationError("a path needs at least two distinct points")
    n = len(points)
    edge_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    # Budget of tangent length at each end of each edge: half the edge, less on the final
    # approach, so that neighbouring fillets never overlap and the vessel enters aligned.
    budget = edge_len / 2
    budget[-1] = min(budget[-1], max(0.0, edge_len[-1] - config.final_straight))
    pieces: list[tuple[np.ndarray, float, bool]] = []
    cursor = points[0]
    for k in range(1, n - 1):
        p0, p1, p2 = points[k - 1], points[k], points[k + 1]
        limit = min(budget[k - 1], budget[k]) if k < n - 2 else min(budget[k - 1], budget[-1])
        arc = None
        radius = config.max_fillet_radius
        while radius >= config.min_fillet_radius:
            cand = _fillet(p0, p1, p2, radius)
            if cand is None:
                break
            a, b, centre, turn, tangent_len = cand
            if tangent_len <= limit:
                samples = _arc_points(a, centre, turn, radius, config.sample_ds)
                if checker is None or (
                    checker.edge_valid(*cursor, *a) and checker.polyline_valid(samples)
                ):
                    arc = (a, b, samples, radius)
                    break
            radius /= 2
        cand = _fillet(p0, p1, p2, 1.0)
        if cand is None:  # collinear: nothing to round, nothing to stop for
            continue
        if arc is None:
            pieces.append((np.stack([cursor, p1]), math.inf, True))
            cursor = p1
        else:
            a, b, samples, radius = arc
            pieces.append((np.stack([cursor, a]), math.inf, False))
            pieces.append((samples, radius, False))
            cursor = b
    pieces.append((np.stack([cursor, points[-1]]), math.inf, False))
    return pieces


def _densify(pieces, ds):
    """Arc-length samples of the pieces: positions, radius per sample, stop indices."""
    pos, rad, stops = [], [], []
    for samples, radius, stop_after in pieces:
        if math.isinf(radius):
            a, b = samples[0], samples[-1]
            n = max(2, int(math.ceil(np.linalg.norm(b - a) / ds)) + 1)
            seg = a + np.linspace(0, 1, n)[:, None] * (b - a)
        else:
            seg = samples
        if pos:
            seg = seg[1:]
        pos.append(seg)
        rad.append(np.full(len(seg), radius))
        if stop_after:
            stops.append(sum(len(p) for p in pos) - 1)
    return np.concatenate(pos), np.concatenate(rad), stops


def _speed_profile(s, radius, stops, cfg, cap=None):
    v_lim = np.minimum(
        cfg.max_speed,
        np.minimum(np.sqrt(cfg.max_lateral_accel * radius), cfg.max_yaw_rate * radius),
    )
    if cap is not None:
        v_lim = np.minimum(v_lim, cap)
    v_lim[0] = v_lim[-1] = 0.0
    v_lim[stops] = 0.0
    ds = np.diff(s)
    v = v_lim.copy()
    for k in range(len(v) - 1):  # forward: acceleration limit
        v[k + 1] = min(v[k + 1], math.sqrt(v[k] ** 2 + 2 * cfg.max_accel * ds[k]))
    for k in range(len(v) - 2, -1, -1):  # backward: deceleration limit
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * cfg.max_accel * ds[k]))
    return v


def _turn_duration(angle, cfg):
    angle = abs(angle)
    r, a = cfg.max_yaw_rate, cfg.max_yaw_accel
    if angle >= r * r / a:
        return angle / r + r / a
    return 2 * math.sqrt(angle / a)


def _turn_profile(angle, duration, times, cfg):
    """Fraction of a rest-to-rest turn done at ``times``: trapezoidal yaw rate."""
    if duration <= 0:
        return np.ones_like(times)
    a = cfg.max_yaw_accel
    ramp = min(cfg.max_yaw_rate / a, duration / 2)  # time spent accelerating
    peak = a * ramp
    t = np.clip(times, 0.0, duration)
    done = np.where(
        t < ramp,
        0.5 * a * t**2,
        np.where(
            t <= duration - ramp,
            0.5 * a * ramp**2 + peak * (t - ramp),
            abs(angle) - 0.5 * a * (duration - t) ** 2,
        ),
    )
    return done / abs(angle)


def _arc_length_at(times, s, v, max_accel):
    """Arc length reached at ``times`` under the speed profile ``v`` sampled at ``s``.

    Between samples the acceleration is constant, a_k = (v_{k+1}^2 - v_k^2) / (2 ds_k), so
    s(t) = s_k + v_k tau + a_k tau^2 / 2 exactly: a linear interpolation of position over time
    would put velocity steps (and force spikes) where the vessel starts from rest.

    An interval with the vessel at rest at both ends (two stops closer than one sample
    spacing) has no such profile (its time would be ds / 0): it is a rest-to-rest hop,
    ``max_accel`` for the first half of ``2 sqrt(ds / max_accel)`` and braking for the second
    (peak speed ``sqrt(max_accel ds)``).
    """
    ds = np.diff(s)
    v_sum = v[:-1] + v[1:]
    hop = v_sum <= 0.0
    dt = np.where(hop, 2 * np.sqrt(ds / max_accel), 2 * ds / np.where(hop, 1.0, v_sum))
    t_knots = np.concatenate([[0.0], np.cumsum(dt)])
    accel = (v[1:] ** 2 - v[:-1] ** 2) / (2 * np.maximum(ds, 1e-12))
    k = np.clip(np.searchsorted(t_knots, times, side="right") - 1, 0, len(ds) - 1)
    tau = np.clip(times - t_knots[k], 0.0, dt[k])
    cruise = s[k] + v[k] * tau + 0.5 * accel[k] * tau**2
    rest = dt[k] - tau
    hopped = s[k] + np.where(
        tau <= 0.5 * dt[k], 0.5 * max_accel * tau**2, ds[k] - 0.5 * max_accel * rest**2
    )
    return np.minimum(np.where(hop[k], hopped, cruise), s[-1]), float(t_knots[-1])


def _timed_samples(start_heading, pieces, cfg, speed_cap=None):
    """(t, x, y, heading) of the whole manoeuvre, every ``cfg.dt`` within each phase."""
    pos, radius, stops = _densify(pieces, cfg.sample_ds)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    cap = None if speed_cap is None else np.asarray(speed_cap(pos), dtype=float)
    v = _speed_profile(s, radius, stops, cfg, cap)
    step = np.diff(pos, axis=0)
    tangent = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    tangent = np.concatenate([tangent, tangent[-1:]])

    times, xs, ys, headings = [np.zeros(1)], [pos[:1, 0]], [pos[:1, 1]], [np.full(1, start_heading)]
    clock, heading = 0.0, start_heading

    def turn_to(new_heading, at):
        nonlocal clock, heading
        delta = wrap_angle(new_heading - heading)
        duration = _turn_duration(delta, cfg)
        if duration > 0:
            tt = np.append(np.arange(cfg.dt, duration, cfg.dt), duration)
            times.append(clock + tt)
            xs.append(np.full(len(tt), at[0]))
            ys.append(np.full(len(tt), at[1]))
            headings.append(heading + delta * _turn_profile(delta, duration, tt, cfg))
            clock += duration
        heading = heading + delta

    bounds = [0, *stops, len(pos) - 1]
    for i0, i1 in zip(bounds[:-1], bounds[1:], strict=True):
        lag = 0.0  # rad still to turn towards the path on the way (turn_while_moving)
        if i0 == 0 and cfg.turn_while_moving:
            lag = float(wrap_angle(tangent[i0] - heading))
            heading = heading + lag
        else:
            turn_to(tangent[i0], pos[i0])
        seg = slice(i0, i1 + 1)
        s_seg = s[seg] - s[i0]
        _, duration = _arc_length_at(np.zeros(1), s_seg, v[seg], cfg.max_accel)
        tt = np.append(np.arange(cfg.dt, duration, cfg.dt), duration)
        s_t, _ = _arc_length_at(tt, s_seg, v[seg], cfg.max_accel)
        times.append(clock + tt)
        xs.append(np.interp(s_t, s_seg, pos[seg, 0]))
        ys.append(np.interp(s_t, s_seg, pos[seg, 1]))
        # The tangent of the last sample is the previous edge's: keep the piece's own heading.
        heads = heading + np.interp(s_t, s_seg[:-1], tangent[i0:i1] - tangent[i0])
        if lag:  # the spawn heading, turned into the path at the on-the-spot turn's profile
            turn_s = _turn_duration(lag, cfg)
            heads = heads - lag * (1.0 - _turn_profile(lag, turn_s, tt, cfg))
        headings.append(heads)
        clock += duration
        heading = float(heads[-1])
    return (np.concatenate(times), np.concatenate(xs), np.concatenate(ys), np.concatenate(headings))


def build_reference(
    points: np.ndarray,
    start_heading: float,
    vessel: VesselModel,
    checker: EdgeChecker | None = None,
    config: ReferenceConfig | None = None,
    max_rescales: int = 12,
    speed_cap: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Reference:
    """Time-parameterise a planned polyline (see the module docstring).

    Parameters
    ----------
    points : (P, 2) array
        Polyline, m; the last edge is the final approach.
    start_heading : float
        Heading at t = 0, rad.
    vessel : VesselModel
        Gives the inertia and damping for the feedforward force and the force limits.
    checker : EdgeChecker, optional
        Validates the corner arcs against the obstacles; without it arcs are not checked.
    config : ReferenceConfig, optional
    max_rescales : int
        Time scalings tried before giving up.
    speed_cap : callable, optional
        ``(K, 2) positions (m) -> (K,) speed limit (m/s)`` along the path, on top of the
        config's (the slow zones of :mod:`asv.expert_rules`); time scaling leaves it as is.

    Raises
    ------
    ConfigurationError
        No time scaling within ``max_rescales`` brings the feedforward within the budget.
    """
    cfg = config or ReferenceConfig()
    pieces = round_corners(points, checker, cfg)
    tau_max = vessel.tau_max
    for _ in range(max_rescales + 1):
        t_raw, x_raw, y_raw, h_raw = _timed_samples(start_heading, pieces, cfg, speed_cap)
        t_raw, unique = np.unique(t_raw, return_index=True)
        # A second of rest at each end, so derivatives start and end at zero.
        t = np.arange(0.0, t_raw[-1] + 2.0, cfg.dt)
        t_raw = t_raw + 1.0
        x = np.interp(t, t_raw, x_raw[unique])
        y = np.interp(t, t_raw, y_raw[unique])
        psi = np.interp(t, t_raw, h_raw[unique])
        # Pad with the final pose before filtering so the filter keeps the final heading.
        pad = int(4 * cfg.heading_filter_s / cfg.dt) + 1
        psi = gaussian_filter1d(
            np.concatenate([np.full(pad, psi[0]), psi, np.full(pad, psi[-1])]),
            cfg.heading_filter_s / cfg.dt,
        )[pad:-pad]
        eta = np.stack([x, y, psi], axis=1)
        eta_dot = np.gradient(eta, cfg.dt, axis=0)
        c, s = np.cos(psi), np.sin(psi)
        nu = np.stack(
            [
                c * eta_dot[:, 0] + s * eta_dot[:, 1],
                -s * eta_dot[:, 0] + c * eta_dot[:, 1],
                eta_dot[:, 2],
            ],
            axis=1,
        )
        nu_dot = np.gradient(nu, cfg.dt, axis=0)
        tau_ff = vessel.inverse_dynamics(nu, nu_dot)
        usage = float(np.max(np.abs(tau_ff) / tau_max))
        if usage <= cfg.thrust_budget:
            return Reference(t, eta, eta_dot, nu, nu_dot, tau_ff, cfg)
        scale = max(0.5, min(0.9, cfg.thrust_budget / usage))
        cfg = replace(
            cfg,
            max_speed=cfg.max_speed * scale,
            max_accel=cfg.max_accel * scale**2,
            max_lateral_accel=cfg.max_lateral_accel * scale**2,
            max_yaw_rate=cfg.max_yaw_rate * scale,
            max_yaw_accel=cfg.max_yaw_accel * scale**2,
        )
    raise ConfigurationError(
        f"reference needs {usage:.2f} of the force limits after {max_rescales} time scalings"
    )
