"""The NMPC's prediction model: the vessel's dynamics, discretised for the horizon.

The discrete-time model is :meth:`asv.vessel.VesselModel.rk4_step_function`, i.e. generated
from the one symbolic definition of the dynamics that the simulator also integrates; nothing
here restates an equation of motion. The MPC knows the vessel's parameters but not what the
plant adds on purpose (thruster lag, current, gusts). What it can know of them comes from the
disturbance observer (:mod:`mpc.observer`): the NLP parameter ``disturbance`` (5,) = [world
current Vx, Vy (m/s), body force bias X, Y (N), N (N m)], held constant over the horizon and
fed to the same model's ``current`` and ``tau_ext`` inputs (zero without an observer: calm
water). Unlike the simulator's step, the prediction never wraps psi, so a predicted heading is
continuous.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError
from asv.vessel import CYBERSHIP_II, VesselModel, VesselParams

__all__ = ["NDIST", "NU", "NX", "PredictionModel"]

NX = 6  # state [x m, y m, psi rad, u m/s, v m/s, r rad/s]
NU = 3  # control [X N, Y N, N N m]
NDIST = 5  # disturbance [Vx m/s, Vy m/s (world current), bX N, bY N, bN N m (body force bias)]


class PredictionModel:
    """RK4 discretisation of the vessel model for the MPC.

    Parameters
    ----------
    vessel : VesselParams
        Vessel parameters (CyberShip II by default); the same object the plant is built from.
    dt : float
        Prediction step, s (> 0); the control is held constant over it.
    substeps : int
        RK4 sub-steps per prediction step (>= 1).

    Attributes
    ----------
    F : casadi.Function
        ``F(x[6], tau[3], d[5]) -> x_next[6]`` (SX) under the disturbance
        ``d = [Vx, Vy, bX, bY, bN]`` (world current m/s, body force bias N, N, N m); zeros
        are calm water without an external force.
    tau_max : ndarray (3,)
        Force limits [X N, Y N, N N m].
    """

    def __init__(self, vessel: VesselParams = CYBERSHIP_II, dt: float = 0.2, substeps: int = 1):
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"prediction dt must be a positive number of s, got {dt!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ConfigurationError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.vessel = VesselModel(vessel)
        self.dt = float(dt)
        self.substeps = int(substeps)
        full = self.vessel.rk4_step_function(self.dt, self.substeps)
        x, tau, d = ca.SX.sym("x", NX), ca.SX.sym("tau", NU), ca.SX.sym("d", NDIST)
        # The current and the force bias go into the model's own current and external-force
        # inputs. Calling the SX Function on SX symbols inlines its graph, so the NLP stays one
        # flat SX expression.
        x_next = full(x, tau, d[:2], d[2:])
        self.F = ca.Function(
            "F_mpc", [x, tau, d], [x_next], ["x", "tau", "disturbance"], ["x_next"]
        )
        self.tau_max = self.vessel.tau_max

    def __repr__(self) -> str:
        return f"PredictionModel(dt={self.dt}, substeps={self.substeps})"

    def step(
        self, x: ArrayLike, tau: ArrayLike, disturbance: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """One prediction step, numerically: (6,) state after ``dt`` (psi not wrapped) under
        ``disturbance`` (5,) (default: none)."""
        d = np.zeros(NDIST) if disturbance is None else np.asarray(disturbance, float)
        return np.asarray(self.F(np.asarray(x, float), np.asarray(tau, float), d)).reshape(NX)

    def rollout(
        self, x0: ArrayLike, taus: ArrayLike, disturbance: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """States (K+1, 6) from ``x0`` under controls ``taus`` (K, 3) and a constant
        ``disturbance`` (5,) (default: none)."""
        taus = np.asarray(taus, dtype=float).reshape(-1, NU)
        out = [np.asarray(x0, dtype=float).reshape(NX)]
        for tau in taus:
            out.append(self.step(out[-1], tau, disturbance))
        return np.array(out)
