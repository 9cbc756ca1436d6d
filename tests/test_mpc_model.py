"""Tests of mpc.prediction, mpc.transcription and mpc.problem: the prediction model against the
simulator's step, the shooting layout and its warm-start shift, and the assembled NLP's
weights."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from asv.errors import ConfigurationError
from asv.vessel import CYBERSHIP_II, VesselModel, wrap_angle
from mpc.prediction import NU, NX, PredictionModel
from mpc.problem import BuildContext, StageSymbols, build_nlp, shift_rows
from mpc.transcription import MultipleShooting, ShootingLayout

RNG = np.random.default_rng(7)


def random_states(n: int) -> np.ndarray:
    return np.column_stack(
        [
            RNG.uniform(-5, 15, n),
            RNG.uniform(-6, 6, n),
            RNG.uniform(-math.pi, math.pi, n),
            RNG.uniform(-0.5, 0.6, n),
            RNG.uniform(-0.3, 0.3, n),
            RNG.uniform(-0.3, 0.3, n),
        ]
    )


@pytest.mark.parametrize(("dt", "substeps"), [(0.2, 1), (0.1, 2), (0.25, 3)])
def test_prediction_matches_simulator_step(dt, substeps):
    model = PredictionModel(CYBERSHIP_II, dt, substeps)
    plant = VesselModel(CYBERSHIP_II)
    tau_max = np.array(CYBERSHIP_II.tau_max)
    for x in random_states(25):
        tau = RNG.uniform(-1, 1, 3) * tau_max
        pred = model.step(x, tau)
        sim = plant.step(x, tau, dt, substeps=substeps)
        # The simulator wraps psi; the prediction keeps it continuous.
        assert wrap_angle(pred[2] - sim[2]) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(pred[[0, 1, 3, 4, 5]], sim[[0, 1, 3, 4, 5]], atol=1e-9)


def test_prediction_is_rk4_of_the_continuous_model():
    """One RK4 step written out here from the continuous Function (an independent integrator)."""
    dt = 0.2
    f = VesselModel(CYBERSHIP_II).continuous_function()

    def xdot(x, tau):
        return np.asarray(f(x, tau, np.zeros(2), np.zeros(3))).ravel()

    x, tau = random_states(1)[0], np.array([1.5, -0.4, 0.2])
    k1 = xdot(x, tau)
    k2 = xdot(x + dt / 2 * k1, tau)
    k3 = xdot(x + dt / 2 * k2, tau)
    k4 = xdot(x + dt * k3, tau)
    ref = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(PredictionModel(CYBERSHIP_II, dt).step(x, tau), ref, atol=1e-12)


def test_prediction_does_not_wrap_heading():
    model = PredictionModel(CYBERSHIP_II, 0.2)
    x = np.array([0, 0, math.pi - 0.01, 0, 0, 0.2])
    assert model.step(x, np.zeros(3))[2] > math.pi


@pytest.mark.parametrize("bad", [{"dt": 0.0}, {"dt": -1.0}, {"substeps": 0}, {"dt": math.nan}])
def test_prediction_model_rejects_bad_settings(bad):
    with pytest.raises(ConfigurationError):
        PredictionModel(CYBERSHIP_II, **{"dt": 0.2, "substeps": 1, **bad})


def test_layout_pack_unpack_round_trip():
    lay = ShootingLayout(horizon=4, n_slack=2)
    assert lay.size == NX + 4 * (NU + 2 + NX)
    xs, us, ss = RNG.normal(size=(5, NX)), RNG.normal(size=(4, NU)), RNG.normal(size=(4, 2))
    xs2, us2, ss2 = lay.unpack(lay.pack(xs, us, ss))
    np.testing.assert_array_equal(xs2, xs)
    np.testing.assert_array_equal(us2, us)
    np.testing.assert_array_equal(ss2, ss)
    # Every index appears exactly once.
    idx = np.concatenate(
        [lay.x_index(k) for k in range(5)]
        + [lay.u_index(k) for k in range(4)]
        + [lay.s_index(k) for k in range(1, 5)]
    )
    assert sorted(idx) == list(range(lay.size))


def test_shift_matrix_interpolates_and_holds():
    lay = ShootingLayout(horizon=3, n_slack=1)
    xs = np.arange(4)[:, None] * np.ones((1, NX))  # node k has value k
    us = 10 + np.arange(3)[:, None] * np.ones((1, NU))
    ss = 20 + np.arange(3)[:, None].astype(float)
    w = lay.pack(xs, us, ss)
    np.testing.assert_array_equal(lay.shift_matrix(0.0) @ w, w)
    x1, u1, s1 = lay.unpack(lay.shift_matrix(1.0) @ w)
    np.testing.assert_allclose(x1[:, 0], [1, 2, 3, 3])
    np.testing.assert_allclose(u1[:, 0], [11, 12, 12])
    np.testing.assert_allclose(s1[:, 0], [21, 22, 22])
    xh, uh, _ = lay.unpack(lay.shift_matrix(0.5) @ w)
    np.testing.assert_allclose(xh[:, 0], [0.5, 1.5, 2.5, 3.0])
    np.testing.assert_allclose(uh[:, 0], [10.5, 11.5, 12.0])
    x25, _, _ = lay.unpack(lay.shift_matrix(2.5) @ w)
    np.testing.assert_allclose(x25[:, 0], [2.5, 3, 3, 3])
    with pytest.raises(ConfigurationError):
        lay.shift_matrix(-0.1)


def test_shift_rows_by_block():
    blocks = (("defect", ((0, 0, 2), (1, 2, 4), (2, 4, 6))), ("path", ((1, 6, 7), (2, 7, 8))))
    lam = np.array([0, 0, 1, 1, 2, 2, 5, 7], dtype=float)
    np.testing.assert_allclose(shift_rows(blocks, lam, 0.5), [0.5, 0.5, 1.5, 1.5, 2, 2, 6, 7])


def test_defects_vanish_on_a_rollout():
    model = PredictionModel(CYBERSHIP_II, 0.2)
    lay = ShootingLayout(horizon=5)
    tr = MultipleShooting().transcribe(model, lay, {})
    us = RNG.uniform(-1, 1, (5, NU))
    xs = model.rollout(random_states(1)[0], us)
    defects = ca.Function("d", [tr.w], [ca.vertcat(*tr.gaps)])(lay.pack(xs, us))
    np.testing.assert_allclose(np.asarray(defects).ravel(), 0.0, atol=1e-12)


class _Quadratic:
    """A test term: stage sum(u^2), terminal x_N[0]^2 (no parameters)."""

    maps = ()

    def parameters(self, context):
        return ()

    def stage(self, s: StageSymbols):
        return ca.sumsqr(s.u)

    def terminal(self, s: StageSymbols):
        return s.x[0] ** 2


def test_nlp_objective_is_weighted_sum_with_dt():
    ctx = BuildContext(
        horizon=3, dt=0.2, tau_max=(2, 1.5, 1.5), disc_offsets=(0.0,), disc_radius=0.3, n_boxes=1
    )
    model = PredictionModel(CYBERSHIP_II, 0.2)
    nlp = build_nlp(model, ctx, {"a": _Quadratic(), "b": _Quadratic()}, [])
    us = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0]])
    xs = model.rollout(np.array([0.5, 0, 0, 0, 0, 0]), us)
    w = nlp.layout.pack(xs, us)
    p = nlp.params.pack(
        {"weights": [2.0, 3.0], "tau_prev": np.zeros(3), "disturbance": np.zeros(5)}
    )
    one = 0.2 * (1 + 1 + 4) + xs[-1, 0] ** 2
    f = float(ca.Function("f", [nlp.w, nlp.p], [nlp.f])(w, p))
    assert f == pytest.approx(5.0 * one, rel=1e-12)
    np.testing.assert_allclose(np.asarray(nlp.term_costs(w, p)).ravel(), [2 * one, 3 * one])
    # Only defects: 3 stages of 6 rows, equality.
    assert len(nlp.lbg) == 18 and np.all(nlp.lbg == 0) and np.all(nlp.ubg == 0)
    with pytest.raises(ConfigurationError):
        nlp.params.pack({"weights": [1.0]})
