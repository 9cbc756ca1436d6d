"""A learned reward map as a C2-smooth, SX-expandable cost field for a CasADi NMPC.

At every control step the network gives a reward map on a vessel-centred, world-axis-aligned
grid. The MPC needs a smooth field ``R(x, y)`` over that map whose values change every solve
without rebuilding the solver. CasADi's parametric interpolants are either slow (the
``'bspline'`` one refits inside every call, about 2.5 s per solve) or have kinks and a zero
Hessian (``'linear'``), and ``casadi.bspline`` with parametric coefficients cannot be expanded
to SX (about twice this field's solve time, measured on this project's NLP). So this module
writes a tensor-product uniform cubic B-spline out in plain SX operations and makes its
coefficient matrix a solver parameter; the coefficients are fitted outside the solver by two
small matrix products.

Conventions (SI units throughout)
---------------------------------
* **Local frame.** The field lives in coordinates relative to the centre of the map grid,
  ``local = world - centre`` (same axes as the world frame, the map is world-axis-aligned). The
  centre is the midpoint of the first and last cell centres on each axis, see
  :func:`grid_centre`. Because of this the symbolic expression is the same for every map; only
  the coefficients (and, in the MPC, the centre offset used to form ``local``) are parameters.
* **Map layout.** ``values[i, j]`` is the reward at ``(x_centres[j], y_centres[i])``: rows run
  along y, columns along x, shape ``(H, W)``.
* **Coefficient layout.** Coefficients have shape ``(n_y, n_x)``, laid out like the map (row
  index along y), and the field is ``R(x, y) = b_y(y)^T C b_x(x)`` where ``b_x`` (n_x,) and
  ``b_y`` (n_y,) are the uniform cubic B-spline basis vectors of :class:`FieldGrid`'s window.
  A solver parameter vector is column-major (CasADi's order): use :func:`coeffs_to_vector` to
  flatten a numeric ``C`` and :func:`coeffs_symbol` to make the matching symbol.
* **Outside the spline domain** the field is extended *linearly*: each per-axis basis vector is
  continued by its first-order Taylor expansion at the nearest domain edge, so along an axis the
  field continues with the value and slope it has at the edge (bilinearly in the corners). That
  extension is C1 (value and gradient continuous, second derivative jumps at the edge), keeping
  IPOPT's gradients continuous. A linear extension is unbounded, so the MPC cost should add
  :func:`outside_penalty_expr`, a quadratic penalty on the distance outside (also C1, zero inside):
  the cost ``-R + penalty`` then rises again from at most ``slope / (2 * weight)`` beyond the
  edge (``slope`` the field's gradient there), which pulls the vessel back towards the map.

Typical use in a solver (SX, plain ``nlpsol`` with parameters)::

    grid = FieldGrid.covering(x_centres, y_centres)          # once
    c_mat, c_vec = coeffs_symbol(grid)                       # parameter symbols
    centre = ca.SX.sym("centre", 2)                          # parameter: grid centre (world)
    px, py = x[0] - centre[0], x[1] - centre[1]              # local frame
    cost += -field_expr(px, py, c_mat, grid) + outside_penalty_expr(px, py, grid, 10.0)
    ...
    coeffs = fit_coefficients(values, x_centres, y_centres, grid)   # every control step
    p = np.concatenate([..., grid_centre(x_centres, y_centres), coeffs_to_vector(coeffs)])
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError

__all__ = [
    "FieldGrid",
    "coeffs_symbol",
    "coeffs_to_vector",
    "field_expr",
    "field_derivatives_numpy",
    "field_gradient_numpy",
    "field_numpy",
    "fit_coefficients",
    "grid_centre",
    "make_field_function",
    "outside_penalty_expr",
    "outside_penalty_numpy",
]

# Sample positions are rounded to this many decimals (metres) before they key the fit cache, so
# a grid that moves with the vessel (its local coordinates equal up to round-off) hits the cache.
_CACHE_DECIMALS = 9
# Tolerance (m) on map cell centres lying inside the spline domain.
_DOMAIN_TOL = 1e-9
# Largest condition number of the (2-D) collocation operator accepted without smoothing: the
# fit's error then stays below ~1e-6 of the map's scale.
_MAX_CONDITION = 1e10


@dataclass(frozen=True)
class FieldGrid:
    """The spline's coefficient counts and its window in the local (grid-centred) frame.

    The defaults suit the default reward map, 40 x 40 cells of 0.1 m: 20 x 20 coefficients on
    a window spanning the outer cell *centres* (+-1.95 m), where the map has data. A window
    reaching the cell edges (+-2 m) works as well for 20 x 20 but makes the fit ill-conditioned
    as the coefficient count nears the sample count (knots and samples beat; at 40 coefficients
    on 40 samples the per-axis condition number is ~4e8, against ~5e3 on the centre span), so
    use :meth:`covering` to build windows. Beyond the window the field is extended linearly.

    Parameters
    ----------
    n_x, n_y : int
        Numbers of B-spline coefficients along x and y, each >= 4. A uniform cubic spline with
        ``n`` coefficients has ``n - 3`` knot intervals on the window.
    x0, y0 : float
        Lower-left corner of the spline window, m, in the local frame (relative to the grid
        centre, see :func:`grid_centre`).
    width, height : float
        Window size along x and y, m, > 0.

    Raises
    ------
    ConfigurationError
        (a ``ValueError``) for counts below 4, non-integer counts, non-finite values or
        non-positive sizes; the message carries the offending values.
    """

    n_x: int = 20
    n_y: int = 20
    x0: float = -1.95
    y0: float = -1.95
    width: float = 3.9
    height: float = 3.9

    def __post_init__(self) -> None:
        for name in ("n_x", "n_y"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ConfigurationError(f"FieldGrid.{name} must be an integer, got {value!r}")
            if value < 4:
                raise ConfigurationError(
                    f"FieldGrid.{name} must be >= 4 for a cubic B-spline, got {value}"
                )
            object.__setattr__(self, name, int(value))
        for name in ("x0", "y0", "width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigurationError(f"FieldGrid.{name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigurationError(f"FieldGrid.{name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        if self.width <= 0.0 or self.height <= 0.0:
            raise ConfigurationError(
                f"FieldGrid width and height must be > 0 m, got width={self.width}, "
                f"height={self.height}"
            )

    @classmethod
    def covering(
        cls, x_centres: Any, y_centres: Any, n_x: int = 20, n_y: int = 20, margin: float = 0.0
    ) -> FieldGrid:
        """The window spanning a map's cell centres (plus ``margin``), in the local frame.

        Parameters
        ----------
        x_centres : array_like, shape (W,)
            World x of the map's cell centres, m, strictly increasing, W >= 2.
        y_centres : array_like, shape (H,)
            World y of the map's cell centres, m, strictly increasing, H >= 2.
        n_x, n_y : int
            Coefficient counts.
        margin : float
            Extra width beyond the outer cell centres on every side, m, >= 0 (half a cell
            reaches the cell edges; see the class notes on conditioning).

        Returns
        -------
        FieldGrid
            Window centred on :func:`grid_centre`.
        """
        x = _check_axis(x_centres, "x_centres")
        y = _check_axis(y_centres, "y_centres")
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ConfigurationError(f"margin must be finite and >= 0 m, got {margin}")
        half_w = 0.5 * float(x[-1] - x[0]) + margin
        half_h = 0.5 * float(y[-1] - y[0]) + margin
        return cls(n_x=n_x, n_y=n_y, x0=-half_w, y0=-half_h, width=2 * half_w, height=2 * half_h)

    @property
    def x1(self) -> float:
        """Upper x edge of the window, m (local frame)."""
        return self.x0 + self.width

    @property
    def y1(self) -> float:
        """Upper y edge of the window, m (local frame)."""
        return self.y0 + self.height

    @property
    def h_x(self) -> float:
        """Knot spacing along x, m."""
        return self.width / (self.n_x - 3)

    @property
    def h_y(self) -> float:
        """Knot spacing along y, m."""
        return self.height / (self.n_y - 3)

    @property
    def shape(self) -> tuple[int, int]:
        """Coefficient matrix shape ``(n_y, n_x)``."""
        return (self.n_y, self.n_x)


# --------------------------------------------------------------------------------------------
# Uniform cubic B-spline segments. On knot interval i with local parameter u in [0, 1] the four
# non-zero basis functions are B_i .. B_{i+3}; these are their polynomial pieces and
# derivatives with respect to u. Written as plain polynomials (no truncated-power differences)
# so they evaluate without cancellation and vanish exactly off their support.


def _weights(u: Any) -> list[Any]:
    u2 = u * u
    u3 = u2 * u
    return [
        (1 - u) * (1 - u) * (1 - u) / 6,
        (3 * u3 - 6 * u2 + 4) / 6,
        (-3 * u3 + 3 * u2 + 3 * u + 1) / 6,
        u3 / 6,
    ]


def _weights_du(u: Any) -> list[Any]:
    u2 = u * u
    return [
        -(1 - u) * (1 - u) / 2,
        1.5 * u2 - 2 * u,
        -1.5 * u2 + u + 0.5,
        u2 / 2,
    ]


def _weights_d2u(u: Any) -> list[Any]:
    return [1 - u, 3 * u - 2, -3 * u + 1, u]


# --------------------------------------------------------------------------------------------
# Symbolic (CasADi) evaluation


def _basis_casadi(x: Any, a: float, length: float, n: int) -> Any:
    """Extended basis vector (n, 1) at scalar ``x`` (local frame, m), SX or MX.

    Inside ``[a, a + length]``: the cubic B-spline basis. Outside: its first-order Taylor
    expansion at the nearest edge. Both come from one formula: with ``s`` the position in knot
    units and ``sc`` its clamp to the domain, ``b = w(sc) + w'(sc) * (s - sc)``; inside
    ``s - sc == 0`` so value, gradient and Hessian are the spline's, and at the edge the AD
    gradient is exact whatever sub-gradient ``fmax``/``fmin`` pick there.
    """
    m = n - 3
    h = length / m
    s = (x - a) / h
    sc = ca.fmin(ca.fmax(s, 0.0), float(m))
    # Interval index, held to m - 1 so that s == m evaluates the last interval at u = 1. floor
    # has a zero derivative, so AD differentiates only through u.
    i = ca.fmin(ca.floor(sc), float(m - 1))
    u = sc - i
    d = s - sc
    w = [wk + dk * d for wk, dk in zip(_weights(u), _weights_du(u), strict=True)]
    # One comparison per interval, shared by the (up to) four basis functions living on it.
    on = [i == float(c) for c in range(m)]
    entries = []
    for j in range(n):
        # B_j is non-zero on intervals j-3 .. j, where it is segment k = j - interval.
        terms = [ca.if_else(on[j - k], w[k], 0.0) for k in range(4) if 0 <= j - k < m]
        entries.append(functools.reduce(lambda p, q: p + q, terms))
    return ca.vertcat(*entries)


def _as_casadi_scalar(value: Any, name: str) -> Any:
    if isinstance(value, ca.SX | ca.MX | ca.DM):
        if value.shape != (1, 1):
            raise ConfigurationError(f"{name} must be a scalar expression, got shape {value.shape}")
        return value
    if isinstance(value, numbers.Real) or (isinstance(value, np.ndarray) and value.size == 1):
        return ca.DM(float(value))
    raise ConfigurationError(f"{name} must be a CasADi scalar or a real number, got {value!r}")


def field_expr(px: Any, py: Any, coeffs: Any, grid: FieldGrid) -> Any:
    """The field ``R(px, py)`` as a CasADi expression, coefficients symbolic or numeric.

    Parameters
    ----------
    px, py : casadi.SX or casadi.MX (1x1), or float
        Evaluation point in the field's local frame (world minus :func:`grid_centre`), m.
    coeffs : casadi.SX, casadi.MX, casadi.DM or ndarray, shape (n_y, n_x)
        Coefficient matrix, laid out like the map (row index along y); typically a solver
        parameter from :func:`coeffs_symbol`.
    grid : FieldGrid
        Window and coefficient counts the coefficients belong to.

    Returns
    -------
    casadi.SX or casadi.MX (1x1)
        ``b_y(py)^T C b_x(px)``, reward units. Written only with arithmetic, ``fmin``/``fmax``,
        ``floor`` and ``if_else``, so an MX graph expands to SX. C2 inside the window (C2 at the
        knots), linearly extended and C1 outside it; add :func:`outside_penalty_expr` to a cost.

    Raises
    ------
    ConfigurationError
        (a ``ValueError``) when ``coeffs`` is not ``(n_y, n_x)`` or a point is not a scalar.
    """
    px = _as_casadi_scalar(px, "px")
    py = _as_casadi_scalar(py, "py")
    if isinstance(coeffs, np.ndarray):
        coeffs = ca.DM(np.asarray(coeffs, dtype=float))
    if not isinstance(coeffs, ca.SX | ca.MX | ca.DM):
        raise ConfigurationError(
            f"coeffs must be a CasADi matrix or ndarray, got {type(coeffs).__name__}"
        )
    if tuple(coeffs.shape) != grid.shape:
        raise ConfigurationError(
            f"coeffs must have shape (n_y, n_x) = {grid.shape}, got {tuple(coeffs.shape)}"
        )
    bx = _basis_casadi(px, grid.x0, grid.width, grid.n_x)
    by = _basis_casadi(py, grid.y0, grid.height, grid.n_y)
    # (C b_x) first: n_y * n_x products, then n_y more for b_y^T (.).
    return ca.mtimes(by.T, ca.mtimes(coeffs, bx))


def outside_penalty_expr(px: Any, py: Any, grid: FieldGrid, weight: float = 1.0) -> Any:
    """Quadratic penalty on the distance of a point outside the spline window.

    Parameters
    ----------
    px, py : casadi.SX or casadi.MX (1x1), or float
        Point in the local frame, m.
    grid : FieldGrid
        The window.
    weight : float
        Penalty weight, reward units per m^2, >= 0.

    Returns
    -------
    casadi.SX or casadi.MX (1x1)
        ``weight * (dx^2 + dy^2)`` with ``dx``, ``dy`` the per-axis distances outside the window
        (0 inside). C1: zero with zero gradient on the boundary. Add it to a cost that contains
        ``-R``; it dominates the linearly extended field once ``2 * weight * distance`` exceeds
        the field's slope at the edge.
    """
    if not (math.isfinite(weight) and weight >= 0.0):
        raise ConfigurationError(f"weight must be finite and >= 0, got {weight}")
    px = _as_casadi_scalar(px, "px")
    py = _as_casadi_scalar(py, "py")
    dx = ca.fmax(grid.x0 - px, 0.0) + ca.fmax(px - grid.x1, 0.0)
    dy = ca.fmax(grid.y0 - py, 0.0) + ca.fmax(py - grid.y1, 0.0)
    return weight * (dx * dx + dy * dy)


def coeffs_symbol(
    grid: FieldGrid, name: str = "field_coeffs", sym: type = ca.SX
) -> tuple[Any, Any]:
    """A coefficient parameter as a column-major vector and the matching matrix view.

    Parameters
    ----------
    grid : FieldGrid
        Gives the shape.
    name : str
        Symbol name.
    sym : type
        ``casadi.SX`` or ``casadi.MX``.

    Returns
    -------
    matrix : SX or MX, shape (n_y, n_x)
        The coefficients to pass to :func:`field_expr`.
    vector : SX or MX, shape (n_y * n_x, 1)
        The symbol to put in a solver's parameter vector; its numeric value is
        ``coeffs_to_vector(C)``.
    """
    if sym not in (ca.SX, ca.MX):
        raise ConfigurationError(f"sym must be casadi.SX or casadi.MX, got {sym!r}")
    vector = sym.sym(name, grid.n_y * grid.n_x)
    # CasADi reshapes column-major; coeffs_to_vector flattens the same way.
    return ca.reshape(vector, grid.n_y, grid.n_x), vector


def coeffs_to_vector(coeffs: Any) -> np.ndarray:
    """Flatten a coefficient matrix (n_y, n_x) column-major, as CasADi reshapes it.

    Returns
    -------
    ndarray, shape (n_y * n_x,)
        Value for the vector symbol from :func:`coeffs_symbol`.
    """
    return np.asarray(coeffs, dtype=float).ravel(order="F")


def make_field_function(grid: FieldGrid, name: str = "field") -> ca.Function:
    """A CasADi Function evaluating the field and its gradient.

    Parameters
    ----------
    grid : FieldGrid
        Window and coefficient counts.
    name : str
        Function name.

    Returns
    -------
    casadi.Function
        SX function ``(p[2], coeffs[n_y, n_x]) -> (value[1], grad[2])``; ``p`` in the local
        frame (m), ``grad`` = ``(dR/dx, dR/dy)`` in reward units per m. Called with SX arguments
        it inlines into the caller's graph.
    """
    p = ca.SX.sym("p", 2)
    coeffs = ca.SX.sym("coeffs", grid.n_y, grid.n_x)
    value = field_expr(p[0], p[1], coeffs, grid)
    grad = ca.gradient(value, p)
    return ca.Function(name, [p, coeffs], [value, grad], ["p", "coeffs"], ["value", "grad"])


# --------------------------------------------------------------------------------------------
# Numeric evaluation (same formulas, vectorised)


def _local_basis(
    x: np.ndarray, a: float, length: float, n: int
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The four basis functions that do not vanish at each point ``x`` (P,) (m): the index
    of the first (P,) and their values and first and second x-derivatives, each (P, 4).

    Mirrors :func:`_basis_casadi` exactly, so SX and numpy agree to round-off, derivatives
    included: they are what CasADi's AD gives for that expression.
    """
    m = n - 3
    h = length / m
    s = (np.asarray(x, dtype=float).ravel() - a) / h
    sc = np.clip(s, 0.0, float(m))
    i = np.minimum(np.floor(sc), m - 1).astype(np.intp)
    u = sc - i
    d = s - sc
    powers = u[:, None] ** np.arange(4)
    du = powers @ _POLY_DU
    value = powers @ _POLY + du * d[:, None]
    # d/dx of w(sc) + w'(sc) (s - sc) is w'(sc) / h on both sides (sc' is 1 or 0); the
    # second derivative is w''(sc) / h^2 inside (sc' = 1) and zero outside, where the
    # extension is linear.
    inside = (d == 0.0) / (h * h)
    return i, (value, du / h, (powers @ _POLY_D2U) * inside[:, None])


def _polynomial(weights: Any) -> np.ndarray:
    """Coefficients (4 powers of u, 4 basis functions) of cubic pieces ``weights(u)``,
    recovered from their values at four points (so the pieces are written once)."""
    nodes = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    values = np.stack([np.asarray(w, dtype=float) for w in weights(nodes)], axis=-1)
    return np.linalg.solve(nodes[:, None] ** np.arange(4), values)


_POLY, _POLY_DU, _POLY_D2U = (_polynomial(f) for f in (_weights, _weights_du, _weights_d2u))


def _basis_matrix(x: np.ndarray, a: float, length: float, n: int) -> np.ndarray:
    """The (extended) basis at points ``x`` (P,) as a dense matrix (P, n)."""
    i, (value, _, _) = _local_basis(x, a, length, n)
    basis = np.zeros((value.shape[0], n))
    np.put_along_axis(basis, i[:, None] + np.arange(4), value, axis=1)
    return basis


def _windows(
    coeffs: np.ndarray, iy: np.ndarray, ix: np.ndarray, which: np.ndarray | None = None
) -> np.ndarray:
    """The 4 x 4 coefficients (P, 4, 4) that act at each point (of coefficient matrix
    ``which[p]`` of a stack)."""
    four = np.arange(4)
    rows, cols = (iy[:, None] + four)[:, :, None], (ix[:, None] + four)[:, None, :]
    return coeffs[rows, cols] if which is None else coeffs[which[:, None, None], rows, cols]


def _check_coeffs(coeffs: Any, grid: FieldGrid) -> np.ndarray:
    c = np.asarray(coeffs, dtype=float)
    if c.shape != grid.shape:
        raise ConfigurationError(f"coeffs must have shape (n_y, n_x) = {grid.shape}, got {c.shape}")
    return c


def _coefficient_stack(coeffs: Any, grid: FieldGrid, which: Any) -> tuple[np.ndarray, Any]:
    """``coeffs`` checked: one matrix (``which`` None) or a stack (F, n_y, n_x) with the
    field index of each point."""
    if which is None:
        return _check_coeffs(coeffs, grid), None
    c, which = np.asarray(coeffs, dtype=float), np.asarray(which, dtype=np.intp).ravel()
    if c.ndim != 3 or c.shape[1:] != grid.shape:
        raise ConfigurationError(
            f"a coefficient stack must have shape (F, {grid.n_y}, {grid.n_x}), got {c.shape}"
        )
    return c, which


def _eval_numpy(
    px: Any, py: Any, coeffs: Any, grid: FieldGrid, order_x: int, order_y: int, which=None
) -> np.ndarray:
    c, which = _coefficient_stack(coeffs, grid, which)
    x, y = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
    ix, bx = _local_basis(x, grid.x0, grid.width, grid.n_x)
    iy, by = _local_basis(y, grid.y0, grid.height, grid.n_y)
    window = _windows(c, iy, ix, which)
    return np.einsum("pa,pab,pb->p", by[order_y], window, bx[order_x]).reshape(x.shape)


def field_numpy(px: Any, py: Any, coeffs: Any, grid: FieldGrid, which: Any = None) -> np.ndarray:
    """The field at many points, vectorised; the same function as :func:`field_expr`.

    Parameters
    ----------
    px, py : array_like, broadcastable
        Points in the local frame, m.
    coeffs : array_like, shape (n_y, n_x), or (F, n_y, n_x) with ``which``
        Coefficients from :func:`fit_coefficients`, or a stack of several fields'.
    grid : FieldGrid
        Window and coefficient counts.
    which : array_like of int, optional
        With a stack: the field each point (of the flattened broadcast points) is taken in.

    Returns
    -------
    ndarray, shape broadcast(px, py)
        Field values, reward units (linearly extended outside the window).
    """
    return _eval_numpy(px, py, coeffs, grid, 0, 0, which)


def field_gradient_numpy(px: Any, py: Any, coeffs: Any, grid: FieldGrid) -> np.ndarray:
    """Gradient of the field at many points.

    Parameters
    ----------
    px, py : array_like, broadcastable
        Points in the local frame, m.
    coeffs : array_like, shape (n_y, n_x)
        Coefficients.
    grid : FieldGrid
        Window and coefficient counts.

    Returns
    -------
    ndarray, shape broadcast(px, py) + (2,)
        ``(dR/dx, dR/dy)``, reward units per m.
    """
    gx = _eval_numpy(px, py, coeffs, grid, 1, 0)
    gy = _eval_numpy(px, py, coeffs, grid, 0, 1)
    return np.stack([gx, gy], axis=-1)


def field_derivatives_numpy(
    px: Any, py: Any, coeffs: Any, grid: FieldGrid, which: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The field, its gradient and its Hessian at many points (the NMPC's real-time step
    linearises the field with these instead of differentiating it symbolically).

    Parameters
    ----------
    px, py : array_like, shape (P,)
        Points in the local frame, m.
    coeffs : array_like, shape (n_y, n_x), or (F, n_y, n_x) with ``which``
        Coefficients, or a stack of several fields' coefficients on the same grid.
    grid : FieldGrid
        Window and coefficient counts.
    which : array_like of int, shape (P,), optional
        With a stack: the field each point is taken in.

    Returns
    -------
    value : ndarray, shape (P,)
        Reward units.
    gradient : ndarray, shape (P, 2)
        ``(dR/dx, dR/dy)``, reward units per m.
    hessian : ndarray, shape (P, 3)
        ``(d2R/dx2, d2R/dxdy, d2R/dy2)``, reward units per m^2; zero along an axis outside
        the window, where the field is extended linearly (CasADi's AD of :func:`field_expr`
        gives the same).
    """
    c, which = _coefficient_stack(coeffs, grid, which)
    ix, bx = _local_basis(px, grid.x0, grid.width, grid.n_x)
    iy, by = _local_basis(py, grid.y0, grid.height, grid.n_y)
    window = _windows(c, iy, ix, which)
    cx = [np.einsum("pab,pb->pa", window, b) for b in bx]  # C b_x, C b_x', C b_x''

    def ev(oy: int, ox: int) -> np.ndarray:
        return np.einsum("pa,pa->p", by[oy], cx[ox])

    gradient = np.stack([ev(0, 1), ev(1, 0)], axis=-1)
    hessian = np.stack([ev(0, 2), ev(1, 1), ev(2, 0)], axis=-1)
    return ev(0, 0), gradient, hessian


def outside_penalty_numpy(px: Any, py: Any, grid: FieldGrid, weight: float = 1.0) -> np.ndarray:
    """Numeric twin of :func:`outside_penalty_expr`, vectorised; shape broadcast(px, py)."""
    x, y = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
    dx = np.maximum(grid.x0 - x, 0.0) + np.maximum(x - grid.x1, 0.0)
    dy = np.maximum(grid.y0 - y, 0.0) + np.maximum(y - grid.y1, 0.0)
    return weight * (dx * dx + dy * dy)


# --------------------------------------------------------------------------------------------
# Fitting


def _check_axis(values: Any, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or a.size < 2:
        raise ConfigurationError(f"{name} must be 1-D with at least 2 entries, got shape {a.shape}")
    # Runs every control step, so kept cheap: a NaN anywhere fails the comparison, and an
    # increasing sequence can only hold an infinity at its ends.
    if not (math.isfinite(a[0]) and math.isfinite(a[-1])):
        raise ConfigurationError(f"{name} contains non-finite values")
    if not (a[1:] > a[:-1]).all():
        raise ConfigurationError(f"{name} must be strictly increasing (and free of NaN)")
    return a


def grid_centre(x_centres: Any, y_centres: Any) -> tuple[float, float]:
    """Origin of the field's local frame: midpoint of the first and last cell centres.

    Parameters
    ----------
    x_centres : array_like, shape (W,)
        World x of cell centres, m.
    y_centres : array_like, shape (H,)
        World y of cell centres, m.

    Returns
    -------
    (cx, cy) : tuple of float
        World coordinates of the grid centre, m; ``local = world - (cx, cy)``.
    """
    x = _check_axis(x_centres, "x_centres")
    y = _check_axis(y_centres, "y_centres")
    return float(0.5 * (x[0] + x[-1])), float(0.5 * (y[0] + y[-1]))


@dataclass(frozen=True)
class _AxisSvd:
    """Thin SVD of one axis's collocation matrix ``B = U diag(s) V^T`` (samples x n)."""

    ut: np.ndarray  # (r, samples)
    s: np.ndarray  # (r,)
    v: np.ndarray  # (n, r)


@functools.lru_cache(maxsize=64)
def _axis_svd(key: bytes, a: float, length: float, n: int) -> _AxisSvd:
    b = _basis_matrix(np.frombuffer(key, dtype=float), a, length, n)
    u, s, vt = np.linalg.svd(b, full_matrices=False)
    out = _AxisSvd(ut=u.T.copy(), s=s, v=vt.T.copy())
    for arr in (out.ut, out.s, out.v):
        arr.setflags(write=False)  # shared through the cache
    return out


@functools.lru_cache(maxsize=64)
def _fit_operators(
    key_x: bytes, key_y: bytes, grid: FieldGrid, smoothing: float
) -> tuple[np.ndarray, ...]:
    """Cached fit operators: ``(A_y, A_x)`` unregularised, else ``(Vy, Uy^T, F, Ux, Vx^T)``.

    The tensor-product collocation operator ``B_y (x) B_x`` has singular values
    ``s_y[i] * s_x[j]``, so its pseudo-inverse and its Tikhonov-regularised inverse are both
    per-axis SVD factors around an elementwise filter ``F``. Without regularisation ``F`` is
    ``1 / (s_y s_x^T)``, which is separable, and the fit collapses to two matmuls with the
    per-axis pseudo-inverses.
    """
    sx = _axis_svd(key_x, grid.x0, grid.width, grid.n_x)
    sy = _axis_svd(key_y, grid.y0, grid.height, grid.n_y)
    prod = np.outer(sy.s, sx.s)
    p_max = prod.max()
    if smoothing == 0.0:
        condition = p_max / prod.min() if prod.min() > 0.0 else math.inf
        if condition > _MAX_CONDITION:
            raise ConfigurationError(
                f"fitting {grid.n_y} x {grid.n_x} coefficients on window "
                f"x [{grid.x0:.6g}, {grid.x1:.6g}] m, y [{grid.y0:.6g}, {grid.y1:.6g}] m to a "
                f"{len(key_y) // 8} x {len(key_x) // 8} map is ill-conditioned (condition number "
                f"{condition:.3g} > {_MAX_CONDITION:.0e}): use fewer coefficients, a window over "
                "the cell centres (FieldGrid.covering) or smoothing > 0"
            )
        ops: tuple[np.ndarray, ...] = (
            (sy.v / sy.s) @ sy.ut,
            (sx.v / sx.s) @ sx.ut,
        )
    else:
        filt = prod / (prod * prod + smoothing * p_max * p_max)
        ops = (sy.v, sy.ut, filt, sx.ut.T.copy(), sx.v.T.copy())
    for op in ops:
        op.setflags(write=False)
    return ops


def fit_coefficients(
    values: Any,
    x_centres: Any,
    y_centres: Any,
    grid: FieldGrid,
    smoothing: float = 0.0,
) -> np.ndarray:
    """Least-squares fit of the spline to a reward map, from cached operators.

    Solves ``min_C ||B_y C B_x^T - V||_F^2 + smoothing * p^2 ||C||_F^2`` exactly, with ``B_x``
    (W, n_x) and ``B_y`` (H, n_y) the collocation matrices at the cell centres (local frame)
    and ``p`` the largest singular value of ``B_y (x) B_x``. The factors depend only on the
    sample positions relative to the grid centre, the window and the counts, so they are
    computed once and cached: a vessel-centred grid that moves every control step reuses them.
    Without smoothing (the default) the fit is ``C = A_y V A_x^T`` with the per-axis
    pseudo-inverses, two small matmuls (the minimum-norm solution where a count exceeds the
    samples); with smoothing it is four matmuls and an elementwise filter.

    Parameters
    ----------
    values : array_like, shape (H, W)
        Reward map; ``values[i, j]`` at ``(x_centres[j], y_centres[i])``. Must be finite.
    x_centres : array_like, shape (W,)
        World x of cell centres, m, strictly increasing.
    y_centres : array_like, shape (H,)
        World y of cell centres, m, strictly increasing.
    grid : FieldGrid
        Spline window (local frame) and coefficient counts; every cell centre, taken relative to
        :func:`grid_centre`, must lie inside the window.
    smoothing : float
        Relative ridge (Tikhonov) weight, dimensionless, >= 0. It damps the coefficient
        patterns the samples barely see (2-D singular value below ``sqrt(smoothing) * p``) and
        leaves well-observed ones almost unchanged; 1e-8 .. 1e-4 is a small ridge. Required for
        ill-conditioned configurations.

    Returns
    -------
    ndarray, shape (n_y, n_x)
        Coefficients for :func:`field_expr` / :func:`field_numpy` (flatten with
        :func:`coeffs_to_vector` for a solver parameter vector).

    Raises
    ------
    ConfigurationError
        (a ``ValueError``) for a map whose shape does not match the coordinates, non-finite
        values, non-increasing coordinates, cell centres outside the window, a negative
        smoothing, or (without smoothing) a condition number above 1e10.
    """
    v = np.asarray(values, dtype=float)
    x = _check_axis(x_centres, "x_centres")
    y = _check_axis(y_centres, "y_centres")
    if v.ndim != 2 or v.shape != (y.size, x.size):
        raise ConfigurationError(
            f"values must have shape (len(y_centres), len(x_centres)) = ({y.size}, {x.size}), "
            f"got {v.shape}"
        )
    if not np.isfinite(v).all():
        bad = int(np.count_nonzero(~np.isfinite(v)))
        raise ConfigurationError(f"values contains {bad} non-finite entries (NaN or inf)")
    if not (math.isfinite(smoothing) and smoothing >= 0.0):
        raise ConfigurationError(f"smoothing must be finite and >= 0, got {smoothing}")
    lx = np.round(x - 0.5 * (x[0] + x[-1]), _CACHE_DECIMALS)
    ly = np.round(y - 0.5 * (y[0] + y[-1]), _CACHE_DECIMALS)
    for name, local, lo, hi in (
        ("x_centres", lx, grid.x0, grid.x1),
        ("y_centres", ly, grid.y0, grid.y1),
    ):
        if local[0] < lo - _DOMAIN_TOL or local[-1] > hi + _DOMAIN_TOL:
            raise ConfigurationError(
                f"{name} span [{local[0]:.6g}, {local[-1]:.6g}] m about the grid centre lies "
                f"outside the spline window [{lo:.6g}, {hi:.6g}] m"
            )
    ops = _fit_operators(lx.tobytes(), ly.tobytes(), grid, float(smoothing))
    if len(ops) == 2:
        return ops[0] @ v @ ops[1].T
    vy, uty, filt, ux, vxt = ops
    return vy @ ((uty @ v @ ux) * filt) @ vxt
