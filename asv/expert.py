"""The expert: RRT* path, time-parameterised reference, PD tracking with saturation.

Gain design (python-control, pole placement per degree of freedom). Each DOF i is linearised
about rest as m_i e'' + d_i e' = tau_i, with m_i the diagonal of M (rigid body plus added mass)
and d_i the linear damping. ``control.acker`` (Ackermann's pole placement) puts the
closed-loop poles of [[0, 1], [0, -d_i/m_i]], [[0], [1/m_i]] at the roots of
s^2 + 2 zeta wn s + wn^2, which gives Kp_i = wn^2 m_i and Kd_i = 2 zeta wn m_i - d_i.

Choices, and why:

* zeta = 0.9 on every DOF: nearly critically damped, so the vessel does not overshoot into a
  pier or the back wall of the bay (overshoot of a step is 0.15 %).
* wn = 0.8 rad/s in surge and sway, 1.0 rad/s in yaw. With feedforward of the reference's own
  inertia and damping forces the feedback only corrects small errors; these bandwidths keep
  the tracking error of a 0.3 m/s reference at centimetres, far inside the planner's safety
  margin, while 2 N of surge thrust saturates only for errors above 2 / (0.64 * 25.8) = 0.12 m
  (surge), which a feasible reference does not produce. Yaw is stiffer because heading errors
  swing the 1.26 m hull towards the piers.
* Feedforward tau_ff = M nu_dot_ref + C(nu_ref) nu_ref + D(nu_ref) nu_ref is on by default (it
  can be switched off): the reference was built to need at most 60 % of each force limit.
* Output saturation to the generalised force limits, always.

Replanning (:class:`ReplanPolicy`). When the vessel is more than ``distance`` (0.5 m) from
where its reference is, the expert plans again with RRT* (the same planner settings, 10,000
iterations) from its current pose to the same target, builds a new reference that starts
there at rest, and tracks that one. 0.5 m is four times the largest offset at which the PD
holds the vessel against a steady force within the limits (2 N in surge against Kp = 16.5 N/m
is 0.12 m, the planner's safety margin), so the nominal expert never replans and the default
dataset is unchanged; a vessel that starts moving, or force noise that cancels the expert's
thrust while its reference moves on, makes it replan.
After a replan (or a failed one: RRT* finds no path from a pose too close to an obstacle, and
the old reference is kept) the expert waits ``cooldown`` (5 s) before it replans again: a
vessel at 0.4 m/s needs about 5 s at full thrust to stop, and during that time its error to a
reference at rest grows by itself. The expert needs no integral term: see docs/expert.md
(measured steady offsets in a 0.15 m/s current and with mass and damping x1.3).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import control
import numpy as np

from asv.controllers import register
from asv.errors import ConfigurationError, PlanningFailure
from asv.harbour import Obstacle, Scenario
from asv.planner import EdgeChecker, PlannedPath, PlannerConfig, make_edge_checker, plan_path
from asv.reference import Reference, ReferenceConfig, build_reference
from asv.rules_of_the_road import box_polygon, keep_out_boxes
from asv.traffic_tracker import TrafficTracker
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams, vessel_model, wrap_angle


@dataclass(frozen=True)
class PDDesign:
    """Closed-loop natural frequencies (rad/s) and damping ratios per DOF (surge, sway, yaw)."""

    wn: tuple[float, float, float] = (0.8, 0.8, 1.0)
    zeta: tuple[float, float, float] = (0.9, 0.9, 0.9)

    def __post_init__(self) -> None:
        if len(self.wn) != 3 or len(self.zeta) != 3:
            raise ConfigurationError("wn and zeta need one value per DOF (surge, sway, yaw)")
        if min(self.wn) <= 0 or min(self.zeta) <= 0:
            raise ConfigurationError(f"wn and zeta must be positive, got {self.wn}, {self.zeta}")


@dataclass(frozen=True)
class PDGains:
    """Diagonal PD gains: tau_i = Kp_i e_i + Kd_i e_dot_i (N/m or N m/rad, N s/m or N m s/rad)."""

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]


def design_pd_gains(vessel: VesselModel, design: PDDesign | None = None) -> PDGains:
    """Pole placement per DOF on the linearised model (see the module docstring)."""
    design = design or PDDesign()
    masses, damping = vessel.mass_diagonal(), vessel.linear_damping_diagonal()
    kp, kd = [], []
    for m, d, wn, zeta in zip(masses, damping, design.wn, design.zeta, strict=True):
        a = np.array([[0.0, 1.0], [0.0, -d / m]])
        b = np.array([[0.0], [1.0 / m]])
        # The roots of s^2 + 2 zeta wn s + wn^2 (a complex pair, or real when zeta >= 1).
        poles = np.roots([1.0, 2 * zeta * wn, wn**2])
        # Ackermann's formula: exact for this single-input system, repeated poles included
        # (critical damping), where control.place refuses.
        k = np.asarray(control.acker(a, b, poles)).ravel()
        kp.append(float(k[0]))
        kd.append(float(k[1]))
    return PDGains(kp=tuple(kp), kd=tuple(kd))


class PDTracker:
    """PD tracking of a :class:`Reference` in the body frame, with feedforward and saturation.

    Errors are taken in the body frame of the current heading: position error
    e = R(psi)^T (p_ref - p), heading error wrapped to (-pi, pi], velocity error
    R(psi)^T eta_dot_ref - nu.
    """

    def __init__(self, vessel: VesselModel, gains: PDGains, feedforward: bool = True) -> None:
        self.vessel = vessel
        self.kp = np.asarray(gains.kp)
        self.kd = np.asarray(gains.kd)
        self.feedforward = feedforward

    def demand(
        self, reference: Reference, t: float, state: np.ndarray, pace: float | None = None
    ) -> np.ndarray:
        """PD plus feedforward force (3,) before saturation, for ``state`` [x, y, psi, u, v, r].

        ``pace`` (0..1) scales the reference's velocity and feedforward: a reference flown
        slower than built (the expert giving way to traffic); None flies it as built.

        A state the tracker cannot read is answered without NaN: an unknown (non-finite)
        velocity counts as zero, and without a finite pose there is nothing to track, so the
        demand is the damping of the known motion alone, -Kd nu (a brake).
        """
        state = np.asarray(state, dtype=float).reshape(6)
        nu = np.where(np.isfinite(state[3:6]), state[3:6], 0.0)
        if not np.all(np.isfinite(state[:3])):
            return -self.kd * nu
        eta_ref, eta_dot_ref, tau_ff = reference.sample(t)
        if pace is not None:
            eta_dot_ref, tau_ff = pace * eta_dot_ref, pace * tau_ff
        psi = state[2]
        c, s = math.cos(psi), math.sin(psi)
        dx, dy = eta_ref[0] - state[0], eta_ref[1] - state[1]
        err = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(eta_ref[2] - psi)])
        vel_ref = np.array(
            [
                c * eta_dot_ref[0] + s * eta_dot_ref[1],
                -s * eta_dot_ref[0] + c * eta_dot_ref[1],
                eta_dot_ref[2],
            ]
        )
        tau = self.kp * err + self.kd * (vel_ref - nu)
        if self.feedforward:
            tau = tau + tau_ff
        return tau

    def force(
        self, reference: Reference, t: float, state: np.ndarray, pace: float | None = None
    ) -> np.ndarray:
        """Saturated generalised force (3,): :meth:`demand` clipped to the force limits."""
        return self.vessel.saturate(self.demand(reference, t, state, pace))


@dataclass(frozen=True)
class ReplanPolicy:
    """When the expert plans again (see the module docstring); ``enabled=False``: never."""

    distance: float = 0.5  # m, position error to the reference that triggers a replan
    cooldown: float = 5.0  # s after a replan (or a failed one) before the next may start
    enabled: bool = True

    def __post_init__(self) -> None:
        ok = all(math.isfinite(v) for v in (self.distance, self.cooldown))
        if not ok or self.distance <= 0 or self.cooldown < 0:
            raise ConfigurationError(
                f"ReplanPolicy needs distance > 0 and cooldown >= 0 (finite), got "
                f"distance={self.distance}, cooldown={self.cooldown}"
            )


@dataclass(frozen=True)
class GiveWayPolicy:
    """How the expert gives way to traffic (docs/traffic.md, "The expert").

    Every step with traffic, the expert predicts the tracked vessels at constant velocity
    (:class:`asv.traffic_tracker.TrafficTracker`) over ``horizon_s`` (every ``step_s``) and
    compares two futures: going on along its reference, and waiting where it is. It goes on
    when that keeps ``safe_m`` from every predicted hull; else it waits if waiting does;
    else it takes the future with the larger gap. Waiting is flying the reference at a pace
    of 0 (its clock stops, the PD holds the pose); the pace moves to its target at
    ``rate_per_s``, so the vessel slows down and sets off smoothly. A vessel in the way that
    does not move on (it has moored, or it waits for the vessel in turn) would be waited for
    for ever: after ``wait_limit_s`` of waiting the expert plans again with RRT*, the vessels
    within ``around_m`` as obstacles, and goes round them.
    """

    horizon_s: float = 8.0
    step_s: float = 0.5
    safe_m: float = 0.6
    rate_per_s: float = 0.5
    wait_limit_s: float = 15.0
    around_m: float = 6.0
    enabled: bool = True

    def __post_init__(self) -> None:
        values = (self.horizon_s, self.step_s, self.safe_m, self.rate_per_s, self.wait_limit_s)
        if not all(math.isfinite(v) and v > 0 for v in values) or self.step_s > self.horizon_s:
            raise ConfigurationError(
                f"GiveWayPolicy needs positive finite values and step_s <= horizon_s, got {self}"
            )


#: The seed of replan n of a scenario: ``SeedSequence([scenario seed, REPLAN_STREAM, n])``.
REPLAN_STREAM = 4


def replan_seed(scenario_seed: int, n: int) -> int:
    """RRT*'s seed for the ``n``-th replan (n >= 1) in the scenario of ``scenario_seed``."""
    seq = np.random.SeedSequence([int(scenario_seed), REPLAN_STREAM, int(n)])
    return int(seq.generate_state(1, dtype=np.uint32)[0])


@dataclass
class ExpertDiagnostics:
    """What the expert did in its last episode (filled by ``reset`` and ``act``)."""

    plan: PlannedPath | None = None  # the plan being tracked (the latest replan's)
    reference: Reference | None = None  # the reference being tracked
    plan_seconds: float = 0.0  # wall time of planning and reference building, replans included
    reference_start: float = 0.0  # s, episode time at which the reference's t = 0 is
    replan_times: list[float] = field(default_factory=list)  # s, successful replans
    failed_replan_times: list[float] = field(default_factory=list)  # s, RRT* found no path
    give_way_s: float = 0.0  # s of reference time given up to traffic: integral of 1 - pace
    evasions: list[float] = field(default_factory=list)  # s, steps off a vessel's track


class RrtStarPdExpert:
    """The expert controller: RRT* plan at ``reset``, PD tracking of its reference in ``act``.

    Implements the simulator's controller protocol (``reset(scenario)``,
    ``act(t, state) -> tau``, ``planned_path``).
    """

    name = "expert"

    def __init__(
        self,
        vessel: VesselParams = CYBERSHIP_II,
        planner: PlannerConfig | None = None,
        reference: ReferenceConfig | None = None,
        design: PDDesign | None = None,
        feedforward: bool = True,
        replan: ReplanPolicy | None = None,
        give_way: GiveWayPolicy | None = None,
    ) -> None:
        self.model = vessel_model(vessel)
        self.give_way = give_way or GiveWayPolicy()
        self.traffic = TrafficTracker()
        self.planner_config = planner or PlannerConfig()
        self.reference_config = reference or ReferenceConfig()
        self.replan = replan or ReplanPolicy()
        self.gains = design_pd_gains(self.model, design)
        self.tracker = PDTracker(self.model, self.gains, feedforward)
        self.diagnostics = ExpertDiagnostics()
        self._scenario: Scenario | None = None
        self._checker: EdgeChecker | None = None
        self._initial_path: np.ndarray | None = None
        self._last_attempt = -math.inf

    def reset(self, scenario: Scenario) -> None:
        """Plan for ``scenario``; raises :class:`~asv.planner.PlanningFailure` if RRT* fails.

        The reference starts at the spawn pose at rest, whatever the vessel's initial velocity:
        the PD brakes a vessel that starts moving, and a replan follows if it drifts beyond
        :attr:`ReplanPolicy.distance`.
        """
        t0 = time.perf_counter()
        checker = self._make_checker(scenario)
        plan = self._plan(scenario, checker)
        reference = self._reference(plan.points, scenario.spawn[2], checker)
        self._scenario, self._checker = scenario, checker
        self._initial_path = plan.points
        self._last_attempt = -math.inf
        self.traffic.reset()
        # Reference time while traffic is seen (None: the episode's time, as without traffic).
        self._ref_clock: float | None = None
        self._evading: int | None = None  # the track being evaded (GiveWayPolicy)
        self._wait_start: float | None = None  # when the current wait for traffic began
        self._pace, self._last_t = 1.0, None
        self.diagnostics = ExpertDiagnostics(
            plan=plan, reference=reference, plan_seconds=time.perf_counter() - t0
        )

    # The three steps of a plan, one method each, so that a variant of the expert
    # (asv.expert_rules) changes one step and keeps the rest, replans included.
    def _make_checker(self, scenario: Scenario) -> EdgeChecker:
        """The edge checker RRT* and the corner arcs are validated against."""
        return make_edge_checker(scenario, self.planner_config)

    def _plan(self, scenario: Scenario, checker: EdgeChecker) -> PlannedPath:
        """RRT* from ``scenario``'s spawn to its target (path length objective)."""
        return plan_path(scenario, self.planner_config, checker)

    def _reference(self, points: np.ndarray, heading: float, checker: EdgeChecker) -> Reference:
        """The time-parameterised reference along ``points`` from ``heading`` at rest."""
        return build_reference(points, heading, self.model, checker, self.reference_config)

    @property
    def planned_path(self) -> np.ndarray | None:
        """The path planned at ``reset`` (replans are in :attr:`diagnostics`)."""
        return self._initial_path

    def observe_traffic(self, obs) -> None:
        """Take the step's :class:`asv.traffic.TrafficObservation`: from now on the reference
        is flown at the pace that gives way (:class:`GiveWayPolicy`)."""
        self.traffic.update(obs)
        if self._ref_clock is None and self.give_way.enabled:
            self._ref_clock = float(obs.t) - self.diagnostics.reference_start

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        diag = self.diagnostics
        if diag.reference is None:
            raise RuntimeError("act() before reset()")
        state = np.asarray(state, dtype=float).reshape(6)
        pace = None
        if self._ref_clock is not None:
            self._keep_pace(t, state)
            pace = self._pace
        if self._evading is not None:
            if self._passed(t, state):
                self._evading = None
                self._replan(t, state)
        elif self.replan.enabled and self._off_reference(t, state):
            self._replan(t, state)
        return self.tracker.force(diag.reference, self._ref_time(t), state, pace)

    def _ref_time(self, t: float) -> float:
        """Where on its reference the expert is at episode time ``t``."""
        if self._ref_clock is None:
            return t - self.diagnostics.reference_start
        return self._ref_clock

    def _keep_pace(self, t: float, state: np.ndarray) -> None:
        """Advance the reference clock at the pace of the last step, then steer the pace
        towards going on or waiting (:class:`GiveWayPolicy`)."""
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        self._ref_clock += self._pace * dt
        self.diagnostics.give_way_s += (1.0 - self._pace) * dt
        if not np.all(np.isfinite(state[:3])):
            return
        policy = self.give_way
        target = 1.0
        if self._evading is None:
            go = self._predicted_gap(t, state, go=True)
            if go < policy.safe_m:
                wait = self._predicted_gap(t, state, go=False)
                if wait >= policy.safe_m:
                    target = 0.0
                elif not self._evade(t, state):
                    target = 0.0 if wait > go else 1.0
        step = policy.rate_per_s * max(dt, 1e-9)
        self._pace = float(np.clip(target, self._pace - step, self._pace + step))
        if target > 0.0 or self._wait_start is None:
            self._wait_start = None if target > 0.0 else t
        elif t - self._wait_start >= policy.wait_limit_s and t - self._last_attempt >= 1.0:
            self._wait_start = t
            self._replan(t, state, around=True)

    def _evade(self, t: float, state: np.ndarray) -> bool:
        """Neither going on nor waiting keeps clear: step sideways off the track of the
        nearest tracked vessel, at full thrust (a held pose), to its far side or, head-on,
        to starboard. True when an evasion began (the step's straight line is clear)."""
        tracks = self.traffic.tracks
        key = min(tracks, key=lambda k: math.dist(tracks[k].position, state[:2]))
        track = tracks[key]
        speed = float(np.hypot(*track.velocity))
        d = (
            track.velocity / speed
            if speed > 0.02
            else np.array([math.cos(track.heading), math.sin(track.heading)])
        )
        n = np.array([-d[1], d[0]])
        rel = float(n @ (state[:2] - track.position))
        starboard = np.array([math.sin(state[2]), -math.cos(state[2])])  # the hull's right
        head_on = float(d @ np.array([math.cos(state[2]), math.sin(state[2])])) < -0.9
        side = float(np.sign(n @ starboard if head_on or abs(rel) < 0.1 else rel)) or 1.0
        clear = 0.5 * track.size[1] + 0.5 * self._scenario.vessel_length + self.give_way.safe_m
        for s in (side, -side):
            goal = state[:2] + n * (s * clear - rel)
            if self._checker.edge_valid(state[0], state[1], goal[0], goal[1]):
                self._hold(t, (float(goal[0]), float(goal[1]), float(state[2])))
                self._evading = key
                return True
        return False

    def _hold(self, t: float, pose: tuple[float, float, float]) -> None:
        """Track ``pose`` at rest from ``t`` (a reference of one pose)."""
        eta = np.array([pose, pose], dtype=float)
        zeros = np.zeros((2, 3))
        diag = self.diagnostics
        diag.reference = Reference(
            t=np.array([0.0, 1.0]), eta=eta, eta_dot=zeros, nu=zeros, nu_dot=zeros,
            tau_ff=zeros, config=self.reference_config,
        )  # fmt: skip
        diag.reference_start, self._ref_clock = float(t), 0.0
        diag.evasions.append(float(t))

    def _passed(self, t: float, state: np.ndarray) -> bool:
        """The vessel evaded has gone by (or left), and waiting here keeps clear."""
        track = self.traffic.tracks.get(self._evading)
        if track is not None and t - self.diagnostics.reference_start < 30.0:
            speed = float(np.hypot(*track.velocity))
            if speed > 0.02:
                ahead = float((state[:2] - track.position) @ track.velocity) / speed
                if ahead > -(0.5 * track.size[0] + self._scenario.vessel_length):
                    return False
        return self._predicted_gap(t, state, go=False) >= self.give_way.safe_m

    def _predicted_gap(self, t: float, state: np.ndarray, go: bool) -> float:
        """Least predicted distance (m) from the hull to the tracked traffic over the policy's
        horizon, going on along the reference (``go``) or waiting at ``state``."""
        tracks = self.traffic.tracks
        if not tracks:
            return math.inf
        policy, sc, ref = self.give_way, self._scenario, self.diagnostics.reference
        lead = np.arange(policy.step_s, policy.horizon_s + 1e-9, policy.step_s)
        # The vessels' boxes grown by the rules of the road (asv.rules_of_the_road): a vessel
        # crossing from starboard is passed astern, a head-on one port to port.
        # The course: where the reference goes over the next second (also while waiting).
        course = ref.sample(self._ref_clock + 1.0)[0][:2] - ref.sample(self._ref_clock)[0][:2]
        # Classified afresh each step, not latched as the NMPC's: with the latch the expert
        # ran into a stopped vessel that it had met crossing (varied test 36: its step aside
        # starts from inside the grown box; without the latch it docks or times out there).
        boxes = keep_out_boxes(self.traffic, state[:2], course, t + lead, latch=False)
        best = math.inf
        for i, s in enumerate(lead):
            pose = ref.sample(self._ref_clock + s)[0] if go else state[:3]
            foot = sc.footprint(pose)
            for box in boxes[i]:
                best = min(best, float(foot.distance(box_polygon(box))))
        return best

    def _vessels_near(self, t: float, state: np.ndarray) -> tuple[Obstacle, ...]:
        """The tracked vessels within :attr:`GiveWayPolicy.around_m` now, as obstacles."""
        boxes = self.traffic.predict([t])[0]
        return tuple(
            Obstacle("anchored", box_polygon(b))
            for b in boxes
            if math.dist(b[:2], state[:2]) <= self.give_way.around_m
        )

    def _off_reference(self, t: float, state: np.ndarray) -> bool:
        """Farther than the policy's distance from the reference, and out of the cooldown."""
        if t - self._last_attempt < self.replan.cooldown or not np.all(np.isfinite(state[:3])):
            return False
        diag = self.diagnostics
        eta_ref, _, _ = diag.reference.sample(self._ref_time(t))
        return math.hypot(eta_ref[0] - state[0], eta_ref[1] - state[1]) > self.replan.distance

    def _replan(self, t: float, state: np.ndarray, around: bool = False) -> None:
        """RRT* from the current pose to the same target; on failure keep the old reference.
        ``around``: the tracked vessels within :attr:`GiveWayPolicy.around_m` are obstacles of
        this plan (only of this one: they move on)."""
        diag = self.diagnostics
        self._last_attempt = t
        n = len(diag.replan_times) + len(diag.failed_replan_times) + 1
        here = dataclasses.replace(
            self._scenario,
            spawn=(float(state[0]), float(state[1]), float(wrap_angle(state[2]))),
            seed=replan_seed(self._scenario.seed, n),
        )
        t0 = time.perf_counter()
        checker = self._checker
        try:
            if around:
                here = dataclasses.replace(
                    here, obstacles=here.obstacles + self._vessels_near(t, state)
                )
                checker = self._make_checker(here)
            plan = self._plan(here, checker)
        except PlanningFailure:
            diag.failed_replan_times.append(float(t))
            diag.plan_seconds += time.perf_counter() - t0
            return
        diag.reference = self._reference(plan.points, here.spawn[2], checker)
        diag.plan, diag.reference_start = plan, float(t)
        if self._ref_clock is not None:
            self._ref_clock = 0.0
        diag.replan_times.append(float(t))
        diag.plan_seconds += time.perf_counter() - t0


@register("expert")
def _build_expert(**options) -> RrtStarPdExpert:
    """The paper's expert: OMPL RRT* (10,000 iterations) tracked by a PD controller.

    The registry's ``expert``, with default settings (options go to :class:`RrtStarPdExpert`).
    """
    options.pop("model", None)  # the expert needs no reward model
    return RrtStarPdExpert(**options)
