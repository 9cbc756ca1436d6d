"""Disturbance observer: an extended Kalman filter on the vessel model with a current and a
force bias, the estimate that makes the NMPC offset-free (:class:`mpc.controller.NmpcController`
runs it when the variant's ``[observer]`` section is enabled and predicts with its estimate).

States (11,): ``z = [x, y, psi, u, v, r, Vx, Vy, bX, bY, bN]``: the vessel state (m, rad,
m/s, rad/s), a constant, irrotational current in the world frame (m/s) and a slowly varying
force bias in the body frame (N, N, N m). The process model is the one symbolic definition of
the dynamics, :meth:`asv.vessel.VesselModel.rk4_step_function`, with the current as its
``current`` input and the bias as its ``tau_ext`` input (nothing is retyped here); the current
and the bias are random walks. The measurement is the full state ``y = [x, y, psi, u, v, r]``
with Gaussian noise; the heading's innovation is wrapped.

Each control period the caller hands the force that acted over the period just ended and the
measurement at its end (:meth:`DisturbanceObserver.update`): the filter predicts with the model
(Jacobian by CasADi's AD of the same expression) and corrects (Joseph form).

Noise covariances and time constant (:class:`ObserverConfig`)
----------------------------------------------------------
* Measurement ``R = diag(sp^2, sp^2, sh^2, sv^2, sv^2, sr^2)``: by default the suite's noise
  condition, 0.02 m, 1 deg, 0.01 m/s, 0.01 rad/s: the filter assumes sensors this noisy even
  when they are better.
* Vessel states: a small model-error noise per step (``eta_process_std`` 1e-4 m or rad,
  ``nu_process_std`` 1e-4 m/s or rad/s): the model is trusted; what it misses is the bias's job.
* Bias random walk, designed for a time constant ``T_b`` (default 5 s). A bias ``b`` enters
  ``M nu_dot = ... + b`` and ``nu`` is measured with noise of spectral density
  ``r = sv^2 dt``; the steady Kalman filter of that integrator chain (a random walk of
  intensity ``q`` through 1/M into a measured integrator) has the poles of a second-order
  Butterworth filter of natural frequency ``w0 = (q / (M^2 r))^(1/4)``, so its estimation error
  decays like ``exp(-t / T)`` with ``T = 1 / (zeta w0) = sqrt(2) / w0``. Solving for ``q``:
  ``q_i = 4 M_ii^2 sv_i^2 dt / T_b^4`` (N^2/s; per step ``q_i dt``), with ``M_ii`` the diagonal of
  M and ``sv_i`` the velocity noise of DOF i. For CyberShip II with the defaults: 2.1e-3,
  2.7e-3 N and 1.3e-4 N m per step (std).
* Current random walk, time constant ``T_c`` (default 10 s: a current changes slower than a
  bias is allowed to): near rest a current acts as the force ``d_i V_i`` with ``d_i`` the
  linear damping of surge and sway, so ``q_c = 4 M^2 sv^2 dt / (d^2 T_c^4)`` with the mean of
  surge and sway for ``M`` and ``d``.
* Initial covariance: the measurement's for the vessel states, ``initial_current_std``
  (0.2 m/s) and ``initial_bias_std`` (1 N, 1 N, 0.5 N m) for the disturbances (zero initial
  estimates).

Measured (tests/test_observer.py: CyberShip II, dt 0.1 s, an independent plant with the exact
``|.|`` and 4 RK4 sub-steps, a vessel that moves and turns, a current of (0.08, -0.05) m/s and
a bias of (0.3, -0.2, 0.05) N, N, N m, zero initial estimates). Noise-free: the largest bias
error is 44 % of its initial value at t = T_b = 5 s and 6 % at 15 s; from t = 8.3 s on the
current is within 0.01 m/s and the bias within 0.05 N (N m); after 90 s the errors are 2e-4 m/s
and 6e-4 N. With the suite's noise: from t = 20 s on the errors stay below 0.015 m/s and
0.051 N; over the last 20 s of 90 s they average 0.0018 m/s and 0.011 N. One update costs about
0.3 ms. The tests assert looser bounds (0.01 m/s and 0.05 N from 2 T_b; with noise 0.02 m/s
and 0.1 N from 2 T_c, averages below 0.005 m/s and 0.03 N over the last 20 s).

Why the offset is zero
----------------------
Offset-free MPC (Pannocchia and Rawlings 2003; Maeder, Borrelli and Morari 2009) adds as many
integrating disturbances as measured outputs, so that any steady state of the plant can be
explained by the model with some constant disturbance. Here the outputs are the six states,
but at a steady state of the closed loop the measured pose is constant, so the true velocity is
zero (``eta_dot = R(psi) nu``): the three velocity outputs carry no steady information, and
what must be explained is a pose at rest under some constant force balance. The body-frame
bias has three integrating states, one per DOF of force, as many as the outputs that are free
at a steady state, so for every plant steady state ``(y, tau)`` there is a model steady state
``z*`` with ``h(z*) = y`` (``nu = 0``, ``b = -tau - current force``). If the estimate is
stationary, the filter's fixed point is unique (its error dynamics are stable), ``z*`` is one,
so the estimate is ``z*`` and the innovation is zero: the model's pose equals the measured pose,
and an NMPC that brings the model's predicted steady pose to the target brings the vessel there.
Near rest the current and the bias both act as forces and only their sum is observable (the
split comes from motion and turning: the current is fixed in the world, the bias in the body);
the unobservable difference does not change the prediction at rest, so it does not create an
offset, but its covariance grows like ``q t`` while the vessel holds still.

Examples
--------
>>> import numpy as np
>>> from mpc.observer import DisturbanceObserver
>>> obs = DisturbanceObserver()
>>> obs.reset(np.zeros(6))
>>> estimate = obs.update(np.zeros(3), np.zeros(6))  # force over the period, measurement
>>> obs.current.shape, obs.bias.shape
((2,), (3,))
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError
from asv.vessel import CYBERSHIP_II, VesselParams, vessel_model, wrap_angle
from mpc.config import ObserverConfig

__all__ = ["NY", "NZ", "DisturbanceObserver", "ObserverConfig"]

NZ = 11  # [eta (3), nu (3), current (2), bias (3)]
NY = 6  # measured: the vessel state


class DisturbanceObserver:
    """EKF over the vessel state, a world-frame current and a body-frame force bias.

    Parameters
    ----------
    config : ObserverConfig, optional
    vessel : VesselParams
        The model the filter predicts with (the controller's, not the plant's).
    dt : float
        Control period, s: one :meth:`update` per period.
    """

    def __init__(
        self,
        config: ObserverConfig | None = None,
        vessel: VesselParams = CYBERSHIP_II,
        dt: float = 0.1,
    ) -> None:
        self.config = cfg = config or ObserverConfig()
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"observer dt must be > 0 s, got {dt!r}")
        self.dt = float(dt)
        self.model = vessel_model(vessel)
        z, tau = ca.SX.sym("z", NZ), ca.SX.sym("tau", 3)
        step = self.model.rk4_step_function(self.dt, cfg.substeps)
        z_next = ca.vertcat(step(z[:6], tau, z[6:8], z[8:11]), z[6:11])
        self._predict = ca.Function("observer_predict", [z, tau], [z_next, ca.jacobian(z_next, z)])
        # Body-frame force the disturbance estimate adds at a state: M (f(x, 0, c, b) - f(x)).
        f = self.model.continuous_function()
        added = ca.mtimes(
            ca.DM(self.model.mass_matrix()),
            (
                f(z[:6], ca.DM.zeros(3), z[6:8], z[8:11])
                - f(z[:6], ca.DM.zeros(3), ca.DM.zeros(2), ca.DM.zeros(3))
            )[3:],
        )
        self._force = ca.Function("observer_force", [z], [added])
        self.R = np.diag(self._measurement_std() ** 2)
        self.Q = np.diag(self._process_variance())
        self.H = np.hstack([np.eye(NY), np.zeros((NY, NZ - NY))])
        self.z = np.zeros(NZ)
        self.P = np.eye(NZ)
        self.innovation = np.zeros(NY)
        self.skipped = 0  # updates without a usable measurement or with a non-finite result

    # ------------------------------------------------------------------------- design
    def _measurement_std(self) -> NDArray[np.float64]:
        c = self.config
        p, h, v, r = c.position_std, c.heading_std, c.velocity_std, c.yaw_rate_std
        return np.array([p, p, h, v, v, r])

    def _process_variance(self) -> NDArray[np.float64]:
        """Per-step variances (11,) from the time constants (module docstring)."""
        c, dt = self.config, self.dt
        m = self.model.mass_diagonal()
        sv = np.array([c.velocity_std, c.velocity_std, c.yaw_rate_std])
        q_bias = 4.0 * m**2 * sv**2 * dt / c.bias_time_constant**4 * dt
        d = self.model.linear_damping_diagonal()[:2].mean()
        q_current = 4.0 * m[:2].mean() ** 2 * c.velocity_std**2 * dt
        q_current = q_current / (d**2 * c.current_time_constant**4) * dt
        return np.concatenate(
            [
                np.full(3, c.eta_process_std**2),
                np.full(3, c.nu_process_std**2),
                np.full(2, q_current),
                q_bias,
            ]
        )

    # ---------------------------------------------------------------------------- use
    def reset(self, measured: ArrayLike) -> None:
        """Start from a measured state (6,) with zero current and bias estimates."""
        y = np.asarray(measured, dtype=float).reshape(NY)
        c = self.config
        self.z = np.concatenate([y, np.zeros(5)])
        self.innovation = np.zeros(NY)
        self.skipped = 0
        self.P = np.diag(
            np.concatenate(
                [self._measurement_std() ** 2, np.full(2, c.initial_current_std**2)]
                + [np.asarray(c.initial_bias_std) ** 2]
            )
        )

    def update(self, tau: ArrayLike, measured: ArrayLike) -> NDArray[np.float64]:
        """Predict over one period under ``tau`` (3,) (N, N, N m, the force over the period that
        just ended) and correct with the measured state (6,) at its end; returns the estimate
        (11,) (a copy).

        A measurement with a NaN or infinite entry is not used (the step is a prediction only),
        and a step whose result is not finite (a state so far out that the model overflows)
        leaves the estimate as it was; both count in :attr:`skipped`.
        """
        tau = np.asarray(tau, dtype=float).reshape(3)
        y = np.asarray(measured, dtype=float).reshape(NY)
        with np.errstate(all="ignore"):  # an overflow is caught below, not warned about
            z_pred, A = self._predict(self.z, tau)
            z_pred = np.asarray(z_pred, dtype=float).reshape(NZ)
            A = np.asarray(A, dtype=float)
            P = A @ self.P @ A.T + self.Q
            innovation = np.zeros(NY)
            if np.all(np.isfinite(y)):
                innovation = y - self.H @ z_pred
                innovation[2] = wrap_angle(float(innovation[2]))
                S = self.H @ P @ self.H.T + self.R
                K = np.linalg.solve(S, self.H @ P).T  # P H^T S^-1 (S and P symmetric)
                z_pred = z_pred + K @ innovation
                I_KH = np.eye(NZ) - K @ self.H
                P = I_KH @ P @ I_KH.T + K @ self.R @ K.T
            else:
                self.skipped += 1
        if not (np.all(np.isfinite(z_pred)) and np.all(np.isfinite(P))):
            self.skipped += 1
            return self.z.copy()
        z_pred[2] = wrap_angle(float(z_pred[2]))
        self.z, self.P, self.innovation = z_pred, P, innovation
        return self.z.copy()

    @property
    def state(self) -> NDArray[np.float64]:
        """Estimated vessel state (6,)."""
        return self.z[:6].copy()

    @property
    def current(self) -> NDArray[np.float64]:
        """Estimated world-frame current [Vx, Vy] (2,), m/s."""
        return self.z[6:8].copy()

    @property
    def bias(self) -> NDArray[np.float64]:
        """Estimated body-frame force bias [bX N, bY N, bN N m] (3,)."""
        return self.z[8:11].copy()

    def prediction_disturbance(self) -> NDArray[np.float64]:
        """What the NMPC's prediction model is given (5,): ``[Vx, Vy, bX, bY, bN]``, the
        current scaled down to ``config.max_current`` and the bias clipped to the thrust
        limits (a larger bias could not be held against anyway; the bound keeps an outlier
        measurement from handing the NLP an absurd disturbance)."""
        current = self.current
        speed = float(np.hypot(*current))
        if speed > self.config.max_current:
            current *= self.config.max_current / speed
        tau_max = np.asarray(self.model.tau_max, dtype=float)
        return np.concatenate([current, np.clip(self.bias, -tau_max, tau_max)])

    def disturbance_force(self) -> NDArray[np.float64]:
        """Body-frame force (3,) the estimated current and bias add at the estimated state:
        ``M (f(x, 0, c, b) - f(x, 0, 0, 0))`` for the velocity rows of the model's ``f``."""
        return np.asarray(self._force(self.z), dtype=float).reshape(3)
