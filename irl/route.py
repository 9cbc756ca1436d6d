"""The learned route: a coarse maximum-entropy IRL cost over the whole basin, and its soft value.

Why: the vessel-centred reward window (:mod:`irl.model`) sees 4 m around the hull, so the way to
a goal farther off came from geometry (``cost_to_go``'s shortest path). Demonstrations that keep
harbour rules (:mod:`asv.expert_rules`) choose their way by more than length: the starboard half
of the waterway, room from moored hulls, the bay's axis. This module learns that choice from
the same demonstrations, over the whole basin, so that the NMPC's route is learned too.

Model (a linear cost, Ziebart et al.'s MaxEnt IRL on a lattice)
---------------------------------------------------------------
* A lattice of ``resolution``-m cells over the basin (:class:`BasinMDP`); a cell is free where
  its centre keeps ``min_clearance`` from every obstacle. Eight moves; a move of length ``l``
  (m) into cell ``s'`` costs ``l * c(s')``. The goal cell (the docking target's) absorbs.
* ``c(s) = floor + w . f(s)`` per metre, with the non-negative features
  :data:`ROUTE_FEATURES` of the cell centre (:func:`route_features`: plain geometry of the
  harbour, none of them a rule's threshold) and weights ``w >= 0``. The floor
  (:func:`cost_floor`) makes every backup a contraction, so the soft value exists for any
  weights. Linear in ``w``, the negative log-likelihood is convex (a log-partition function of
  a linear reward): the fit finds the one optimum. (A log-linear ``floor + exp(w . f)`` was
  tried first; its fit stopped at a local optimum 1.9 nats per demonstration worse than the
  weights that drew the data.)
* Soft value ``V(s) = log sum_paths exp(-cost(path))`` over the paths from ``s`` into the goal:
  the first-exit soft Bellman equation ``V(s) = logsumexp_a [-l_a c(s'_a) + V(s'_a)]``,
  ``V(goal) = 0``. :func:`soft_value` solves it as ``V = -D + log Y``: ``D`` the hard least
  cost (Dijkstra), ``Y`` the desirability rescaled by ``exp(D)`` (fixed-point iteration, no
  underflow). The path distribution is ``P(path) = exp(-cost(path) - V(start))``.
* Training (:func:`train_route`) minimises the demonstrations' negative log-likelihood plus an
  L2 term on the weights but length's, by L-BFGS-B (scipy, ``w >= 0``). The gradient is exact: the
  demonstrated minus the expected length-weighted feature counts of the cells entered, the
  expectation from the visitation of the MaxEnt policy (a sparse linear solve,
  :func:`expected_entries`).

Pace (how fast, where): a route says nothing of speed, and the harbour-master slows down near
moored hulls and in the bay. :func:`fit_pace` learns the demonstrations' upper speed (a
quantile of it) as a log-linear function of the pace features (:data:`PACE_FEATURES`), an
exact linear programme; it travels in the same model file.

The NMPC uses the cost as the ``cost_to_go`` term's ``learned_route`` (:mod:`mpc.costs`): the
route is the least-cost path under ``c`` on the term's fine lattice (the zero-temperature limit
of the soft value; docs/irl.md, "The learned route", says why that form). The ``slow_zone``
term's ``learned_pace`` keeps the learned pace where it is below the learned cruise.

Route model files are JSON (:func:`save_route`, :func:`load_route`): untrusted input, bounded
and checked, never executed.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from scipy.optimize import minimize
from scipy.sparse import coo_matrix, identity
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import splu

from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.planner import ClearanceField
from asv.rules import bay_mouth_y, goal_direction, vessel_polygons
from asv.untrusted import check_shape, read_text

__all__ = [
    "ROUTE_FEATURES",
    "PACE_FEATURES",
    "pace_features",
    "fit_pace",
    "SHIPPED_ROUTES",
    "RouteModel",
    "BasinMDP",
    "RouteTrainConfig",
    "cost_floor",
    "route_features",
    "soft_value",
    "expected_entries",
    "greedy_route",
    "demo_cells",
    "train_route",
    "save_route",
    "load_route",
]

#: The cell features, in the order of a model's weights. ``length``: 1 (the cost of a metre);
#: ``near_obstacle``: exp(-clearance / 0.5 m); ``near_vessel``: exp(-distance to the nearest
#: moored, alongside or anchored hull / 1 m); ``off_starboard_lane``, ``off_port_lane``: the
#: lateral distance from the centre line of the waterway's starboard (port) half for travel
#: towards the goal, in quarter widths, clipped to 1 (0 on that line, 1 on the waterway's
#: centre line and beyond, and outside the waterway); ``off_bay_axis``: near the goal bay's
#: mouth (exp(-distance from it / 1 m)), the distance from the bay's axis in bay half-widths,
#: clipped to 1. All in [0, 1].
ROUTE_FEATURES = (
    "length",
    "near_obstacle",
    "near_vessel",
    "off_starboard_lane",
    "off_port_lane",
    "off_bay_axis",
)

#: The route models that ship with the project (irl/models/README.md says how each was made).
SHIPPED_ROUTES = {
    "route-rules": Path(__file__).parent / "models" / "route-rules.json",
    "route-expert": Path(__file__).parent / "models" / "route-expert.json",
}

_MAGIC = "asv-docking-route"
_SCHEMA = 1
#: Largest route weight (1/m): a metre of such water costs a thousand metres of open water.
MAX_ROUTE_WEIGHT = 1000.0
#: Largest |pace weight| (log m/s per unit feature): exp(20) is beyond any vessel's speed.
MAX_PACE_WEIGHT = 20.0
#: Coarsest and finest training lattices, m (a 30 m basin at 0.25 m is 14,400 cells).
RESOLUTION_RANGE = (0.2, 1.0)
#: Most cells of a basin lattice (a 250 m x 250 m basin at 0.5 m; the shipped families have
#: under 3,000): the soft value's sweeps and the visitation's LU grow with it.
MAX_BASIN_CELLS = 250_000
#: Bound on route-model files, bytes (a model is well under 2 KiB).
MAX_ROUTE_BYTES = 64 * 1024

# Eight moves (di, dj) and their lengths in cells.
_MOVES = tuple(
    (di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)
)


def cost_floor(resolution: float) -> float:
    """Least cost per metre (1/m) that makes the soft backup a contraction on this lattice.

    With ``c >= floor`` the weights of one backup sum to at most
    ``4 exp(-floor r) + 4 exp(-floor r sqrt 2) = 0.87`` (``floor r = 1.9``): the soft value is
    finite and value iteration converges geometrically, whatever the learned weights.
    """
    return 1.9 / float(resolution)


# ------------------------------------------------------------------------------- features
def route_features(scenario: Scenario, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """The route features (:data:`ROUTE_FEATURES`) at the points (``xx``, ``yy``).

    Parameters
    ----------
    scenario : asv.harbour.Scenario
    xx, yy : ndarray, same shape S
        Point coordinates, m.

    Returns
    -------
    ndarray, shape (F, *S)
        F = len(ROUTE_FEATURES), float64.
    """
    xx, yy = np.broadcast_arrays(np.asarray(xx, dtype=float), np.asarray(yy, dtype=float))
    points = shapely.points(xx, yy)
    union = scenario.obstacle_union
    clearance = shapely.distance(union, points) if not union.is_empty else np.full(xx.shape, 1e3)
    inside = shapely.contains_xy(union, xx, yy) if not union.is_empty else np.zeros(xx.shape, bool)
    clearance = np.where(inside, 0.0, clearance)
    vessels = vessel_polygons(scenario)
    if vessels:
        near_vessel = np.exp(-shapely.distance(shapely.union_all(vessels), points) / 1.0)
    else:
        near_vessel = np.zeros(xx.shape)
    half = scenario.config.waterway_width / 2
    direction = goal_direction(scenario, xx)
    quarter = half / 2
    in_waterway = np.abs(yy) < half

    def off_lane(side: float) -> np.ndarray:
        lane_y = side * direction * quarter  # side -1: starboard (south going east)
        return np.where(in_waterway, np.minimum(np.abs(yy - lane_y) / quarter, 1.0), 1.0)

    tx = scenario.target[0]
    mouth = bay_mouth_y(scenario)
    bay_half = scenario.config.bay_width / 2
    off_axis = np.minimum(np.abs(xx - tx) / bay_half, 1.0) * np.exp(
        -np.hypot(xx - tx, yy - mouth) / 1.0
    )
    return np.stack(
        [
            np.ones(xx.shape),
            np.exp(-clearance / 0.5),
            near_vessel,
            off_lane(-1.0),
            off_lane(1.0),
            off_axis,
        ]
    )


#: The pace features, in the order of a model's pace weights: a constant, the distance to the
#: nearest moored, alongside or anchored hull at three scales (exp(-d / 0.5, 1, 2 m)), the goal
#: bay (1 inside, exp(-d / 0.5 m) outside) and the distance to the target at two scales
#: (exp(-d / 1, 3 m)). Plain geometry again: no rule's radius or limit is among them.
PACE_FEATURES = (
    "constant",
    "vessel_0.5m",
    "vessel_1m",
    "vessel_2m",
    "goal_bay",
    "target_1m",
    "target_3m",
)


def pace_features(scenario: Scenario, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """The pace features (:data:`PACE_FEATURES`) at the points, shape (P, *S)."""
    xx, yy = np.broadcast_arrays(np.asarray(xx, dtype=float), np.asarray(yy, dtype=float))
    points = shapely.points(xx, yy)
    vessels = vessel_polygons(scenario)
    d_vessel = (
        shapely.distance(shapely.union_all(vessels), points) if vessels else np.full(xx.shape, 1e3)
    )
    d_bay = shapely.distance(scenario.goal_polygon, points)
    d_target = np.hypot(xx - scenario.target[0], yy - scenario.target[1])
    return np.stack(
        [
            np.ones(xx.shape),
            np.exp(-d_vessel / 0.5),
            np.exp(-d_vessel / 1.0),
            np.exp(-d_vessel / 2.0),
            np.exp(-d_bay / 0.5),
            np.exp(-d_target / 1.0),
            np.exp(-d_target / 3.0),
        ]
    )


def _check_weights(weights, names, what: str, low: float, high: float) -> tuple[float, ...]:
    weights = tuple(weights)
    ok = len(weights) == len(names) and all(
        not isinstance(w, bool)
        and isinstance(w, int | float)
        and math.isfinite(w)
        and low <= w <= high
        for w in weights
    )
    if not ok:
        # A file may hold thousands of values: name the count then, not the values.
        got = repr(weights) if len(weights) <= len(names) else f"{len(weights)} values"
        raise ConfigurationError(
            f"a {what} needs {len(names)} finite weights from {low:g} to {high:g} "
            f"({', '.join(names)}), got {got}"
        )
    return tuple(float(w) for w in weights)


# ---------------------------------------------------------------------------------- model
@dataclass(frozen=True)
class RouteModel:
    """A learned route cost ``c(s) = floor + weights . f(s)`` per metre, and its pace.

    Attributes
    ----------
    weights : tuple of float, len F
        One per :data:`ROUTE_FEATURES` entry, 1/m, from 0 to :data:`MAX_ROUTE_WEIGHT`.
    resolution : float
        The training lattice, m; the floor is :func:`cost_floor` of it.
    pace : tuple of float, len P, optional
        The learned pace (:data:`PACE_FEATURES`): the demonstrations' upper speed, ``pace_limit``.
    trained_on : dict
        What it was trained on (dataset, expert, counts, final NLL): provenance, not used.
    """

    weights: tuple[float, ...]
    resolution: float = 0.5
    trained_on: dict = field(default_factory=dict, compare=False)
    pace: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "weights",
            _check_weights(self.weights, ROUTE_FEATURES, "route model", 0.0, MAX_ROUTE_WEIGHT),
        )
        if self.pace is not None:
            pace = _check_weights(
                self.pace, PACE_FEATURES, "pace", -MAX_PACE_WEIGHT, MAX_PACE_WEIGHT
            )
            object.__setattr__(self, "pace", pace)
        lo, hi = RESOLUTION_RANGE
        r = self.resolution
        if isinstance(r, bool) or not isinstance(r, int | float) or not lo <= r <= hi:
            raise ConfigurationError(f"route resolution must be in [{lo}, {hi}] m, got {r!r}")

    @property
    def floor(self) -> float:
        return cost_floor(self.resolution)

    def cost(self, features: np.ndarray) -> np.ndarray:
        """Cost per metre (F, *S) -> (*S), 1/m."""
        return self.floor + np.tensordot(np.asarray(self.weights), features, axes=1)

    def weight(self, name: str) -> float:
        return self.weights[ROUTE_FEATURES.index(name)]

    def pace_limit(self, features: np.ndarray) -> np.ndarray:
        """The learned upper speed (m/s) at points with pace features (P, *S) -> (*S).

        ``exp(pace . g)``: the quantile of the demonstrated speed that :func:`fit_pace` fitted.

        Raises
        ------
        ConfigurationError
            The model has no pace.
        """
        if self.pace is None:
            raise ConfigurationError("this route model has no learned pace (train-route fits one)")
        return np.exp(np.tensordot(np.asarray(self.pace), features, axes=1))

    @property
    def cruise(self) -> float:
        """The learned pace far from every hull and the target (its constant alone), m/s."""
        if self.pace is None:
            raise ConfigurationError("this route model has no learned pace (train-route fits one)")
        return math.exp(self.pace[0])


# -------------------------------------------------------------------------------- the MDP
@dataclass(frozen=True)
class BasinMDP:
    """The basin lattice of one scenario: free cells, features and the goal cell.

    Attributes
    ----------
    x0, y0 : float
        Coordinates of cell (0, 0)'s centre, m; cell (i, j) is at (x0 + j r, y0 + i r).
    resolution : float
        r, m.
    free : ndarray (H, W) bool
    features : ndarray (F, H, W)
    goal : tuple (i, j)
    """

    x0: float
    y0: float
    resolution: float
    free: np.ndarray
    features: np.ndarray
    goal: tuple[int, int]

    @classmethod
    def build(
        cls, scenario: Scenario, resolution: float = 0.5, min_clearance: float = 0.15
    ) -> BasinMDP:
        """The lattice of ``scenario`` (``min_clearance``: about the half beam, m)."""
        lo, hi = RESOLUTION_RANGE
        if not lo <= resolution <= hi:
            raise ConfigurationError(f"route resolution must be in [{lo}, {hi}] m")
        x0, y0, x1, y1 = scenario.config.bounds
        cells = (math.floor((x1 - x0) / resolution) + 1) * (math.floor((y1 - y0) / resolution) + 1)
        if cells > MAX_BASIN_CELLS:
            raise ConfigurationError(
                f"the basin is {x1 - x0:g} m x {y1 - y0:g} m: {cells} cells of {resolution} m, "
                f"more than a route lattice may have ({MAX_BASIN_CELLS}); use a coarser one"
            )
        field_ = ClearanceField(scenario, resolution)
        xx, yy = field_.lattice_points()
        free = field_.values >= min_clearance
        goal = cls._index(field_.x0, field_.y0, resolution, free.shape, *scenario.target[:2])
        free[goal] = True
        return cls(field_.x0, field_.y0, resolution, free, route_features(scenario, xx, yy), goal)

    @functools.cached_property
    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The valid moves (:func:`_edges`), built once: every soft value of a fit needs them."""
        return _edges(self)

    @staticmethod
    def _index(x0, y0, r, shape, x, y) -> tuple[int, int]:
        i = min(max(int(round((y - y0) / r)), 0), shape[0] - 1)
        j = min(max(int(round((x - x0) / r)), 0), shape[1] - 1)
        return i, j

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """The cell (i, j) whose centre is nearest (x, y) (clamped to the lattice)."""
        return self._index(self.x0, self.y0, self.resolution, self.free.shape, x, y)

    def centre(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + j * self.resolution, self.y0 + i * self.resolution


def _edges(mdp: BasinMDP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The valid moves of ``mdp``: flat source and destination cell indices and lengths (m).

    A move goes from a free cell other than the goal (which absorbs) to a free neighbour.
    """
    n_rows, n_cols = mdp.free.shape
    index = np.arange(n_rows * n_cols).reshape(n_rows, n_cols)
    source_ok = mdp.free.copy()
    source_ok[mdp.goal] = False
    src, dst, length = [], [], []
    for di, dj, cells in _MOVES:
        a = (slice(max(0, -di), n_rows - max(0, di)), slice(max(0, -dj), n_cols - max(0, dj)))
        b = (slice(max(0, di), n_rows - max(0, -di)), slice(max(0, dj), n_cols - max(0, -dj)))
        ok = source_ok[a] & mdp.free[b]
        src.append(index[a][ok])
        dst.append(index[b][ok])
        length.append(np.full(int(ok.sum()), cells * mdp.resolution))
    return np.concatenate(src), np.concatenate(dst), np.concatenate(length)


@dataclass(frozen=True)
class _Solved:
    """The soft value of one cost map and what the visitation needs of it."""

    value: np.ndarray  # (H, W), -inf where no path leads to the goal
    src: np.ndarray  # moves among the cells that reach the goal: flat indices
    dst: np.ndarray
    length: np.ndarray  # m
    prob: np.ndarray  # the MaxEnt policy's probability of each move


def _desirability(m, rhs: np.ndarray, max_iterations: int) -> np.ndarray:
    """``Y = rhs + M Y`` by fixed-point iteration from 0: every iterate is a partial sum of
    positive terms, so ``Y`` rises monotonically to the solution (``rho(M) <= 0.87``). A direct
    sparse solve is not accurate enough here: near the cost floor ``Y`` spans 30 orders of
    magnitude across a basin (that many near-shortest paths) and ``I - M`` is ill-conditioned
    (a direct solve gave negative entries)."""
    y = rhs.copy()
    for _ in range(max_iterations):
        new = rhs + m @ y
        if not np.all(np.isfinite(new)):
            break
        if np.all(np.abs(new - y) <= 1e-12 * new):
            return new
        y = new
    raise ConfigurationError(
        f"route soft value did not converge in {max_iterations} sweeps (costs too close to the "
        "floor on too large a basin)"
    )


def _solve(mdp: BasinMDP, cost: np.ndarray, max_iterations: int = 20_000) -> _Solved:
    if cost.shape != mdp.free.shape or not np.all(cost[mdp.free] >= cost_floor(mdp.resolution)):
        raise ConfigurationError(
            f"route costs must be {mdp.free.shape} values >= the lattice's floor "
            f"{cost_floor(mdp.resolution):.3g} /m"
        )
    n_rows, n_cols = cost.shape
    n = n_rows * n_cols
    goal = mdp.goal[0] * n_cols + mdp.goal[1]
    src, dst, length = mdp.edges
    weight = length * cost.reshape(-1)[dst]
    # The hard least cost D(s) to the goal (Dijkstra on the reversed moves), then the soft
    # value as V = -D + log Y: Y solves the desirability equation rescaled by exp(D), whose
    # coefficients exp(-w - D(s') + D(s)) lie in (0, 1] (no underflow, however dear the
    # water), and Y >= 1. The rescaled matrix is similar to the plain one: same spectral
    # radius, below one by the cost floor, so I - M is invertible.
    reverse = coo_matrix((weight, (dst, src)), shape=(n, n)).tocsr()
    least = dijkstra(reverse, directed=True, indices=goal)
    reach = np.isfinite(least)
    keep = reach[src] & reach[dst]
    src, dst, length, weight = src[keep], dst[keep], length[keep], weight[keep]
    coeff = np.exp(-weight - least[dst] + least[src])
    cells = np.flatnonzero(reach & (np.arange(n) != goal))
    compact = np.full(n, -1)
    compact[cells] = np.arange(len(cells))
    into_goal = dst == goal
    inner = ~into_goal
    m = coo_matrix(
        (coeff[inner], (compact[src[inner]], compact[dst[inner]])), shape=(len(cells),) * 2
    )
    rhs = np.bincount(compact[src[into_goal]], weights=coeff[into_goal], minlength=len(cells))
    value = np.full(n, -np.inf)
    value[goal] = 0.0
    if len(cells):
        value[cells] = -least[cells] + np.log(_desirability(m.tocsr(), rhs, max_iterations))
    prob = np.exp(-weight + value[dst] - value[src])
    return _Solved(value.reshape(n_rows, n_cols), src, dst, length, prob)


def soft_value(mdp: BasinMDP, cost: np.ndarray) -> np.ndarray:
    """First-exit soft value ``V`` (H, W) of the paths into the goal; -inf where none leads.

    Parameters
    ----------
    mdp : BasinMDP
    cost : ndarray (H, W)
        Cost per metre of entering each cell, >= :func:`cost_floor` of the lattice.

    Raises
    ------
    ConfigurationError
        ``cost`` of another shape or below the floor (the backup would not contract).
    """
    return _solve(mdp, cost).value


def expected_entries(
    mdp: BasinMDP, cost: np.ndarray, starts: Sequence[tuple[int, int]], solved=None
) -> np.ndarray:
    """Expected length (m) entered into each cell by the MaxEnt policy from each start.

    The policy moves ``s -> s'`` with probability ``exp(-l c(s') + V(s') - V(s))``; the
    expected visits ``n`` of the non-goal cells solve ``(I - P^T) n = e_start`` (sparse, one
    factorisation for every start), and a cell's entry is ``sum_s n(s) pi(s -> s') l``. The
    goal cell's entry is the length of the last move. Equal to ``-dV(start)/dc``.

    Returns
    -------
    ndarray (K, H, W) for K starts.
    """
    solved = solved or _solve(mdp, cost)
    n_rows, n_cols = cost.shape
    n = n_rows * n_cols
    goal = mdp.goal[0] * n_cols + mdp.goal[1]
    for start in starts:
        if not np.isfinite(solved.value[start]):
            raise ConfigurationError(f"no path leads from cell {start} to the goal")
    cells = np.unique(np.concatenate([solved.src, [goal]]))
    compact = np.full(n, -1)
    compact[cells] = np.arange(len(cells))
    inner = solved.dst != goal
    p = coo_matrix(
        (solved.prob[inner], (compact[solved.src[inner]], compact[solved.dst[inner]])),
        shape=(len(cells),) * 2,
    )
    rhs = np.zeros((len(cells), len(starts)))
    for k, (i, j) in enumerate(starts):
        rhs[compact[i * n_cols + j], k] = 1.0
    lu = splu((identity(len(cells), format="csc") - p.T).tocsc())
    visits = lu.solve(rhs)  # (cells, K)
    flow = visits[compact[solved.src]] * (solved.prob * solved.length)[:, None]
    out = np.zeros((len(starts), n))
    for k in range(len(starts)):
        out[k] = np.bincount(solved.dst, weights=flow[:, k], minlength=n)
    return out.reshape(len(starts), n_rows, n_cols)


def greedy_route(mdp: BasinMDP, cost: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """The soft value's route (P, 2), m: from ``start`` the MaxEnt policy's likeliest move at
    every cell (the largest ``-l c(s') + V(s')``) until the goal, at most one visit a cell.

    Raises
    ------
    ConfigurationError
        No path leads from ``start`` to the goal.
    """
    solved = _solve(mdp, cost)
    if not np.isfinite(solved.value[start]):
        raise ConfigurationError(f"no path leads from cell {start} to the goal")
    n_cols = mdp.free.shape[1]
    order = np.lexsort((-solved.prob, solved.src))  # by source, likeliest move first
    first = np.full(mdp.free.size, -1)
    sources = solved.src[order]
    head = np.r_[True, sources[1:] != sources[:-1]]
    first[sources[head]] = solved.dst[order][head]
    node, goal = start[0] * n_cols + start[1], mdp.goal[0] * n_cols + mdp.goal[1]
    seen, cells = {node}, [node]
    while node != goal:
        node = int(first[node])
        if node < 0 or node in seen:  # a tie cycle: cannot happen with V finite, but bounded
            break
        seen.add(node)
        cells.append(node)
    return np.array([mdp.centre(*divmod(c, n_cols)) for c in cells], dtype=float)


# -------------------------------------------------------------------------- demonstrations
def demo_cells(mdp: BasinMDP, xy: np.ndarray) -> list[tuple[int, int]] | None:
    """The demonstrated positions ``xy`` (N, 2) as a chain of valid moves into the goal cell.

    Consecutive repeats are dropped, a jump of more than one cell is filled in by diagonal and
    straight steps, and the chain ends at the first entry into the goal cell (a run that ends
    within two cells of it steps on into it). None when the chain leaves the free cells or
    never comes near the goal (the demonstration is left out and counted by
    :func:`train_route`).
    """
    cells: list[tuple[int, int]] = []
    for x, y in np.asarray(xy, dtype=float).reshape(-1, 2):
        i, j = mdp.cell(x, y)
        while cells and (cells[-1] != (i, j)):
            pi, pj = cells[-1]
            step = (pi + int(np.sign(i - pi)), pj + int(np.sign(j - pj)))
            cells.append(step)
            if step == mdp.goal:
                break
        if not cells:
            cells.append((i, j))
        if cells[-1] == mdp.goal:
            break
    if cells and cells[-1] != mdp.goal:
        # A docked run ends within the docking tolerance of the target, which can be the
        # next cell's centre: step on into the goal cell from up to two cells away.
        i, j = cells[-1]
        if max(abs(i - mdp.goal[0]), abs(j - mdp.goal[1])) <= 2:
            while cells[-1] != mdp.goal:
                pi, pj = cells[-1]
                cells.append(
                    (pi + int(np.sign(mdp.goal[0] - pi)), pj + int(np.sign(mdp.goal[1] - pj)))
                )
    if not cells or cells[-1] != mdp.goal or len(cells) < 2:
        return None
    if not all(mdp.free[c] for c in cells):
        return None
    return cells


def _demo_entries(mdp: BasinMDP, cells: Sequence[tuple[int, int]]) -> np.ndarray:
    """Length (m) the chain enters into each cell, (H, W)."""
    out = np.zeros(mdp.free.shape)
    for (i0, j0), (i1, j1) in zip(cells[:-1], cells[1:], strict=True):
        out[i1, j1] += math.hypot(i1 - i0, j1 - j0) * mdp.resolution
    return out


# -------------------------------------------------------------------------------- training
@dataclass(frozen=True)
class RouteTrainConfig:
    """How :func:`train_route` fits a route model."""

    resolution: float = 0.5  # m, the basin lattice
    l2: float = 1e-2  # on every weight but length's, per demonstration
    max_iterations: int = 100  # L-BFGS iterations
    min_clearance: float = 0.15  # m, a free cell's least clearance (about the half beam)


def _nll_and_gradient(weights: np.ndarray, problems, l2: float) -> tuple[float, np.ndarray]:
    """Mean negative log-likelihood per demonstration (plus L2) and its exact gradient.

    ``problems``: (mdp, demonstrated entries (K, H, W), starts (K)) per scenario.
    """
    w = np.asarray(weights, dtype=float)
    nll, grad, count = 0.0, np.zeros_like(w), 0
    for mdp, demo_in, starts in problems:
        cost = cost_floor(mdp.resolution) + np.tensordot(w, mdp.features, axes=1)
        solved = _solve(mdp, cost)
        expected = expected_entries(mdp, cost, starts, solved)
        nll += float(np.sum(demo_in * cost) + sum(solved.value[s] for s in starts))
        # d c / d w = f: demonstrated minus expected length entered, feature-weighted.
        diff = (demo_in - expected).sum(axis=0)
        grad += np.tensordot(mdp.features, diff, axes=([1, 2], [0, 1]))
        count += len(starts)
    count = max(count, 1)
    penalty = l2 * float(np.sum(w[1:] ** 2))
    grad_penalty = np.concatenate([[0.0], 2.0 * l2 * w[1:]])
    return nll / count + penalty, grad / count + grad_penalty


def _problems(demos: Sequence, config: RouteTrainConfig) -> tuple[list, int]:
    """The demonstrations as (mdp, entries (K, H, W), starts) per scenario, and how many were
    left out (their chain left the free cells or missed the goal)."""
    by_scenario: dict[int, tuple] = {}
    left_out = 0
    for demo in demos:
        # Demonstrations of one scenario share its lattice and soft value.
        key = id(demo.scenario)
        if key not in by_scenario:
            mdp = BasinMDP.build(demo.scenario, config.resolution, config.min_clearance)
            by_scenario[key] = (mdp, [], [])
        mdp, entries, starts = by_scenario[key]
        cells = demo_cells(mdp, demo.eta[:, :2])
        if cells is None:
            left_out += 1
            continue
        entries.append(_demo_entries(mdp, cells))
        starts.append(cells[0])
    return [(m, np.stack(e), s) for m, e, s in by_scenario.values() if s], left_out


def route_nll(model: RouteModel, demos: Sequence) -> tuple[float, int, int]:
    """Mean negative log-likelihood per demonstration under ``model``, used and left-out counts
    (on the model's lattice)."""
    problems, left_out = _problems(demos, RouteTrainConfig(resolution=model.resolution))
    if not problems:
        raise ConfigurationError("no demonstration gives a chain of moves into its goal cell")
    nll, _ = _nll_and_gradient(np.asarray(model.weights), problems, 0.0)
    return nll, sum(len(p[2]) for p in problems), left_out


def train_route(demos: Sequence, config: RouteTrainConfig | None = None) -> tuple[RouteModel, dict]:
    """Fit a route model to demonstrations (:class:`asv.dataset.Demonstration`).

    Returns
    -------
    model : RouteModel
    report : dict
        ``used``, ``left_out`` (demonstrations whose chain left the free cells or missed the
        goal), ``nll_per_demo`` (the final objective without the L2 term), ``iterations``,
        ``converged``.
    """
    config = config or RouteTrainConfig()
    problems, left_out = _problems(demos, config)
    if not problems:
        raise ConfigurationError("no demonstration gives a chain of moves into its goal cell")
    # Start where every cell costs the floor (the NLL is convex: the start does not matter).
    w0 = np.zeros(len(ROUTE_FEATURES))
    result = minimize(
        _nll_and_gradient,
        w0,
        args=(problems, config.l2),
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, MAX_ROUTE_WEIGHT)] * len(ROUTE_FEATURES),
        options={"maxiter": config.max_iterations},
    )
    nll, _ = _nll_and_gradient(result.x, problems, 0.0)
    report = {
        "used": sum(len(p[2]) for p in problems),
        "left_out": left_out,
        "nll_per_demo": round(float(nll), 4),
        "iterations": int(result.nit),
        "converged": bool(result.success),
        "resolution": config.resolution,
        "l2": config.l2,
    }
    model = RouteModel(tuple(float(w) for w in result.x), config.resolution, dict(report))
    return model, report


def fit_pace(
    demos: Sequence, quantile: float = 0.9, every: int = 5, moving: float = 0.02
) -> tuple[tuple[float, ...], dict]:
    """The demonstrations' upper speed as a log-linear function of the pace features.

    Quantile regression of the log speed (``hypot(u, v)``) on :data:`PACE_FEATURES`, an exact
    linear programme (scipy's HiGHS): ``min sum q e+ + (1 - q) e-`` subject to
    ``g_i . b + e+_i - e-_i = log v_i``. Samples every ``every``-th step of each
    demonstration, where it moves at ``moving`` m/s or more.

    Returns
    -------
    weights : tuple of float, len P
    report : dict
        ``samples``, ``quantile``, ``cruise_mps`` (exp of the constant's weight).
    """
    from scipy.optimize import linprog  # noqa: PLC0415
    from scipy.sparse import hstack  # noqa: PLC0415

    rows, targets = [], []
    for demo in demos:
        eta, nu = np.asarray(demo.eta)[::every], np.asarray(demo.nu)[::every]
        speed = np.hypot(nu[:, 0], nu[:, 1])
        keep = speed >= moving
        if keep.any():
            g = pace_features(demo.scenario, eta[keep, 0], eta[keep, 1])
            rows.append(g.T)
            targets.append(np.log(speed[keep]))
    if not rows:
        raise ConfigurationError("no demonstration moves: no pace to fit")
    g, y = np.concatenate(rows), np.concatenate(targets)
    n, p = g.shape
    a_eq = hstack([coo_matrix(g), identity(n), -identity(n)]).tocsr()
    c = np.concatenate([np.zeros(p), np.full(n, quantile), np.full(n, 1.0 - quantile)])
    bounds = [(-MAX_PACE_WEIGHT, MAX_PACE_WEIGHT)] * p + [(0, None)] * (2 * n)
    result = linprog(c, A_eq=a_eq, b_eq=y, bounds=bounds, method="highs")
    if not result.success:
        raise ConfigurationError(f"the pace fit failed: {result.message}")
    weights = tuple(float(b) for b in result.x[:p])
    return weights, {
        "samples": n,
        "quantile": quantile,
        "cruise_mps": round(math.exp(weights[0]), 3),
    }


# ------------------------------------------------------------------------------------ files
def save_route(model: RouteModel, path: str | Path) -> Path:
    """Write ``model`` as JSON; returns the path."""
    path = Path(path)
    payload = {
        "magic": _MAGIC,
        "schema_version": _SCHEMA,
        "features": list(ROUTE_FEATURES),
        "weights": list(model.weights),
        "resolution": model.resolution,
        "trained_on": model.trained_on,
    }
    if model.pace is not None:
        payload["pace"] = {"features": list(PACE_FEATURES), "weights": list(model.pace)}
    path.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def load_route(name_or_path: str | Path) -> RouteModel:
    """A shipped route (:data:`SHIPPED_ROUTES`) by name, or a route model file.

    Raises
    ------
    ConfigurationError
        Unknown name, missing or oversized file, not JSON, not a route model, another schema
        or feature set, or weights out of bounds: one line naming the file.
    """
    path = SHIPPED_ROUTES.get(str(name_or_path), Path(name_or_path))
    where = str(path)
    text = read_text(path, "route model", MAX_ROUTE_BYTES)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ConfigurationError(f"{where}: not a JSON route model ({exc})") from None
    check_shape(data, where)
    if not isinstance(data, dict) or data.get("magic") != _MAGIC:
        raise ConfigurationError(f"{where}: not an asv-docking route model")
    if data.get("schema_version") != _SCHEMA:
        raise ConfigurationError(
            f"{where}: route schema {data.get('schema_version')!r}, this version reads {_SCHEMA}"
        )
    if data.get("features") != list(ROUTE_FEATURES):
        raise ConfigurationError(
            f"{where}: features {data.get('features')!r}, this version has {list(ROUTE_FEATURES)}"
        )
    trained_on = data.get("trained_on", {})
    if not isinstance(trained_on, dict):
        raise ConfigurationError(f"{where}: trained_on must be a table")
    weights = data.get("weights")
    if not isinstance(weights, list):
        raise ConfigurationError(f"{where}: weights must be a list")
    pace = data.get("pace")
    if pace is not None:
        if not isinstance(pace, dict) or pace.get("features") != list(PACE_FEATURES):
            raise ConfigurationError(
                f"{where}: pace must be a table with features {list(PACE_FEATURES)}"
            )
        pace = pace.get("weights")
        if not isinstance(pace, list):
            raise ConfigurationError(f"{where}: pace weights must be a list")
        pace = tuple(pace)
    try:
        return RouteModel(tuple(weights), data.get("resolution"), trained_on, pace)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{where}: {exc}") from None


def describe(model: RouteModel) -> str:
    """One line per weight, for the CLI."""
    lines = [
        f"  {name:<18} {w:+.3f}" for name, w in zip(ROUTE_FEATURES, model.weights, strict=True)
    ]
    if model.pace is not None:
        lines.append("  pace (log m/s):")
        lines += [
            f"  {name:<18} {w:+.3f}" for name, w in zip(PACE_FEATURES, model.pace, strict=True)
        ]
    return "\n".join(lines)
