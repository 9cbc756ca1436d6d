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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import control
import numpy as np

from asv.controllers import register
from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.planner import PlannedPath, PlannerConfig, make_edge_checker, plan_path
from asv.reference import Reference, ReferenceConfig, build_reference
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

    def demand(self, reference: Reference, t: float, state: np.ndarray) -> np.ndarray:
        """PD plus feedforward force (3,) before saturation, for ``state`` [x, y, psi, u, v, r].

        A state the tracker cannot read is answered without NaN: an unknown (non-finite)
        velocity counts as zero, and without a finite pose there is nothing to track, so the
        demand is the damping of the known motion alone, -Kd nu (a brake).
        """
        state = np.asarray(state, dtype=float).reshape(6)
        nu = np.where(np.isfinite(state[3:6]), state[3:6], 0.0)
        if not np.all(np.isfinite(state[:3])):
            return -self.kd * nu
        eta_ref, eta_dot_ref, tau_ff = reference.sample(t)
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

    def force(self, reference: Reference, t: float, state: np.ndarray) -> np.ndarray:
        """Saturated generalised force (3,): :meth:`demand` clipped to the force limits."""
        return self.vessel.saturate(self.demand(reference, t, state))


@dataclass
class ExpertDiagnostics:
    """What the expert did in its last episode (filled by ``reset`` and ``act``)."""

    plan: PlannedPath | None = None
    reference: Reference | None = None
    plan_seconds: float = 0.0  # wall time of planning and reference building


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
    ) -> None:
        self.model = vessel_model(vessel)
        self.planner_config = planner or PlannerConfig()
        self.reference_config = reference or ReferenceConfig()
        self.gains = design_pd_gains(self.model, design)
        self.tracker = PDTracker(self.model, self.gains, feedforward)
        self.diagnostics = ExpertDiagnostics()

    def reset(self, scenario: Scenario) -> None:
        """Plan for ``scenario``; raises :class:`~asv.planner.PlanningFailure` if RRT* fails."""
        t0 = time.perf_counter()
        checker = make_edge_checker(scenario, self.planner_config)
        plan = plan_path(scenario, self.planner_config, checker)
        reference = build_reference(
            plan.points, scenario.spawn[2], self.model, checker, self.reference_config
        )
        self.diagnostics = ExpertDiagnostics(
            plan=plan, reference=reference, plan_seconds=time.perf_counter() - t0
        )

    @property
    def planned_path(self) -> np.ndarray | None:
        plan = self.diagnostics.plan
        return None if plan is None else plan.points

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        ref = self.diagnostics.reference
        if ref is None:
            raise RuntimeError("act() before reset()")
        return self.tracker.force(ref, t, state)


@register("expert")
def _build_expert(**options) -> RrtStarPdExpert:
    """The registry's ``expert``: RRT*+PD with default settings (options go to the class)."""
    options.pop("model", None)  # the expert needs no reward model
    return RrtStarPdExpert(**options)
