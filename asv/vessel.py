"""Three-degree-of-freedom model of a fully actuated surface vessel (Fossen).

The model is

    M nu_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + tau_ext,      eta_dot = R(psi) nu,

with ``eta = [x, y, psi]`` (world frame: x east, y north, psi from the x axis, counter-clockwise,
rad), ``nu = [u, v, r]`` (body surge, sway in m/s, yaw rate in rad/s) and ``nu_r`` the velocity
relative to the water (equal to ``nu`` without current). The state vector is
``x = [x, y, psi, u, v, r]`` (6,) and the input ``tau = [X, Y, N]`` (3,) in N, N, N m.

The dynamics are written once, symbolically in CasADi (:meth:`VesselModel.xdot_expr`); the
continuous-time Function, the RK4 step used by the MPC and the numeric :meth:`VesselModel.step`
used by the simulator and the dataset generator are all built from that one expression, so the
controller's prediction model and the simulated plant cannot drift apart.

Default parameters are those of CyberShip II, a 1:70 model of a supply ship (Skjetne, Smogeli and
Fossen 2004; Fossen 2011, Handbook of Marine Craft Hydrodynamics and Motion Control, Table 9.2).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asv.errors import ConfigurationError

__all__ = [
    "CYBERSHIP_II",
    "DEFAULT_ABS_EPS",
    "VesselModel",
    "VesselParams",
    "angle_near",
    "lag_thrust",
    "wrap_angle",
]

#: Default smoothing of ``|.|`` in the damping terms, in the unit of the argument (m/s or rad/s).
#: ``a |a|`` has a second derivative that jumps from -2 to 2 at ``a = 0``; with the smooth form it
#: changes continuously over a band of width ~eps, which Newton-type solvers (IPOPT) handle. At
#: 1e-3 the damping force changes by at most ``|Y_|v|v| v eps|`` (~ 4e-2 v N, the largest term)
#: and the top speed by ~1e-7 m/s.
DEFAULT_ABS_EPS = 1e-3


@dataclass(frozen=True)
class VesselParams:
    """Physical parameters of a 3-DOF surface vessel; defaults are CyberShip II.

    Hydrodynamic derivatives follow the SNAME notation and sign convention of Skjetne et al.
    (2004): added-mass derivatives and most damping derivatives are negative numbers, and
    the damping matrix is built as ``d11 = -X_u - X_uu |u| - X_uuu u^2`` etc. A different vessel
    is simply another instance.

    Raises
    ------
    asv.errors.ConfigurationError
        (a ``ValueError``) if a mass, inertia, dimension or force limit is not positive, a value
        is not finite, the time constant is negative or the mass matrix is not positive definite.
    """

    # Rigid body.
    m: float = 23.8  # mass, kg
    Iz: float = 1.76  # yaw moment of inertia about the body origin (CO), kg m^2
    xg: float = 0.046  # longitudinal position of the centre of gravity ahead of CO, m
    # Added-mass derivatives: M_A = -[[X_udot, 0, 0], [0, Y_vdot, Y_rdot], [0, N_vdot, N_rdot]].
    X_udot: float = -2.0  # kg
    Y_vdot: float = -10.0  # kg
    Y_rdot: float = 0.0  # kg m
    N_vdot: float = 0.0  # kg m
    N_rdot: float = -1.0  # kg m^2
    # Surge damping.
    X_u: float = -0.72253  # kg/s
    X_uu: float = -1.32742  # X_|u|u, kg/m
    X_uuu: float = -5.86643  # kg s/m^2
    # Sway damping.
    Y_v: float = -0.88965  # kg/s
    Y_vv: float = -36.47287  # Y_|v|v, kg/m
    Y_rv: float = -0.805  # Y_|r|v, kg
    Y_r: float = -7.25  # kg m/s
    Y_vr: float = -0.845  # Y_|v|r, kg
    Y_rr: float = -3.45  # Y_|r|r, kg m
    # Yaw damping.
    N_v: float = 0.0313  # kg m/s
    N_vv: float = 3.95645  # N_|v|v, kg
    N_rv: float = 0.13  # N_|r|v, kg m
    N_r: float = -1.9  # kg m^2/s
    N_vr: float = 0.08  # N_|v|r, kg m
    N_rr: float = -0.75  # N_|r|r, kg m^2
    # Geometry (used for footprints and collision checks, not by the dynamics).
    length: float = 1.255  # length overall, m
    beam: float = 0.29  # beam, m
    # Actuation.
    tau_max: tuple[float, float, float] = (2.0, 1.5, 1.5)  # limits on |X| N, |Y| N, |N| N m
    # First-order thruster lag, s; 0.0 means none. Applied by the simulator only, never by the
    # MPC prediction model (see lag_thrust).
    thrust_time_constant: float = 0.0

    def __post_init__(self) -> None:
        # tau_max may arrive as a list or numpy array; store an immutable tuple of floats so the
        # instance stays hashable and frozen in spirit.
        try:
            tau_max = tuple(float(t) for t in self.tau_max)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"tau_max must be 3 numbers, got {self.tau_max!r}") from exc
        if len(tau_max) != 3:
            raise ConfigurationError(f"tau_max must have 3 entries, got {self.tau_max!r}")
        object.__setattr__(self, "tau_max", tau_max)

        for f in fields(self):
            if f.name == "tau_max":
                continue
            value = getattr(self, f.name)
            is_number = isinstance(value, int | float | np.floating | np.integer)
            if isinstance(value, bool) or not is_number or not math.isfinite(value):
                raise ConfigurationError(
                    f"VesselParams.{f.name} must be a finite number: {value!r}"
                )
        for name in ("m", "Iz", "length", "beam"):
            value = getattr(self, name)
            if value <= 0.0:
                raise ConfigurationError(f"VesselParams.{name} must be positive, got {value!r}")
        for i, t in enumerate(tau_max):
            if not (math.isfinite(t) and t > 0.0):
                raise ConfigurationError(f"VesselParams.tau_max[{i}] must be positive, got {t!r}")
        if self.thrust_time_constant < 0.0:
            raise ConfigurationError(
                f"VesselParams.thrust_time_constant must be >= 0, got {self.thrust_time_constant!r}"
            )
        # A vessel whose inertia matrix is not positive definite has no physical meaning and
        # would make M^-1 in the dynamics blow up; catch it here rather than as NaNs later.
        M = self.mass_matrix()
        eig_min = float(np.linalg.eigvalsh(0.5 * (M + M.T)).min())
        if eig_min <= 0.0:
            raise ConfigurationError(
                f"mass matrix M = M_RB + M_A is not positive definite (min eigenvalue {eig_min!r})"
            )

    def mass_matrix(self) -> NDArray[np.float64]:
        """Return ``M = M_RB + M_A`` (3, 3) in kg, kg m, kg m^2.

        ``M_RB = [[m, 0, 0], [0, m, m xg], [0, m xg, Iz]]`` (Fossen) and
        ``M_A = -[[X_udot, 0, 0], [0, Y_vdot, Y_rdot], [0, N_vdot, N_rdot]]``.
        """
        m, xg = self.m, self.xg
        M_RB = np.array([[m, 0.0, 0.0], [0.0, m, m * xg], [0.0, m * xg, self.Iz]])
        M_A = -np.array(
            [
                [self.X_udot, 0.0, 0.0],
                [0.0, self.Y_vdot, self.Y_rdot],
                [0.0, self.N_vdot, self.N_rdot],
            ]
        )
        return M_RB + M_A


#: The default vessel (CyberShip II).
CYBERSHIP_II = VesselParams()


def angle_near(angle: float, reference: float) -> float:
    """``angle + 2 pi k`` (rad) nearest ``reference``: a measured heading made continuous
    with a plan or a path (the plant wraps it to (-pi, pi], predictions never do)."""
    return angle + 2 * math.pi * round((reference - angle) / (2 * math.pi))


def wrap_angle(angle: Any) -> Any:
    """Wrap an angle (rad, scalar or array) to the interval (-pi, pi].

    ``pi - ((pi - a) mod 2 pi)`` maps pi to pi and -pi to pi; the final correction catches the
    rounding case where the modulo returns exactly 2 pi.
    """
    if isinstance(angle, float | int):
        w = math.pi - ((math.pi - angle) % (2.0 * math.pi))
        return w + 2.0 * math.pi if w <= -math.pi else w
    w = np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), 2.0 * np.pi)
    return np.where(w <= -np.pi, w + 2.0 * np.pi, w)


def lag_thrust(
    tau_actual: ArrayLike, tau_cmd: ArrayLike, dt: float, time_constant: float
) -> NDArray[np.float64]:
    """Advance a first-order thruster lag exactly over one step of a constant command.

    Solves ``T d(tau)/dt = tau_cmd - tau`` with ``tau_cmd`` held over ``dt``:
    ``tau(dt) = tau_cmd + (tau_actual - tau_cmd) exp(-dt / T)``. The exact solution (rather
    than an Euler step) is stable for any ``dt / T``.

    Parameters
    ----------
    tau_actual : array_like, shape (3,) or (..., 3)
        Force currently produced, [X N, Y N, N N m].
    tau_cmd : array_like, same shape
        Commanded force, held constant over the step.
    dt : float
        Step length, s (>= 0).
    time_constant : float
        Lag time constant T, s. ``T == 0`` means no lag and returns ``tau_cmd``.

    Returns
    -------
    numpy.ndarray, float64, broadcast shape of the inputs
        Force produced at the end of the step.
    """
    if time_constant < 0.0 or dt < 0.0:
        raise ConfigurationError(
            f"lag_thrust needs dt >= 0 and time_constant >= 0, got dt={dt!r}, "
            f"time_constant={time_constant!r}"
        )
    cmd = np.asarray(tau_cmd, dtype=np.float64)
    if time_constant == 0.0:
        return np.array(np.broadcast_to(cmd, np.broadcast_shapes(cmd.shape, np.shape(tau_actual))))
    act = np.asarray(tau_actual, dtype=np.float64)
    return cmd + (act - cmd) * math.exp(-dt / time_constant)


class _NumericStepper:
    """One RK4 step Function bound to preallocated float64 buffers.

    CasADi's ordinary Python call converts every argument to a DM and allocates the result,
    which costs 50-150 us per call on the project machines; ``Function.buffer()`` evaluates
    the compiled SX graph directly on caller-owned memory in well under a microsecond. Not
    thread-safe (one set of buffers per model and step size); processes are fine.
    """

    __slots__ = ("x", "tau", "current", "tau_ext", "out", "_fb", "_eval", "_F")

    def __init__(self, F: ca.Function) -> None:
        self._F = F
        self.x = np.zeros(6)
        self.tau = np.zeros(3)
        self.current = np.zeros(2)
        self.tau_ext = np.zeros(3)
        self.out = np.zeros(6)
        try:
            fb, evaluate = F.buffer()
        except (AttributeError, RuntimeError, NotImplementedError):  # older CasADi
            self._fb = None
            self._eval = None
            return
        for i, buf in enumerate((self.x, self.tau, self.current, self.tau_ext)):
            fb.set_arg(i, memoryview(buf))
        fb.set_res(0, memoryview(self.out))
        self._fb = fb  # keeps the work vectors alive
        self._eval = evaluate

    def __call__(self) -> NDArray[np.float64]:
        if self._eval is not None:
            self._eval()
            return self.out.copy()
        res = self._F(self.x, self.tau, self.current, self.tau_ext)
        return np.asarray(res, dtype=np.float64).reshape(6)


class VesselModel:
    """Fully actuated 3-DOF vessel dynamics built from a :class:`VesselParams`.

    Parameters
    ----------
    params : VesselParams, optional
        Vessel parameters; CyberShip II by default.
    abs_eps : float, optional
        Smoothing of the absolute values in the nonlinear damping, in the unit of the argument
        (m/s, rad/s). ``|a|`` is replaced by ``sqrt(a^2 + abs_eps^2)``: the MPC differentiates
        this model twice with IPOPT, and the exact ``|a|`` has a kink at 0 (undefined second
        derivative, and CasADi's derivative of ``fabs`` at 0 is a jump) right where a docking
        vessel spends its final seconds. ``abs_eps = 0`` uses the exact ``fabs`` (for reference
        simulations only). The same smoothing is used everywhere in this class, so the numeric
        helpers, :meth:`step` and the symbolic expressions agree exactly.

    Notes
    -----
    CyberShip II's published damping is not dissipative in every direction: at low speed the
    symmetric part of D(nu) is indefinite (eigenvalues about -2.2, 0.7, 5.1 at nu = 0, driven
    by the large cross term Y_r = -7.25). Since C(nu) is skew-symmetric, the kinetic energy
    ``0.5 nu^T M nu`` changes at rate ``-nu^T D(nu) nu``, so during an unforced coast with
    opposite-signed sway and yaw it can grow briefly (by ~1e-4 J) before decaying; the coast
    itself is asymptotically stable. Do not use the kinetic energy as a Lyapunov function.

    Instances are picklable (CasADi objects are rebuilt in the receiving process), so a model
    can be handed to multiprocessing workers.
    """

    def __init__(self, params: VesselParams = CYBERSHIP_II, abs_eps: float = DEFAULT_ABS_EPS):
        if not isinstance(params, VesselParams):
            raise ConfigurationError(f"params must be a VesselParams, got {type(params).__name__}")
        if not (math.isfinite(abs_eps) and abs_eps >= 0.0):
            raise ConfigurationError(f"abs_eps must be a finite number >= 0, got {abs_eps!r}")
        self.params = params
        self.abs_eps = float(abs_eps)
        self._M = params.mass_matrix()
        self._M_inv = np.linalg.inv(self._M)
        self._tau_max = np.array(params.tau_max, dtype=np.float64)
        self._f: ca.Function | None = None
        self._rk4_cache: dict[tuple[float, int], ca.Function] = {}
        self._steppers: dict[tuple[float, int], _NumericStepper] = {}
        nu = ca.SX.sym("nu", 3)
        nu_dot = ca.SX.sym("nu_dot", 3)
        self._C_fun = ca.Function("C", [nu], [self._coriolis_expr(nu)])
        self._D_fun = ca.Function("D", [nu], [self._damping_expr(nu)])
        hydro = ca.mtimes(self._coriolis_expr(nu) + self._damping_expr(nu), nu)
        self._inv_fun = ca.Function(
            "inverse_dynamics", [nu, nu_dot], [ca.mtimes(ca.DM(self._M), nu_dot) + hydro]
        )

    # ----------------------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        return {"params": self.params, "abs_eps": self.abs_eps}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["params"], state["abs_eps"])  # type: ignore[misc]

    def __repr__(self) -> str:
        return f"VesselModel(params={self.params!r}, abs_eps={self.abs_eps!r})"

    # ------------------------------------------------------------------- symbolic building blocks
    def _abs(self, a: Any) -> Any:
        """Smooth absolute value ``sqrt(a^2 + eps^2)`` (exact ``fabs`` when eps = 0)."""
        if self.abs_eps == 0.0:
            return ca.fabs(a)
        return ca.sqrt(a * a + self.abs_eps**2)

    def _coriolis_expr(self, nu: Any) -> Any:
        """C(nu) (3, 3) from M as in Fossen's ``m2c`` (3-DOF), skew-symmetric by construction."""
        M = self._M
        # m2c uses the symmetric part of M; CyberShip II's M is symmetric already (Y_rdot =
        # N_vdot = 0), but another vessel's added-mass matrix need not be.
        M23 = 0.5 * (M[1, 2] + M[2, 1])
        u, v, r = nu[0], nu[1], nu[2]
        c13 = -M[1, 1] * v - M23 * r
        c23 = M[0, 0] * u
        zero = 0 * u  # a symbolic zero of the argument's type (SX or MX)
        return ca.vertcat(
            ca.horzcat(zero, zero, c13),
            ca.horzcat(zero, zero, c23),
            ca.horzcat(-c13, -c23, zero),
        )

    def _damping_expr(self, nu: Any) -> Any:
        """Nonlinear damping matrix D(nu) (3, 3) of CyberShip II (Skjetne et al. 2004)."""
        p = self.params
        u, v, r = nu[0], nu[1], nu[2]
        au, av, ar = self._abs(u), self._abs(v), self._abs(r)
        d11 = -p.X_u - p.X_uu * au - p.X_uuu * u * u
        d22 = -p.Y_v - p.Y_vv * av - p.Y_rv * ar
        d23 = -p.Y_r - p.Y_vr * av - p.Y_rr * ar
        d32 = -p.N_v - p.N_vv * av - p.N_rv * ar
        d33 = -p.N_r - p.N_vr * av - p.N_rr * ar
        zero = 0 * u
        return ca.vertcat(
            ca.horzcat(d11, zero, zero),
            ca.horzcat(zero, d22, d23),
            ca.horzcat(zero, d32, d33),
        )

    def xdot_expr(self, x: Any, tau: Any, current: Any = None, tau_ext: Any = None) -> Any:
        """Symbolic state derivative; the single definition of the dynamics.

        Parameters
        ----------
        x : casadi.SX or casadi.MX, shape (6, 1)
            State [x m, y m, psi rad, u m/s, v m/s, r rad/s].
        tau : casadi.SX or casadi.MX (or numbers), shape (3, 1)
            Control force in the body frame [X N, Y N, N N m].
        current : casadi expression, shape (2, 1), optional
            Constant, irrotational water current [Vx, Vy] in the world frame, m/s.
            Hydrodynamic terms (C and D) then act on the relative velocity
            ``nu_r = nu - R(psi)^T [Vx, Vy, 0]`` while ``eta_dot = R(psi) nu``. Simplification:
            the inertial term stays ``M nu_dot`` instead of ``M nu_r_dot``; the neglected
            difference is ``M d(nu_c)/dt = M [r v_c, -r u_c, 0]`` (the current's apparent
            rotation in the body frame, i.e. its added-mass/Coriolis effect while turning). It
            vanishes when not turning, and the equilibrium "drift with the current"
            (``nu_r = 0``) is the same as in the exact model.
        tau_ext : casadi expression, shape (3, 1), optional
            External disturbance force in the body frame (gusts, waves), added to ``tau``.

        Returns
        -------
        casadi expression, shape (6, 1)
            ``[R(psi) nu; M^-1 (tau + tau_ext - C(nu_r) nu_r - D(nu_r) nu_r)]``.
        """
        psi = x[2]
        u, v, r = x[3], x[4], x[5]
        c, s = ca.cos(psi), ca.sin(psi)
        eta_dot = ca.vertcat(c * u - s * v, s * u + c * v, r)

        if current is None:
            nu_r = ca.vertcat(u, v, r)
        else:
            vx, vy = current[0], current[1]
            # R(psi)^T [Vx, Vy]: the current expressed in the body frame.
            u_c = c * vx + s * vy
            v_c = -s * vx + c * vy
            nu_r = ca.vertcat(u - u_c, v - v_c, r)

        force = tau if tau_ext is None else tau + tau_ext
        hydro = ca.mtimes(self._coriolis_expr(nu_r) + self._damping_expr(nu_r), nu_r)
        nu_dot = ca.mtimes(ca.DM(self._M_inv), force - hydro)
        return ca.vertcat(eta_dot, nu_dot)

    # --------------------------------------------------------------------- CasADi Functions
    def continuous_function(self) -> ca.Function:
        """Continuous dynamics as ``casadi.Function`` ``'f'`` (SX-based, cached).

        Inputs ``(x[6], tau[3], current[2], tau_ext[3])``, output ``xdot[6]``; units as in
        :meth:`xdot_expr`. Pass zeros for ``current`` and ``tau_ext`` when unused.
        """
        if self._f is None:
            x, tau, cur, ext = self._symbols()
            self._f = ca.Function(
                "f",
                [x, tau, cur, ext],
                [self.xdot_expr(x, tau, cur, ext)],
                ["x", "tau", "current", "tau_ext"],
                ["xdot"],
            )
        return self._f

    def rk4_step_function(self, dt: float, substeps: int = 1) -> ca.Function:
        """Explicit RK4 discretisation as ``casadi.Function`` ``'F'`` (SX-based, cached).

        Parameters
        ----------
        dt : float
            Step length, s (> 0). The input is held constant over the step (zero-order hold).
        substeps : int
            Number of RK4 sub-steps of ``dt / substeps`` each (>= 1).

        Returns
        -------
        casadi.Function
            ``F(x[6], tau[3], current[2], tau_ext[3]) -> x_next[6]``. psi is NOT wrapped, so the
            MPC sees a continuous heading.
        """
        key = self._key(dt, substeps)
        F = self._rk4_cache.get(key)
        if F is None:
            x, tau, cur, ext = self._symbols()
            xk = self.rk4_expr(x, tau, key[0] / key[1], key[1], cur, ext)
            F = ca.Function(
                "F", [x, tau, cur, ext], [xk], ["x", "tau", "current", "tau_ext"], ["x_next"]
            )
            self._rk4_cache[key] = F
        return F

    def rk4_expr(
        self, x: Any, tau: Any, step: Any, substeps: int, current: Any = None, tau_ext: Any = None
    ) -> Any:
        """``substeps`` explicit RK4 steps of length ``step`` each, symbolically: the one RK4
        of the project (:meth:`rk4_step_function`, the oracle's variable-time OCP).

        Parameters
        ----------
        x, tau, current, tau_ext : casadi expressions
            As in :meth:`xdot_expr`; the input is held over the steps.
        step : float or casadi expression
            Length of one sub-step, s (a decision variable in a free-time problem).
        substeps : int
            Number of sub-steps (>= 1).

        Returns
        -------
        casadi expression (6, 1)
            The state after ``substeps * step`` seconds (psi not wrapped).
        """
        xk = x
        for _ in range(int(substeps)):
            k1 = self.xdot_expr(xk, tau, current, tau_ext)
            k2 = self.xdot_expr(xk + 0.5 * step * k1, tau, current, tau_ext)
            k3 = self.xdot_expr(xk + 0.5 * step * k2, tau, current, tau_ext)
            k4 = self.xdot_expr(xk + step * k3, tau, current, tau_ext)
            xk = xk + (step / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return xk

    def step(
        self,
        x: ArrayLike,
        tau: ArrayLike,
        dt: float,
        current: ArrayLike = (0.0, 0.0),
        tau_ext: ArrayLike = (0.0, 0.0, 0.0),
        substeps: int = 1,
    ) -> NDArray[np.float64]:
        """Advance the state numerically by one RK4 step (fast path for simulation).

        Parameters
        ----------
        x : array_like, shape (6,)
            State [x m, y m, psi rad, u m/s, v m/s, r rad/s].
        tau : array_like, shape (3,)
            Force [X N, Y N, N N m], held over the step. Not saturated here (call
            :meth:`saturate` first if needed).
        dt : float
            Step length, s.
        current : array_like, shape (2,)
            World-frame water current [Vx, Vy], m/s.
        tau_ext : array_like, shape (3,)
            Body-frame external force, [N, N, N m].
        substeps : int
            RK4 sub-steps per step.

        Returns
        -------
        numpy.ndarray, float64, shape (6,)
            Next state, a new array, with psi wrapped to (-pi, pi].
        """
        st = self._steppers.get((dt, substeps))
        if st is None:
            key = self._key(dt, substeps)
            st = self._steppers.get(key)
            if st is None:
                st = _NumericStepper(self.rk4_step_function(*key))
                self._steppers[key] = st
            # Also cache under the caller's own (dt, substeps) so the next lookup is one dict hit.
            self._steppers[(dt, substeps)] = st
        # Slice assignment copies into the bound buffers and raises on a wrong length.
        st.x[:] = x
        st.tau[:] = tau
        st.current[:] = current
        st.tau_ext[:] = tau_ext
        out = st()
        psi = float(out[2])
        if not -math.pi < psi <= math.pi:
            out[2] = wrap_angle(psi)
        return out

    # ------------------------------------------------------------------------ numpy helpers
    def mass_matrix(self) -> NDArray[np.float64]:
        """Inertia matrix ``M = M_RB + M_A`` (3, 3), constant (a copy)."""
        return self._M.copy()

    def coriolis(self, nu: ArrayLike) -> NDArray[np.float64]:
        """Coriolis-centripetal matrix C(nu) (3, 3) including added mass, for nu = [u, v, r]."""
        return np.asarray(self._C_fun(self._nu3(nu)), dtype=np.float64).reshape(3, 3)

    def damping(self, nu: ArrayLike) -> NDArray[np.float64]:
        """Damping matrix D(nu) (3, 3) with this model's smooth ``|.|``, for nu = [u, v, r]."""
        return np.asarray(self._D_fun(self._nu3(nu)), dtype=np.float64).reshape(3, 3)

    def inverse_dynamics(self, nu: ArrayLike, nu_dot: ArrayLike) -> NDArray[np.float64]:
        """Force that produces ``nu_dot`` at ``nu`` in calm water: M nu_dot + C(nu) nu + D(nu) nu.

        Parameters
        ----------
        nu, nu_dot : array_like, shape (N, 3) or (3,)
            Body velocities [u m/s, v m/s, r rad/s] and their time derivatives.

        Returns
        -------
        numpy.ndarray, shape like ``nu``
            [X N, Y N, N N m] per row.
        """
        nu_arr = np.atleast_2d(np.asarray(nu, dtype=np.float64))
        nd_arr = np.atleast_2d(np.asarray(nu_dot, dtype=np.float64))
        if nu_arr.shape != nd_arr.shape or nu_arr.shape[1] != 3:
            raise ConfigurationError(
                f"nu {nu_arr.shape} and nu_dot {nd_arr.shape} must both be (N, 3)"
            )
        out = np.asarray(self._inv_fun.map(len(nu_arr))(nu_arr.T, nd_arr.T)).T
        return out.reshape(np.shape(nu))

    @property
    def tau_max(self) -> NDArray[np.float64]:
        """Force limits [X N, Y N, N N m] (3,), a copy."""
        return self._tau_max.copy()

    def saturate(self, tau: ArrayLike) -> NDArray[np.float64]:
        """Clip a force (3,) or a batch (..., 3) elementwise to ``[-tau_max, tau_max]``."""
        return np.clip(np.asarray(tau, dtype=np.float64), -self._tau_max, self._tau_max)

    def mass_diagonal(self) -> NDArray[np.float64]:
        """Diagonal of M: [M11 kg, M22 kg, M33 kg m^2] (3,), for per-DOF gain design."""
        return np.diag(self._M).copy()

    def linear_damping_diagonal(self) -> NDArray[np.float64]:
        """Diagonal of D at nu = 0: [-X_u kg/s, -Y_v kg/s, -N_r kg m^2/s] (3,).

        Exact linear coefficients. The model's smoothed ``|.|`` equals ``eps`` at 0, so its own
        D(0) is larger by ``-X_uu eps``, ``-(Y_vv + Y_rv) eps``, ``-(N_vr + N_rr) eps`` (for
        CyberShip II and eps = 1e-3: +0.2 %, +4 %, +0.04 %), which does not matter for gain
        design.
        """
        p = self.params
        return np.array([-p.X_u, -p.Y_v, -p.N_r], dtype=np.float64)

    def linearised_surge_sway_yaw(
        self, nu0: ArrayLike = (0.0, 0.0, 0.0)
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-DOF mass and damping slope at an operating point, for pole placement.

        Parameters
        ----------
        nu0 : array_like, shape (3,)
            Operating velocity [u m/s, v m/s, r rad/s].

        Returns
        -------
        m_diag : numpy.ndarray, shape (3,)
            Diagonal of M.
        d_diag : numpy.ndarray, shape (3,)
            Diagonal of the Jacobian ``d(D(nu) nu)/d nu`` at ``nu0`` (the local linear damping;
            e.g. surge ``-X_u - 2 X_uu |u0| - 3 X_uuu u0^2``). Equals
            :meth:`linear_damping_diagonal` at ``nu0 = 0`` up to the ``|.|`` smoothing.
        """
        nu = ca.SX.sym("nu", 3)
        jac = ca.Function("J", [nu], [ca.jacobian(ca.mtimes(self._damping_expr(nu), nu), nu)])
        J = np.asarray(jac(self._nu3(nu0)), dtype=np.float64).reshape(3, 3)
        return self.mass_diagonal(), np.diag(J).copy()

    def steady_surge_speed(self, X: float) -> float:
        """Steady surge speed (m/s) under constant thrust X (N) with v = r = 0, no current.

        Solves ``-X_u u - X_uu u|u| - X_uuu u^3 = X`` with exact ``|u|`` via ``numpy.roots``:
        the positive root for X > 0, and by odd symmetry ``-u(-X)`` for X < 0. For the
        CyberShip II defaults, ``steady_surge_speed(tau_max[0])`` is the top speed (about
        0.58 m/s).
        """
        p = self.params
        if X == 0.0:
            return 0.0
        coeffs = [-p.X_uuu, -p.X_uu, -p.X_u, -abs(float(X))]
        roots = np.roots(coeffs)
        real = roots[np.abs(roots.imag) <= 1e-9 * max(1.0, float(np.abs(roots).max()))].real
        positive = real[real > 0.0]
        if positive.size == 0:
            raise ConfigurationError(
                f"no positive steady surge speed for X={X!r}: surge damping does not balance it"
            )
        # Several positive roots are possible only for non-dissipative coefficient sets; the
        # smallest is the one reached when accelerating from rest.
        speed = float(positive.min())
        return speed if X > 0.0 else -speed

    # ------------------------------------------------------------------------------ private
    @staticmethod
    def _symbols() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        return (
            ca.SX.sym("x", 6),
            ca.SX.sym("tau", 3),
            ca.SX.sym("current", 2),
            ca.SX.sym("tau_ext", 3),
        )

    @staticmethod
    def _key(dt: float, substeps: int) -> tuple[float, int]:
        dt_f = float(dt)
        if not (math.isfinite(dt_f) and dt_f > 0.0):
            raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ConfigurationError(f"substeps must be an integer >= 1, got {substeps!r}")
        return dt_f, int(substeps)

    @staticmethod
    def _nu3(nu: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(nu, dtype=np.float64).reshape(-1)
        if arr.shape != (3,):
            raise ConfigurationError(f"nu must have 3 entries [u, v, r], got shape {arr.shape}")
        return arr


@functools.lru_cache(maxsize=16)
def vessel_model(params: VesselParams = CYBERSHIP_II) -> VesselModel:
    """The :class:`VesselModel` of ``params``, built once per process and shared.

    Building one costs about 35 ms (CasADi Functions and the numeric stepper); the simulator
    and the expert ask for one every episode, so they share this instance instead. Not for
    use from several threads at once (see :meth:`VesselModel.step`).
    """
    return VesselModel(params)
