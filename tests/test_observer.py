"""The disturbance observer against a plant with a known current and force bias: it converges
in the time it was designed for, with measurement noise too, and compensating its estimate
removes the steady offset of a station-keeping PD law (the offset-free argument)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.vessel import CYBERSHIP_II, VesselModel, wrap_angle
from mpc.observer import DisturbanceObserver, ObserverConfig

CURRENT = np.array([0.08, -0.05])  # m/s, world frame
BIAS = np.array([0.3, -0.2, 0.05])  # N, N, N m, body frame
NOISE = np.array([0.02, 0.02, math.radians(1.0), 0.01, 0.01, 0.01])  # the suite's noise
# An independent plant: the exact |.| (no smoothing) and finer RK4 steps than the observer's.
PLANT = VesselModel(CYBERSHIP_II, abs_eps=0.0)


def _excitation(t: float) -> np.ndarray:
    """Forces that keep the vessel moving and turning (the current, fixed in the world, and
    the bias, fixed in the body, are told apart only then)."""
    return np.array(
        [0.8 + 0.6 * math.sin(0.2 * t), 0.5 * math.cos(0.13 * t), 0.25 * math.sin(0.31 * t)]
    )


def _run(noise: bool, seconds: float = 90.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    std = NOISE if noise else np.zeros(6)
    observer = DisturbanceObserver()
    x = np.zeros(6)
    observer.reset(x + rng.normal(0.0, 1.0, 6) * std)
    t, current_err, bias_err = [], [], []
    for k in range(int(round(seconds / 0.1))):
        tau = _excitation(k * 0.1)
        x = PLANT.step(x, tau, 0.1, current=CURRENT, tau_ext=BIAS, substeps=4)
        observer.update(tau, x + rng.normal(0.0, 1.0, 6) * std)
        t.append((k + 1) * 0.1)
        current_err.append(np.linalg.norm(observer.current - CURRENT))
        bias_err.append(np.abs(observer.bias - BIAS))
    return np.array(t), np.array(current_err), np.array(bias_err), observer


def test_it_converges_in_the_designed_time_without_noise():
    t, c_err, b_err, _ = _run(noise=False)
    T = ObserverConfig().bias_time_constant
    # A first-order-like decay with the designed time constant: at T the bias error is 20-60 %
    # of the initial one (exp(-1) = 37 %), at 3 T below 10 %.
    k_T, k_3T = int(round(T / 0.1)) - 1, int(round(3 * T / 0.1)) - 1
    initial = np.abs(BIAS).max()
    assert 0.2 * initial < b_err[k_T].max() < 0.6 * initial
    assert b_err[k_3T].max() < 0.1 * initial
    # Within 2 T: current within 0.01 m/s and bias within 0.05 N (N m), and it stays there.
    after = t >= 2 * T
    assert c_err[after].max() < 0.01 and b_err[after].max() < 0.05
    # In the end, within 1 mm/s and 5 mN: the model is the plant's, the estimate unbiased.
    assert c_err[-1] < 1e-3 and b_err[-1].max() < 5e-3


def test_it_converges_with_measurement_noise():
    t, c_err, b_err, observer = _run(noise=True)
    T_c = ObserverConfig().current_time_constant
    after = t >= 2 * T_c
    assert c_err[after].max() < 0.02 and b_err[after].max() < 0.1
    last = t > t[-1] - 20.0
    assert c_err[last].mean() < 0.005 and b_err[last].mean() < 0.03
    assert np.all(np.isfinite(observer.P)) and np.allclose(observer.P, observer.P.T)


def test_compensating_the_estimate_removes_the_steady_offset():
    """Station keeping at the origin with a PD law: without the observer a constant
    disturbance F leaves the offset F / Kp; subtracting the observer's force estimate
    leaves none (the innovation goes to zero, so the model explains the plant at rest)."""
    kp, kd = 3.0, 15.0

    def hold(compensate: bool) -> tuple[np.ndarray, DisturbanceObserver]:
        observer = DisturbanceObserver()
        x = np.zeros(6)
        observer.reset(x)
        tau = np.zeros(3)
        for _ in range(1500):
            c, s = math.cos(x[2]), math.sin(x[2])
            err = np.array([-(c * x[0] + s * x[1]), s * x[0] - c * x[1], -wrap_angle(x[2])])
            tau = kp * err - kd * x[3:]
            if compensate:
                tau = tau - observer.disturbance_force()
            x = PLANT.step(x, tau, 0.1, current=CURRENT, tau_ext=BIAS, substeps=4)
            observer.update(tau, x)
        return x, observer

    x_plain, _ = hold(False)
    x_comp, observer = hold(True)
    # The disturbance at rest, from the plant's own force balance: M nu_dot at nu = 0, tau = 0.
    f = PLANT.continuous_function()
    force = PLANT.mass_matrix() @ np.asarray(f(np.zeros(6), np.zeros(3), CURRENT, BIAS))[3:, 0]
    # Heading stays near 0, so the body-frame offset is F / Kp per DOF.
    assert np.allclose(x_plain[:2], force[:2] / kp, atol=0.01)
    assert np.linalg.norm(x_plain[:2]) > 0.1
    assert np.linalg.norm(x_comp[:3]) < 2e-3
    assert np.allclose(observer.disturbance_force(), force, atol=5e-3)
    assert np.abs(observer.innovation).max() < 1e-4


@pytest.mark.parametrize(
    ("changes", "text"),
    [
        ({"bias_time_constant": 0.0}, "bias_time_constant"),
        ({"current_time_constant": -1.0}, "current_time_constant"),
        ({"velocity_std": math.nan}, "velocity_std"),
        ({"initial_bias_std": (1.0, 1.0)}, "initial_bias_std"),
        ({"substeps": 0}, "substeps"),
        ({"enabled": "yes"}, "enabled"),
    ],
)
def test_a_bad_config_is_refused_naming_the_field(changes, text):
    with pytest.raises(ConfigurationError, match=text):
        ObserverConfig(**changes)


def test_the_design_follows_the_time_constant():
    """Halving the bias time constant multiplies its random-walk variance by 2^4."""
    slow = DisturbanceObserver(ObserverConfig(bias_time_constant=10.0)).Q.diagonal()[8:]
    fast = DisturbanceObserver(ObserverConfig(bias_time_constant=5.0)).Q.diagonal()[8:]
    assert np.allclose(fast / slow, 16.0)
    m = VesselModel().mass_diagonal()
    assert np.allclose(fast, 4 * m**2 * np.array([0.01, 0.01, 0.01]) ** 2 * 0.1 / 5.0**4 * 0.1)
