"""Tests of asv.vessel against references written independently in this file.

The reference model below is typed again from Fossen's 3-DOF formulas and the published
CyberShip II table (Skjetne, Smogeli and Fossen 2004; Fossen 2011, Table 9.2); it never calls
asv.vessel.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from asv.vessel import (
    CYBERSHIP_II,
    DEFAULT_ABS_EPS,
    VesselModel,
    VesselParams,
    lag_thrust,
    wrap_angle,
)

# --------------------------------------------------------------------------- reference model
# CyberShip II (Skjetne et al. 2004; Fossen 2011, Table 9.2).
REF = {
    "m": 23.8,
    "Iz": 1.76,
    "xg": 0.046,
    "X_udot": -2.0,
    "Y_vdot": -10.0,
    "Y_rdot": 0.0,
    "N_vdot": 0.0,
    "N_rdot": -1.0,
    "X_u": -0.72253,
    "X_uu": -1.32742,
    "X_uuu": -5.86643,
    "Y_v": -0.88965,
    "Y_vv": -36.47287,
    "Y_rv": -0.805,
    "Y_r": -7.25,
    "Y_vr": -0.845,
    "Y_rr": -3.45,
    "N_v": 0.0313,
    "N_vv": 3.95645,
    "N_rv": 0.13,
    "N_r": -1.9,
    "N_vr": 0.08,
    "N_rr": -0.75,
}


def ref_M(p: dict) -> np.ndarray:
    m, xg = p["m"], p["xg"]
    return np.array(
        [
            [m - p["X_udot"], 0.0, 0.0],
            [0.0, m - p["Y_vdot"], m * xg - p["Y_rdot"]],
            [0.0, m * xg - p["N_vdot"], p["Iz"] - p["N_rdot"]],
        ]
    )


def ref_C(p: dict, nu: np.ndarray) -> np.ndarray:
    M = ref_M(p)
    u, v, r = nu
    m23 = 0.5 * (M[1, 2] + M[2, 1])
    c13 = -M[1, 1] * v - m23 * r
    c23 = M[0, 0] * u
    return np.array([[0.0, 0.0, c13], [0.0, 0.0, c23], [-c13, -c23, 0.0]])


def ref_D(p: dict, nu: np.ndarray, eps: float) -> np.ndarray:
    def sabs(a: float) -> float:
        return math.sqrt(a * a + eps * eps)

    u, v, r = nu
    return np.array(
        [
            [-p["X_u"] - p["X_uu"] * sabs(u) - p["X_uuu"] * u * u, 0.0, 0.0],
            [
                0.0,
                -p["Y_v"] - p["Y_vv"] * sabs(v) - p["Y_rv"] * sabs(r),
                -p["Y_r"] - p["Y_vr"] * sabs(v) - p["Y_rr"] * sabs(r),
            ],
            [
                0.0,
                -p["N_v"] - p["N_vv"] * sabs(v) - p["N_rv"] * sabs(r),
                -p["N_r"] - p["N_vr"] * sabs(v) - p["N_rr"] * sabs(r),
            ],
        ]
    )


def ref_xdot(p, x, tau, current=(0.0, 0.0), tau_ext=(0.0, 0.0, 0.0), eps=DEFAULT_ABS_EPS):
    psi, nu = x[2], np.asarray(x[3:6], dtype=float)
    R = np.array(
        [[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0, 0, 1.0]]
    )
    nu_r = nu - R.T @ np.array([current[0], current[1], 0.0])
    force = np.asarray(tau, float) + np.asarray(tau_ext, float)
    rhs = force - ref_C(p, nu_r) @ nu_r - ref_D(p, nu_r, eps) @ nu_r
    return np.concatenate([R @ nu, np.linalg.solve(ref_M(p), rhs)])


def ref_rk4(p, x, tau, dt, current=(0.0, 0.0), tau_ext=(0.0, 0.0, 0.0), substeps=1, eps=1e-3):
    x = np.asarray(x, dtype=float)
    h = dt / substeps
    for _ in range(substeps):
        k1 = ref_xdot(p, x, tau, current, tau_ext, eps)
        k2 = ref_xdot(p, x + 0.5 * h * k1, tau, current, tau_ext, eps)
        k3 = ref_xdot(p, x + 0.5 * h * k2, tau, current, tau_ext, eps)
        k4 = ref_xdot(p, x + h * k3, tau, current, tau_ext, eps)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def ref_surge_root(p: dict, X: float) -> float:
    # -X_u u - X_uu u^2 - X_uuu u^3 = X for u > 0.
    roots = np.roots([-p["X_uuu"], -p["X_uu"], -p["X_u"], -X])
    real = roots[np.abs(roots.imag) < 1e-12].real
    return float(real[real > 0][0])


def angdiff(a, b):
    return (np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def model() -> VesselModel:
    return VesselModel()


def random_state(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate(
        [
            rng.uniform(-5, 5, 2),
            rng.uniform(-np.pi, np.pi, 1),
            rng.uniform([-0.6, -0.3, -0.6], [0.6, 0.3, 0.6]),
        ]
    )


# ------------------------------------------------------------------------------- parameters
def test_defaults_are_cybership_ii():
    assert VesselParams() == CYBERSHIP_II
    for name, value in REF.items():
        assert getattr(CYBERSHIP_II, name) == value, name
    assert CYBERSHIP_II.length == 1.255
    assert CYBERSHIP_II.beam == 0.29
    assert CYBERSHIP_II.tau_max == (2.0, 1.5, 1.5)
    assert CYBERSHIP_II.thrust_time_constant >= 0.0


def test_mass_matrix(model):
    expected = np.array([[25.8, 0.0, 0.0], [0.0, 33.8, 23.8 * 0.046], [0.0, 23.8 * 0.046, 2.76]])
    np.testing.assert_allclose(model.mass_matrix(), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.mass_diagonal(), [25.8, 33.8, 2.76], atol=1e-12)
    np.testing.assert_allclose(model.linear_damping_diagonal(), [0.72253, 0.88965, 1.9])


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"m": 0.0}, r"\bm\b.*0\.0"),
        ({"m": -3.0}, r"-3\.0"),
        ({"Iz": -1.0}, r"Iz.*-1\.0"),
        ({"length": 0.0}, r"length"),
        ({"beam": -0.2}, r"beam.*-0\.2"),
        ({"tau_max": (2.0, 0.0, 1.5)}, r"tau_max\[1\].*0\.0"),
        ({"tau_max": (2.0, 1.5)}, r"tau_max"),
        ({"thrust_time_constant": -0.5}, r"-0\.5"),
        ({"m": float("nan")}, r"nan"),
        ({"X_udot": 30.0}, r"positive definite"),
    ],
)
def test_invalid_params_raise(change, pattern):
    with pytest.raises(ValueError, match=pattern):
        VesselParams(**change)


def test_invalid_model_arguments(model):
    with pytest.raises(ValueError):
        VesselModel(abs_eps=-1e-3)
    with pytest.raises(ValueError):
        model.rk4_step_function(0.0)
    with pytest.raises(ValueError):
        model.rk4_step_function(0.1, substeps=0)
    with pytest.raises(ValueError):
        model.step(np.zeros(5), np.zeros(3), 0.1)


def test_another_vessel_is_another_instance():
    big = replace(CYBERSHIP_II, m=47.6, Iz=3.52, tau_max=[4.0, 3.0, 3.0])
    assert big.tau_max == (4.0, 3.0, 3.0)
    np.testing.assert_allclose(VesselModel(big).mass_matrix()[0, 0], 49.6)
    np.testing.assert_allclose(VesselModel(big).tau_max, [4.0, 3.0, 3.0])


# ------------------------------------------------------------------------------ C(nu), D(nu)
def test_coriolis_skew_symmetric_and_matches_reference(model):
    rng = np.random.default_rng(1)
    for _ in range(50):
        nu = rng.uniform(-1.0, 1.0, 3)
        C = model.coriolis(nu)
        np.testing.assert_allclose(C, -C.T, atol=1e-14)
        np.testing.assert_allclose(C, ref_C(REF, nu), atol=1e-12)
        # Skew-symmetry means C does no work.
        assert abs(nu @ C @ nu) < 1e-12


def test_coriolis_skew_symmetric_for_asymmetric_added_mass():
    p = dict(REF, Y_rdot=-0.5, N_vdot=-0.1)
    m = VesselModel(VesselParams(**p))
    nu = np.array([0.4, -0.2, 0.3])
    C = m.coriolis(nu)
    np.testing.assert_allclose(C, -C.T, atol=1e-14)
    np.testing.assert_allclose(C, ref_C(p, nu), atol=1e-12)


def test_damping_matches_reference(model):
    rng = np.random.default_rng(2)
    for _ in range(20):
        nu = rng.uniform(-1.0, 1.0, 3)
        np.testing.assert_allclose(model.damping(nu), ref_D(REF, nu, 1e-3), atol=1e-12)


def test_casadi_expression_agrees_with_numpy_helpers(model):
    f = model.continuous_function()
    rng = np.random.default_rng(3)
    M = model.mass_matrix()
    for _ in range(20):
        x = random_state(rng)
        tau = rng.uniform(-2, 2, 3)
        nu = x[3:]
        expected = np.linalg.solve(M, tau - model.coriolis(nu) @ nu - model.damping(nu) @ nu)
        got = np.asarray(f(x, tau, np.zeros(2), np.zeros(3))).ravel()
        np.testing.assert_allclose(got[3:], expected, atol=1e-12)
        c, s = math.cos(x[2]), math.sin(x[2])
        np.testing.assert_allclose(got[:3], [c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2]])


def test_xdot_expr_accepts_mx_and_optional_arguments(model):
    x_mx, tau_mx, cur_mx = ca.MX.sym("x", 6), ca.MX.sym("tau", 3), ca.MX.sym("c", 2)
    f_mx = ca.Function("f_mx", [x_mx, tau_mx, cur_mx], [model.xdot_expr(x_mx, tau_mx, cur_mx)])
    x_sx, tau_sx = ca.SX.sym("x", 6), ca.SX.sym("tau", 3)
    f_sx = ca.Function("f_sx", [x_sx, tau_sx], [model.xdot_expr(x_sx, tau_sx)])
    x = np.array([1.0, 2.0, 0.3, 0.4, -0.1, 0.2])
    tau = np.array([1.0, -0.5, 0.3])
    cur = np.array([0.1, -0.2])
    np.testing.assert_allclose(
        np.asarray(f_mx(x, tau, cur)).ravel(), ref_xdot(REF, x, tau, cur), atol=1e-12
    )
    np.testing.assert_allclose(np.asarray(f_sx(x, tau)).ravel(), ref_xdot(REF, x, tau), atol=1e-12)


# ---------------------------------------------------------------------------------- RK4 step
def test_step_matches_independent_numpy_rk4(model):
    rng = np.random.default_rng(4)
    for i in range(40):
        x = random_state(rng)
        tau = rng.uniform(-2, 2, 3)
        cur = rng.uniform(-0.3, 0.3, 2)
        ext = rng.uniform(-0.5, 0.5, 3)
        dt = [0.05, 0.1, 0.2, 0.5][i % 4]
        substeps = 1 + i % 3
        got = model.step(x, tau, dt, cur, ext, substeps=substeps)
        exp = ref_rk4(REF, x, tau, dt, cur, ext, substeps=substeps)
        assert got.shape == (6,) and got.dtype == np.float64
        np.testing.assert_allclose(got[[0, 1, 3, 4, 5]], exp[[0, 1, 3, 4, 5]], rtol=0, atol=1e-9)
        assert abs(angdiff(got[2], exp[2])) < 1e-9
        assert -np.pi < got[2] <= np.pi
        # The symbolic step gives the same numbers, unwrapped.
        sym = np.asarray(model.rk4_step_function(dt, substeps)(x, tau, cur, ext)).ravel()
        np.testing.assert_allclose(sym, exp, rtol=0, atol=1e-9)


def test_step_wraps_heading_but_symbolic_step_does_not(model):
    x = np.array([0.0, 0.0, math.pi - 0.01, 0.0, 0.0, 0.5])
    F = model.rk4_step_function(0.1)
    raw = np.asarray(F(x, np.zeros(3), np.zeros(2), np.zeros(3))).ravel()
    assert raw[2] > math.pi
    wrapped = model.step(x, np.zeros(3), 0.1)
    assert -math.pi < wrapped[2] < 0.0
    np.testing.assert_allclose(wrapped[2], raw[2] - 2 * math.pi, atol=1e-15)


def test_wrap_angle():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    np.testing.assert_allclose(
        wrap_angle(np.array([3 * np.pi, 0.1, -0.1 - 4 * np.pi])),
        [
            np.pi,
            0.1,
            -0.1,
        ],
    )


def test_functions_are_cached(model):
    assert model.rk4_step_function(0.1, 2) is model.rk4_step_function(0.1, 2)
    assert model.continuous_function() is model.continuous_function()
    assert model.rk4_step_function(0.1).name() == "F"
    assert model.continuous_function().name() == "f"


def test_step_returns_fresh_arrays(model):
    x = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    a = model.step(x, np.zeros(3), 0.1)
    b = model.step(a, np.zeros(3), 0.1)
    assert a is not b and not np.shares_memory(a, b)
    np.testing.assert_allclose(a, ref_rk4(REF, x, np.zeros(3), 0.1), atol=1e-12)


def test_model_pickles():
    m = VesselModel(replace(CYBERSHIP_II, m=30.0), abs_eps=1e-4)
    m.step(np.zeros(6), np.ones(3), 0.1)
    m2 = pickle.loads(pickle.dumps(m))
    assert m2.params == m.params and m2.abs_eps == m.abs_eps
    x = np.array([0.0, 0.0, 0.1, 0.3, 0.1, -0.1])
    np.testing.assert_array_equal(m2.step(x, np.ones(3), 0.1), m.step(x, np.ones(3), 0.1))


# --------------------------------------------------------------------------------- physics
def test_coast_dissipates_energy_with_dissipative_damping():
    """Zero thrust, no current: kinetic energy decreases at every step.

    Uses CyberShip II with its cross damping terms removed, so that D(nu) is positive definite
    and the energy rate -nu^T D nu is negative; C(nu) being skew-symmetric must inject nothing.
    (CyberShip II's own D is indefinite at low speed: see the next test.)
    """
    p = replace(CYBERSHIP_II, Y_r=0.0, Y_vr=0.0, Y_rr=0.0, N_v=0.0, N_vv=0.0, N_rv=0.0)
    m = VesselModel(p)
    M = m.mass_matrix()
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = np.concatenate([[0.0, 0.0, rng.uniform(-3, 3)], rng.uniform(-0.6, 0.6, 3)])
        energy = [0.5 * x[3:] @ M @ x[3:]]
        for _ in range(600):  # 60 s; the slowest (linear, low-speed) time constant is ~36 s
            x = m.step(x, np.zeros(3), 0.1)
            energy.append(0.5 * x[3:] @ M @ x[3:])
        assert np.all(np.diff(energy) < 0.0)
        assert energy[-1] < 0.1 * energy[0]


def test_cybership_coast_power_balance_and_decay(model):
    """CyberShip II coast: dE/dt = -nu^T D(nu) nu (C does no work), and E decays to ~0."""
    M = model.mass_matrix()
    dt = 0.02  # small enough for the trapezoidal power estimate to be accurate to 1e-3
    rng = np.random.default_rng(6)
    for _ in range(6):
        x = np.concatenate([[0.0, 0.0, 0.0], rng.uniform([-0.6, -0.3, -0.6], [0.6, 0.3, 0.6])])
        e0 = 0.5 * x[3:] @ M @ x[3:]
        for _ in range(3000):  # 60 s
            nu = x[3:]
            x_next = model.step(x, np.zeros(3), dt)
            nu1 = x_next[3:]
            de = 0.5 * nu1 @ M @ nu1 - 0.5 * nu @ M @ nu
            # Trapezoidal estimate of the dissipated energy, from the independent reference D.
            pw0 = -nu @ ref_D(REF, nu, 1e-3) @ nu
            pw1 = -nu1 @ ref_D(REF, nu1, 1e-3) @ nu1
            assert abs(de - 0.5 * dt * (pw0 + pw1)) < 1e-5 * dt + 1e-3 * abs(de)
            x = x_next
        assert 0.5 * x[3:] @ M @ x[3:] < 0.1 * e0


@pytest.mark.parametrize("X", [1.0, 2.0])
def test_surge_steady_state_matches_polynomial_root(model, X):
    x = np.zeros(6)
    for _ in range(600):  # 60 s, surge time constant ~1-4 s
        x = model.step(x, [X, 0.0, 0.0], 0.1)
    root = ref_surge_root(REF, X)
    assert abs(x[3] - root) < 1e-3
    assert abs(x[4]) < 1e-12 and abs(x[5]) < 1e-12
    assert abs(model.steady_surge_speed(X) - root) < 1e-12
    assert abs(model.steady_surge_speed(-X) + root) < 1e-12


@pytest.mark.parametrize("eps", [1e-9, 0.0])
def test_surge_steady_state_exact_without_smoothing(eps):
    m = VesselModel(abs_eps=eps)
    x = np.zeros(6)
    for _ in range(800):
        x = m.step(x, [2.0, 0.0, 0.0], 0.1)
    root = ref_surge_root(REF, 2.0)
    assert abs(x[3] - root) < 1e-10
    # The default smoothing moves the steady state, but only by ~eps^2.
    x_default = np.zeros(6)
    dm = VesselModel()
    for _ in range(800):
        x_default = dm.step(x_default, [2.0, 0.0, 0.0], 0.1)
    assert 0.0 < root - x_default[3] < 1e-6


def test_steady_surge_speed_is_root_of_damping(model):
    for X in [0.1, 0.5, 1.0, 2.0]:
        u = model.steady_surge_speed(X)
        assert u > 0
        assert abs(0.72253 * u + 1.32742 * u * abs(u) + 5.86643 * u**3 - X) < 1e-12
    assert model.steady_surge_speed(0.0) == 0.0
    assert 0.5 < model.steady_surge_speed(2.0) < 1.0  # top speed below 1 m/s


def test_drifts_with_current(model):
    current = np.array([0.2, -0.1])
    x = np.array([0.0, 0.0, 0.7, 0.0, 0.0, 0.0])
    # Near rest the damping is linear and weak (time constants up to ~36 s), so allow 400 s.
    for _ in range(800):
        x = model.step(x, np.zeros(3), 0.5, current=current)
    psi, nu = x[2], x[3:]
    c, s = math.cos(psi), math.sin(psi)
    eta_dot = np.array([c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2]])
    np.testing.assert_allclose(eta_dot[:2], current, atol=1e-3)
    assert abs(eta_dot[2]) < 1e-3


def test_tau_ext_equals_extra_thrust(model):
    x = np.array([0.0, 0.0, 0.2, 0.1, 0.0, 0.0])
    a = model.step(x, [1.0, 0.2, 0.1], 0.1, tau_ext=[0.5, -0.1, 0.05])
    b = model.step(x, [1.5, 0.1, 0.15], 0.1)
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_linearised_damping_matches_finite_differences(model):
    nu0 = np.array([0.4, 0.1, -0.2])
    m_diag, d_diag = model.linearised_surge_sway_yaw(nu0)
    np.testing.assert_allclose(m_diag, [25.8, 33.8, 2.76])
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fp = ref_D(REF, nu0 + e, 1e-3) @ (nu0 + e)
        fm = ref_D(REF, nu0 - e, 1e-3) @ (nu0 - e)
        np.testing.assert_allclose(d_diag[i], (fp[i] - fm[i]) / (2 * h), rtol=1e-6)


# ------------------------------------------------------------------------- actuator helpers
def test_saturate(model):
    np.testing.assert_array_equal(model.saturate([3.0, -2.0, 0.5]), [2.0, -1.5, 0.5])
    np.testing.assert_array_equal(model.saturate([-5.0, 1.0, 9.0]), [-2.0, 1.0, 1.5])
    batch = model.saturate(np.array([[3.0, 3.0, 3.0], [-3.0, -3.0, -3.0]]))
    np.testing.assert_array_equal(batch, [[2.0, 1.5, 1.5], [-2.0, -1.5, -1.5]])
    np.testing.assert_array_equal(model.tau_max, [2.0, 1.5, 1.5])


def test_lag_thrust_matches_analytic_step_response():
    T, dt = 0.8, 0.05
    tau0 = np.array([0.5, -1.0, 0.0])
    cmd = np.array([2.0, 1.0, -1.5])
    tau = tau0.copy()
    for k in range(1, 101):
        tau = lag_thrust(tau, cmd, dt, T)
        t = k * dt
        np.testing.assert_allclose(tau, cmd + (tau0 - cmd) * math.exp(-t / T), atol=1e-12)
    # After one time constant, 1 - 1/e of the step is done.
    one_T = lag_thrust(np.zeros(3), np.ones(3), T, T)
    np.testing.assert_allclose(one_T, 1.0 - math.exp(-1.0))
    # No lag: the command passes straight through.
    np.testing.assert_array_equal(lag_thrust(tau0, cmd, dt, 0.0), cmd)
    with pytest.raises(ValueError):
        lag_thrust(tau0, cmd, dt, -1.0)


def test_cybership_damping_is_indefinite_at_low_speed():
    """Backs the VesselModel docstring: the published D(0) has an indefinite symmetric part."""
    D0 = ref_D(REF, np.zeros(3), 0.0)
    eig = np.linalg.eigvalsh(0.5 * (D0 + D0.T))
    assert eig.min() < -2.0 and eig.max() > 5.0


def test_angle_near_adds_the_whole_turns_that_bring_an_angle_next_to_its_reference():
    from asv.vessel import angle_near

    assert angle_near(0.1, 2 * math.pi + 0.3) == pytest.approx(0.1 + 2 * math.pi)
    assert angle_near(3.0, -3.0) == pytest.approx(3.0 - 2 * math.pi)  # across the wrap
    assert angle_near(-0.2, -4 * math.pi) == pytest.approx(-0.2 - 4 * math.pi)
    assert angle_near(1.0, 1.2) == 1.0  # already the nearest: unchanged, to the bit
