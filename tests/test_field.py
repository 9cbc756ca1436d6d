"""Tests of the reward-map cost field (mpc/field.py)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from mpc.field import (
    FieldGrid,
    coeffs_symbol,
    coeffs_to_vector,
    field_derivatives_numpy,
    field_expr,
    field_gradient_numpy,
    field_numpy,
    fit_coefficients,
    grid_centre,
    make_field_function,
    outside_penalty_expr,
    outside_penalty_numpy,
)

# A vessel-centred 40 x 40 map of 0.1 m cells, centred at an arbitrary world point.
CENTRE = (12.3, -4.7)
RES = 0.1
X_CENTRES = CENTRE[0] + (np.arange(40) - 19.5) * RES
Y_CENTRES = CENTRE[1] + (np.arange(40) - 19.5) * RES
XW, YW = np.meshgrid(X_CENTRES, Y_CENTRES)  # (H, W), rows along y
XL, YL = XW - CENTRE[0], YW - CENTRE[1]  # local frame
GRID = FieldGrid()


def bowl(x: np.ndarray, y: np.ndarray, peak: tuple[float, float]) -> np.ndarray:
    """Inverted quadratic bowl (a reward peak) at world point ``peak``."""
    return (
        1.0
        - 0.5 * (x - peak[0]) ** 2
        - 0.3 * (y - peak[1]) ** 2
        + 0.1 * (x - peak[0]) * (y - peak[1])
    )


def smooth_random_map(rng: np.random.Generator) -> np.ndarray:
    """A random map of a few low-frequency Fourier modes over the 4 m window."""
    out = np.zeros_like(XL)
    for _ in range(6):
        kx, ky = rng.uniform(-1.0, 1.0, 2) * np.pi / 2.0
        out += rng.normal() * np.cos(kx * XL + ky * YL + rng.uniform(0, 2 * np.pi))
    return out


@pytest.fixture(scope="module")
def field_fn() -> ca.Function:
    return make_field_function(GRID)


@pytest.fixture(scope="module")
def sx_derivatives() -> ca.Function:
    """(p, C) -> (value, gradient, Hessian) of the field alone and of field + penalty."""
    p = ca.SX.sym("p", 2)
    c = ca.SX.sym("c", *GRID.shape)
    value = field_expr(p[0], p[1], c, GRID)
    total = value + outside_penalty_expr(p[0], p[1], GRID, weight=3.0)
    hess, grad = ca.hessian(value, p)
    hess_t, grad_t = ca.hessian(total, p)
    return ca.Function("d", [p, c], [value, grad, hess, total, grad_t, hess_t])


# ---------------------------------------------------------------------------------------------
# Fitting


def test_grid_centre_and_covering() -> None:
    assert grid_centre(X_CENTRES, Y_CENTRES) == pytest.approx(CENTRE, abs=1e-12)
    covering = FieldGrid.covering(X_CENTRES, Y_CENTRES)
    assert (covering.x0, covering.y0) == pytest.approx((-1.95, -1.95))
    assert (covering.width, covering.height) == pytest.approx((3.9, 3.9))
    assert covering.shape == (20, 20)
    edges = FieldGrid.covering(X_CENTRES, Y_CENTRES, n_x=12, n_y=16, margin=0.05)
    assert (edges.x0, edges.x1, edges.y0, edges.y1) == pytest.approx((-2.0, 2.0, -2.0, 2.0))
    assert edges.shape == (16, 12)


def test_quadratic_bowl_is_fitted_exactly() -> None:
    # Quadratics lie in the cubic spline space, so the least-squares fit reproduces them.
    peak = (CENTRE[0] + 0.4, CENTRE[1] - 0.7)
    values = bowl(XW, YW, peak)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    assert coeffs.shape == (20, 20)
    np.testing.assert_allclose(field_numpy(XL, YL, coeffs, GRID), values, atol=1e-10)
    rng = np.random.default_rng(1)
    px, py = rng.uniform(-1.95, 1.95, (2, 500))
    expected = bowl(px + CENTRE[0], py + CENTRE[1], peak)
    np.testing.assert_allclose(field_numpy(px, py, coeffs, GRID), expected, atol=1e-10)


def test_low_frequency_sinusoid_is_fitted_tightly() -> None:
    values = np.sin(2 * np.pi * XL / 4.0) * np.cos(2 * np.pi * YL / 5.0)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    err = np.abs(field_numpy(XL, YL, coeffs, GRID) - values).max()
    assert err < 2e-4


@pytest.mark.parametrize("shape", [(20, 20), (40, 40), (12, 30)])
def test_known_coefficients_are_recovered(shape: tuple[int, int]) -> None:
    grid = FieldGrid(n_x=shape[1], n_y=shape[0])
    rng = np.random.default_rng(2)
    truth = rng.normal(size=grid.shape)
    values = field_numpy(XL, YL, truth, grid)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, grid)
    # 40 coefficients on 40 samples has a 2-D condition number ~2.5e7: allow for it.
    np.testing.assert_allclose(coeffs, truth, atol=1e-11 if shape == (20, 20) else 1e-7)


def test_random_smooth_map_matches_at_grid_points() -> None:
    rng = np.random.default_rng(3)
    values = smooth_random_map(rng)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    fitted = field_numpy(XL, YL, coeffs, GRID)
    assert np.abs(fitted - values).max() < 1e-3 * np.abs(values).max()
    # Full resolution interpolates the map.
    full = FieldGrid(n_x=40, n_y=40)
    coeffs_full = fit_coefficients(values, X_CENTRES, Y_CENTRES, full)
    np.testing.assert_allclose(field_numpy(XL, YL, coeffs_full, full), values, atol=1e-10)


def test_fit_operator_is_reused_when_the_grid_moves() -> None:
    # The vessel-centred grid moves every step; its local coordinates (and the cached operator)
    # do not, and the fitted coefficients follow the map, not the world position.
    rng = np.random.default_rng(4)
    values = smooth_random_map(rng)
    first = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    shift = 101.337
    moved = fit_coefficients(values, X_CENTRES + shift, Y_CENTRES - shift, GRID)
    np.testing.assert_allclose(moved, first, atol=1e-9)


def test_smoothing_is_a_small_ridge() -> None:
    rng = np.random.default_rng(5)
    values = smooth_random_map(rng)
    plain = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    # A small ridge barely changes a well-conditioned fit...
    small = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID, smoothing=1e-10)
    np.testing.assert_allclose(small, plain, atol=1e-4)
    # ...a large one shrinks the coefficients.
    large = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID, smoothing=1e-2)
    assert np.linalg.norm(large) < np.linalg.norm(plain)


def test_ill_conditioned_fit_raises_unless_smoothed() -> None:
    # 40 coefficients on a window reaching the cell edges beat against the 40 samples.
    edges = FieldGrid.covering(X_CENTRES, Y_CENTRES, n_x=40, n_y=40, margin=0.05)
    values = smooth_random_map(np.random.default_rng(6))
    with pytest.raises(ValueError, match="ill-conditioned"):
        fit_coefficients(values, X_CENTRES, Y_CENTRES, edges)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, edges, smoothing=1e-10)
    np.testing.assert_allclose(field_numpy(XL, YL, coeffs, edges), values, atol=1e-3)
    # No wild oscillation between the samples.
    fine = np.linspace(-2.0, 2.0, 161)
    fx, fy = np.meshgrid(fine, fine)
    assert np.abs(field_numpy(fx, fy, coeffs, edges)).max() < 1.5 * np.abs(values).max()


# ---------------------------------------------------------------------------------------------
# Symbolic field


def test_sx_numpy_and_mx_agree(field_fn: ca.Function) -> None:
    rng = np.random.default_rng(6)
    coeffs = rng.normal(size=GRID.shape)
    # Inside, on the edges and outside the window.
    edge = 1.95
    pts = np.vstack(
        [rng.uniform(-3.0, 3.0, (200, 2)), [[-edge, -edge], [edge, edge], [edge, -1], [0.5, -edge]]]
    )
    values, grads = field_fn.map(pts.shape[0])(pts.T, coeffs)
    values = np.asarray(values).ravel()
    grads = np.asarray(grads).T
    np.testing.assert_allclose(values, field_numpy(pts[:, 0], pts[:, 1], coeffs, GRID), atol=1e-10)
    np.testing.assert_allclose(
        grads, field_gradient_numpy(pts[:, 0], pts[:, 1], coeffs, GRID), atol=1e-10
    )
    # The same expression built from MX expands to SX and gives the same values.
    p = ca.MX.sym("p", 2)
    c = ca.MX.sym("c", *GRID.shape)
    mx_fn = ca.Function("m", [p, c], [field_expr(p[0], p[1], c, GRID)]).expand()
    assert mx_fn.is_a("SXFunction")
    mx_values = np.asarray(mx_fn.map(pts.shape[0])(pts.T, coeffs)).ravel()
    np.testing.assert_allclose(mx_values, values, atol=1e-12)
    # Numeric coefficients are accepted too.
    x = ca.SX.sym("x")
    direct = ca.Function("f", [x], [field_expr(x, 0.3, coeffs, GRID)])
    assert float(direct(0.2)) == pytest.approx(
        float(field_numpy(0.2, 0.3, coeffs, GRID)), abs=1e-12
    )


def test_numpy_derivatives_are_casadis_ad_of_the_expression() -> None:
    """Value, gradient and Hessian of field_derivatives_numpy (the real-time step's
    linearisation) against CasADi's AD of field_expr, inside, on the edges and outside,
    for one field and for a stack of two with a field index per point."""
    rng = np.random.default_rng(16)
    stack = rng.normal(size=(2, *GRID.shape))
    edge = 1.95
    pts = np.vstack([rng.uniform(-3.0, 3.0, (300, 2)), [[-edge, -edge], [edge, 0.3], [9.0, 0.1]]])
    p, c = ca.SX.sym("p", 2), ca.SX.sym("c", *GRID.shape)
    expr = field_expr(p[0], p[1], c, GRID)
    hess, grad = ca.hessian(expr, p)
    ad = ca.Function("ad", [p, c], [expr, grad, ca.vertcat(hess[0, 0], hess[0, 1], hess[1, 1])])
    which = rng.integers(0, 2, len(pts))
    value, gradient, hessian = field_derivatives_numpy(pts[:, 0], pts[:, 1], stack, GRID, which)
    for i, (q, f) in enumerate(zip(pts, which, strict=True)):
        v, gr, h = (np.asarray(o).ravel() for o in ad(q, stack[f]))
        np.testing.assert_allclose(value[i], v[0], atol=1e-11)
        np.testing.assert_allclose(gradient[i], gr, atol=1e-11)
        if i < 300:  # on an edge CasADi's AD takes half of fmax's two sides (a knot of s)
            np.testing.assert_allclose(hessian[i], h, atol=1e-10)
    one = field_derivatives_numpy(pts[:, 0], pts[:, 1], stack[1], GRID)
    for got, want in zip(
        one, field_derivatives_numpy(*pts.T, stack, GRID, np.ones(len(pts))), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(field_numpy(*pts.T, stack, GRID, which), value, atol=1e-12)
    # Outside the window the extension is linear: no curvature along that axis.
    _, _, far = field_derivatives_numpy([9.0], [0.1], stack[0], GRID)
    assert far[0, 0] == 0.0 and far[0, 2] != 0.0
    with pytest.raises(ValueError, match="stack"):
        field_derivatives_numpy([0.0], [0.0], stack[0], GRID, [0])


def test_gradient_matches_finite_differences(sx_derivatives: ca.Function) -> None:
    rng = np.random.default_rng(7)
    values = smooth_random_map(rng)
    coeffs = fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID)
    eps = 1e-6
    for px, py in rng.uniform(-2.6, 2.6, (50, 2)):
        grad = np.asarray(sx_derivatives([px, py], coeffs)[1]).ravel()
        fd = np.array(
            [
                field_numpy(px + eps, py, coeffs, GRID) - field_numpy(px - eps, py, coeffs, GRID),
                field_numpy(px, py + eps, coeffs, GRID) - field_numpy(px, py - eps, coeffs, GRID),
            ]
        ) / (2 * eps)
        np.testing.assert_allclose(grad, fd, atol=1e-6)


def test_second_derivatives_are_continuous_at_knots(sx_derivatives: ca.Function) -> None:
    rng = np.random.default_rng(8)
    coeffs = rng.normal(size=GRID.shape)
    eps = 1e-9
    for k in range(1, GRID.n_x - 3):
        knot = GRID.x0 + k * GRID.h_x
        py = rng.uniform(-1.9, 1.9)
        left = np.asarray(sx_derivatives([knot - eps, py], coeffs)[2])
        right = np.asarray(sx_derivatives([knot + eps, py], coeffs)[2])
        at = np.asarray(sx_derivatives([knot, py], coeffs)[2])
        np.testing.assert_allclose(left, right, atol=1e-6)
        np.testing.assert_allclose(at, right, atol=1e-6)
    for k in range(1, GRID.n_y - 3):
        knot = GRID.y0 + k * GRID.h_y
        px = rng.uniform(-1.9, 1.9)
        left = np.asarray(sx_derivatives([px, knot - eps], coeffs)[2])
        right = np.asarray(sx_derivatives([px, knot + eps], coeffs)[2])
        np.testing.assert_allclose(left, right, atol=1e-6)
    # The Hessian is not trivially zero (unlike a linear interpolant's).
    assert np.abs(np.asarray(sx_derivatives([0.1, 0.2], coeffs)[2])).max() > 1.0


@pytest.mark.parametrize(
    "edge_point, normal",
    [
        ((GRID.x0, 0.37), (1, 0)),
        ((GRID.x1, -0.81), (1, 0)),
        ((0.52, GRID.y0), (0, 1)),
        ((-1.3, GRID.y1), (0, 1)),
    ],
)
def test_value_plus_penalty_is_c1_across_the_boundary(
    sx_derivatives: ca.Function, edge_point: tuple[float, float], normal: tuple[int, int]
) -> None:
    rng = np.random.default_rng(9)
    coeffs = rng.normal(size=GRID.shape)
    p = np.asarray(edge_point)
    n = np.asarray(normal, dtype=float)
    # Value and gradient of field + penalty: their jumps over [-eps, eps] vanish like eps
    # (bounded by the one-sided Hessians), i.e. no jump in the limit.
    curvature = max(
        np.abs(np.asarray(sx_derivatives(p + s * 1e-6 * n, coeffs)[5])).max() for s in (-1, 1)
    )
    for eps in (1e-6, 1e-9):
        inner = sx_derivatives(p - eps * n, coeffs)
        outer = sx_derivatives(p + eps * n, coeffs)
        on = sx_derivatives(p, coeffs)
        for idx in (3, 4):
            a, b, c = (np.asarray(v[idx]).ravel() for v in (inner, outer, on))
            tol = 2.5 * eps * curvature + 1e-12
            np.testing.assert_allclose(a, b, rtol=0, atol=tol)
            np.testing.assert_allclose(c, b, rtol=0, atol=tol)
    # Gradient against finite differences straddling the edge (the second derivative jumps
    # there, so the central difference is only O(h) accurate).
    h = 1e-7
    fd = (
        float(sx_derivatives(p + h * n, coeffs)[3]) - float(sx_derivatives(p - h * n, coeffs)[3])
    ) / (2 * h)
    grad = np.asarray(sx_derivatives(p, coeffs)[4]).ravel()
    assert grad @ n == pytest.approx(fd, abs=1e-5)


def test_corner_and_far_outside_behaviour(sx_derivatives: ca.Function) -> None:
    rng = np.random.default_rng(10)
    coeffs = rng.normal(size=GRID.shape)
    # The corner is C1 too.
    corner = np.array([GRID.x1, GRID.y1])
    direction = np.array([0.6, 0.8])
    for eps in (1e-7,):
        a = np.asarray(sx_derivatives(corner - eps * direction, coeffs)[4]).ravel()
        b = np.asarray(sx_derivatives(corner + eps * direction, coeffs)[4]).ravel()
        np.testing.assert_allclose(a, b, atol=1e-4)
    # Outside, the field continues linearly with its edge slope.
    py, edge = 0.4, GRID.x1
    slope = field_gradient_numpy(edge, py, coeffs, GRID)[0]
    for dist in (0.1, 1.0, 5.0):
        assert float(field_numpy(edge + dist, py, coeffs, GRID)) == pytest.approx(
            float(field_numpy(edge, py, coeffs, GRID)) + slope * dist, abs=1e-9
        )
    # With a weight above half the edge slopes, the cost -R + penalty points back inside.
    edge_slopes = field_gradient_numpy(edge, np.linspace(GRID.y0, GRID.y1, 41), coeffs, GRID)
    weight = 0.5 * np.abs(edge_slopes).max()
    p = ca.SX.sym("p", 2)
    c = ca.SX.sym("c", *GRID.shape)
    cost = -field_expr(p[0], p[1], c, GRID) + outside_penalty_expr(p[0], p[1], GRID, 2 * weight)
    grad_fn = ca.Function("g", [p, c], [ca.gradient(cost, p)])
    for dist in (0.5, 2.0):
        g = np.asarray(grad_fn([edge + dist, py], coeffs)).ravel()
        assert g[0] > 0.0  # descent direction -g points back towards the window
    # Penalty numeric twin.
    penalty = float(outside_penalty_numpy(GRID.x1 + 1.0, GRID.y0 - 0.5, GRID, 2.0))
    assert penalty == pytest.approx(2.0 * (1 + 0.25))
    assert float(outside_penalty_numpy(0.0, 0.0, GRID, 2.0)) == 0.0


# ---------------------------------------------------------------------------------------------
# In a solver


def test_ipopt_finds_the_peak_and_follows_new_coefficients() -> None:
    c_mat, c_vec = coeffs_symbol(GRID)
    p = ca.SX.sym("p", 2)
    cost = (
        -field_expr(p[0], p[1], c_mat, GRID)
        + outside_penalty_expr(p[0], p[1], GRID, weight=10.0)
        + 1e-6 * ca.sumsqr(p)
    )
    solver = ca.nlpsol(
        "s",
        "ipopt",
        {"x": p, "p": c_vec, "f": cost},
        {"expand": True, "print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}},
    )
    for peak_local in ((0.6, -0.9), (-1.2, 1.1)):
        peak = (CENTRE[0] + peak_local[0], CENTRE[1] + peak_local[1])
        coeffs = fit_coefficients(bowl(XW, YW, peak), X_CENTRES, Y_CENTRES, GRID)
        sol = solver(x0=[0.0, 0.0], p=coeffs_to_vector(coeffs))
        assert solver.stats()["success"]
        np.testing.assert_allclose(np.asarray(sol["x"]).ravel(), peak_local, atol=1e-4)


def test_coeffs_symbol_is_column_major() -> None:
    rng = np.random.default_rng(11)
    coeffs = rng.normal(size=GRID.shape)
    c_mat, c_vec = coeffs_symbol(GRID, sym=ca.MX)
    fn = ca.Function("f", [c_vec], [c_mat])
    np.testing.assert_array_equal(np.asarray(fn(coeffs_to_vector(coeffs))), coeffs)


# ---------------------------------------------------------------------------------------------
# Bad inputs


def test_bad_map_inputs_raise_value_error() -> None:
    values = bowl(XW, YW, CENTRE)
    with pytest.raises(ValueError, match=r"shape .*\(40, 40\).*got \(40, 39\)"):
        fit_coefficients(values[:, :-1], X_CENTRES, Y_CENTRES, GRID)
    with pytest.raises(ValueError, match="shape"):
        fit_coefficients(values.ravel(), X_CENTRES, Y_CENTRES, GRID)
    nan_map = values.copy()
    nan_map[3, 7] = np.nan
    with pytest.raises(ValueError, match="1 non-finite"):
        fit_coefficients(nan_map, X_CENTRES, Y_CENTRES, GRID)
    with pytest.raises(ValueError, match="strictly increasing"):
        fit_coefficients(values, X_CENTRES[::-1], Y_CENTRES, GRID)
    bad_x = X_CENTRES.copy()
    bad_x[5] = np.nan
    with pytest.raises(ValueError, match="x_centres"):
        fit_coefficients(values, bad_x, Y_CENTRES, GRID)
    with pytest.raises(ValueError, match="outside the spline window"):
        fit_coefficients(values, X_CENTRES, Y_CENTRES, FieldGrid(width=3.0, x0=-1.5))
    with pytest.raises(ValueError, match="smoothing"):
        fit_coefficients(values, X_CENTRES, Y_CENTRES, GRID, smoothing=-1.0)
    with pytest.raises(ValueError, match="at least 2"):
        fit_coefficients(values[:, :1], X_CENTRES[:1], Y_CENTRES, GRID)


def test_bad_coefficients_raise_value_error() -> None:
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match=r"\(20, 20\), got \(20, 19\)"):
        field_expr(x, x, ca.SX.sym("c", 20, 19), GRID)
    with pytest.raises(ValueError, match="shape"):
        field_numpy(0.0, 0.0, np.zeros((19, 20)), GRID)
    with pytest.raises(ValueError, match="scalar"):
        field_expr(ca.SX.sym("v", 2), x, ca.SX.sym("c", 20, 20), GRID)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"n_x": 3}, "n_x must be >= 4.*got 3"),
        ({"n_y": 2.5}, "n_y must be an integer"),
        ({"width": 0.0}, "width=0.0"),
        ({"height": -1.0}, "height=-1.0"),
        ({"x0": float("nan")}, "x0 must be finite"),
    ],
)
def test_bad_field_grid_raises_value_error(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        FieldGrid(**kwargs)
