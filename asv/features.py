"""Vessel-centred feature maps and demonstrations on the grid.

The grid (one place for its conventions):

* **World-aligned**, centred on the vessel's position: its axes are the world's x (east) and y
  (north), not the heading. A world-aligned grid keeps the docking geometry (bays along x,
  their axes along y) fixed in the picture, and the NMPC can use the reward map in world
  coordinates without a rotation. Heading enters through the kinematic channels.
* ``size`` cells of ``resolution`` metres per side (default 40 x 40 of 0.1 m = 4 m x 4 m).
  Cell (i, j): row i along y, column j along x; its centre is at
  ``centre + ((j + 0.5) * res - size * res / 2, (i + 0.5) * res - size * res / 2)``.
  :meth:`GridSpec.world_to_cell` and :meth:`GridSpec.cell_centres` are the only frame
  conversions; everything else calls them.

Channels, environment first (what :mod:`irl.network` expects):

0. environment: fraction of the cell covered by obstacles (walls, piers, moored vessels);
1. goal proximity: exp(-d / ``goal_scale``), d the distance (m) from the cell centre to the
   docking target, so it carries the direction to the goal even when the bay is off the grid;
2. goal region: fraction of the cell inside the goal bay;
3. past trajectory: 1 in the cells the vessel's recent history passed through, else 0;
4-6. kinematics: world-frame velocity vx, vy (m/s) and yaw rate r (rad/s), uniform over the grid;
7-8. position encoding: (x - c) / c and (y - c) / c of the cell index, in [-1, 1];
9-11. traffic, only for a model trained with them (:data:`TRAFFIC_CHANNEL_NAMES`): fraction of
   the cell covered by the traffic vessels' hull boxes predicted at constant velocity from their
   observed positions, now, +2 s and +4 s (:data:`TRAFFIC_LEADS_S`). They are environment
   features: a model puts them through the network's first stage (:func:`to_network_order`).

Normalisation statistics (per-channel mean and std) come from the training split and travel
with the model (:class:`FeatureNormaliser`). A model may see the velocity in another frame
(:func:`encode_kinematics`, applied by the model before normalising); the feature stacks always
hold the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from asv.errors import ConfigurationError
from asv.harbour import Scenario, occupancy_grid
from asv.rules_of_the_road import box_polygon

N_ENV_CHANNELS = 4
N_KIN_CHANNELS = 5
CHANNEL_NAMES = (
    "environment",
    "goal_proximity",
    "goal_region",
    "past_trajectory",
    "vx",
    "vy",
    "yaw_rate",
    "pos_x",
    "pos_y",
)
#: The traffic channels a model may be trained with (9-11, after the nine above).
TRAFFIC_CHANNEL_NAMES = ("traffic_now", "traffic_2s", "traffic_4s")
#: Lead times of the traffic channels' predictions, s.
TRAFFIC_LEADS_S = (0.0, 2.0, 4.0)


@dataclass(frozen=True)
class GridSpec:
    """The vessel-centred grid and how features are drawn on it."""

    size: int = 40  # cells per side
    resolution: float = 0.1  # m per cell
    goal_scale: float = 2.0  # m, decay length of the goal proximity map
    history_s: float = 5.0  # s of past trajectory drawn in the past trajectory map
    subsamples: int = 2  # points per cell side when rasterising obstacles and the goal bay

    def __post_init__(self) -> None:
        if not isinstance(self.size, int) or isinstance(self.size, bool):
            raise ConfigurationError(f"grid size must be an integer, got {self.size!r}")
        finite = all(math.isfinite(v) for v in (self.resolution, self.goal_scale, self.history_s))
        if not finite or self.size < 8 or self.resolution <= 0 or self.goal_scale <= 0:
            raise ConfigurationError(
                f"grid needs size >= 8, resolution > 0, goal_scale > 0; got {self.size}, "
                f"{self.resolution}, {self.goal_scale}"
            )
        if self.history_s < 0 or self.subsamples < 1:
            raise ConfigurationError("history_s must be >= 0 and subsamples >= 1")

    @property
    def extent(self) -> float:
        """Side length of the grid, m."""
        return self.size * self.resolution

    def offsets(self) -> np.ndarray:
        """Cell-centre offsets from the grid centre along one axis, (size,) m."""
        return (np.arange(self.size) + 0.5) * self.resolution - self.extent / 2

    def cell_centres(self, centre: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """World x of the columns (W,) and y of the rows (H,) for a grid centred at ``centre``."""
        off = self.offsets()
        return centre[0] + off, centre[1] + off

    def world_to_cell(self, points: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
        """Cells (row, col) holding world ``points`` (N, 2); cells off the grid are outside
        ``[0, size)`` (check with :meth:`on_grid`)."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        rel = (points - np.asarray(centre, dtype=float)) + self.extent / 2
        cells = np.floor(rel / self.resolution).astype(np.int64)
        return np.ascontiguousarray(cells[:, ::-1])  # (x, y) -> (row = y, col = x)

    def on_grid(self, cells: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells)
        return np.all((cells >= 0) & (cells < self.size), axis=-1)

    def cell_to_world(self, cells: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
        """World (x, y) of cell centres for (N, 2) cells (row, col)."""
        cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        off = (cells + 0.5) * self.resolution - self.extent / 2
        return np.asarray(centre, dtype=float) + off[:, ::-1]


def feature_maps(
    scenario: Scenario,
    state: np.ndarray,
    history: np.ndarray | None,
    grid: GridSpec,
    traffic: np.ndarray | None = None,
) -> np.ndarray:
    """The feature stack for one vessel state.

    Parameters
    ----------
    scenario : Scenario
    state : (6,) array
        [x, y, psi, u, v, r] in SI units; the grid is centred on (x, y).
    history : (K, 2) array or None
        Past positions (m), oldest first, covering ``grid.history_s`` seconds.
    grid : GridSpec
    traffic : (3, K, 5) array or None
        The traffic boxes ``[cx, cy, half length, half beam, heading]`` predicted at
        :data:`TRAFFIC_LEADS_S` (K may be 0). None: no traffic channels.

    Returns
    -------
    (9, size, size) float32 array, channels as in the module docstring; (12, size, size) with
    the traffic channels when ``traffic`` is given.
    """
    state = np.asarray(state, dtype=float)
    if state.shape != (6,) or not np.all(np.isfinite(state)):
        raise ConfigurationError(f"state must be 6 finite numbers, got {state!r}")
    centre = (state[0], state[1])
    xs, ys = grid.cell_centres(centre)
    n = grid.size
    maps = np.zeros((9, n, n), dtype=np.float32)
    # Clip to the window first: rasterising against the few nearby edges is twice as fast.
    pad = grid.resolution
    near = shapely.clip_by_rect(
        scenario.obstacle_union, xs[0] - pad, ys[0] - pad, xs[-1] + pad, ys[-1] + pad
    )
    maps[0] = occupancy_grid(near, xs, ys, grid.subsamples)
    dist = np.hypot(xs[None, :] - scenario.target[0], ys[:, None] - scenario.target[1])
    maps[1] = np.exp(-dist / grid.goal_scale)
    maps[2] = occupancy_grid(scenario.goal_polygon, xs, ys, grid.subsamples)
    if history is not None and len(history):
        maps[3] = _trajectory_map(np.asarray(history, dtype=float), centre, grid)
    psi, u, v, r = state[2], state[3], state[4], state[5]
    maps[4] = math.cos(psi) * u - math.sin(psi) * v
    maps[5] = math.sin(psi) * u + math.cos(psi) * v
    maps[6] = r
    enc = (np.arange(n) - (n - 1) / 2) / ((n - 1) / 2)
    maps[7] = enc[None, :]
    maps[8] = enc[:, None]
    if traffic is None:
        return maps
    return np.concatenate([maps, traffic_maps(traffic, centre, grid)])


def channel_names(traffic: bool) -> tuple[str, ...]:
    """The channels of a stack, with or without the traffic channels."""
    return CHANNEL_NAMES + TRAFFIC_CHANNEL_NAMES if traffic else CHANNEL_NAMES


def to_network_order(x):
    """A stack (..., C, H, W) in the network's order: environment channels first, then the
    kinematic ones (:mod:`irl.network`). The traffic channels (9-11) are environment features,
    so a 12-channel stack becomes 0-3, 9-11, 4-8; a 9-channel stack is returned as it is.
    Works on numpy arrays and torch tensors."""
    if x.shape[-3] == len(CHANNEL_NAMES):
        return x
    if x.shape[-3] != len(CHANNEL_NAMES) + len(TRAFFIC_CHANNEL_NAMES):
        raise ConfigurationError(f"a feature stack has 9 or 12 channels, got {x.shape[-3]}")
    return x[..., _NETWORK_ORDER, :, :]


_BASE = len(CHANNEL_NAMES)
_NETWORK_ORDER = [
    *range(N_ENV_CHANNELS),
    *range(_BASE, _BASE + len(TRAFFIC_CHANNEL_NAMES)),
    *range(N_ENV_CHANNELS, _BASE),
]


def traffic_maps(boxes: np.ndarray, centre: tuple[float, float], grid: GridSpec) -> np.ndarray:
    """The traffic channels: for each lead, the fraction of each cell inside the predicted
    boxes, rasterised as the obstacles are (:func:`asv.harbour.occupancy_grid`).

    Parameters
    ----------
    boxes : (L, K, 5) array
        ``[cx, cy, half length, half beam, heading]`` of K vessels at L lead times; rows
        with a non-finite entry are left out.
    centre : (x, y) of the grid, m

    Returns
    -------
    (L, size, size) float32 array.
    """
    boxes = np.asarray(boxes, dtype=float)
    if boxes.ndim != 3 or boxes.shape[-1] != 5:
        raise ConfigurationError(f"traffic boxes must be (L, K, 5), got shape {boxes.shape}")
    xs, ys = grid.cell_centres(centre)
    out = np.zeros((len(boxes), grid.size, grid.size), dtype=np.float32)
    reach = grid.extent / 2 + grid.resolution
    for lead, row in enumerate(boxes):
        row = row[np.all(np.isfinite(row), axis=1)]
        # Only boxes that can reach the window: a box's half diagonal bounds its extent.
        near = np.max(np.abs(row[:, :2] - centre), axis=1) <= reach + np.hypot(*row[:, 2:4].T)
        if np.any(near):
            hulls = shapely.union_all([box_polygon(b) for b in row[near]])
            out[lead] = occupancy_grid(hulls, xs, ys, grid.subsamples)
    return out


def _trajectory_map(points: np.ndarray, centre, grid: GridSpec) -> np.ndarray:
    """1 in the cells the polyline ``points`` (K, 2) passes through, 0 elsewhere."""
    out = np.zeros((grid.size, grid.size), dtype=np.float32)
    dense = trajectory_samples(points, centre, grid)
    cells = grid.world_to_cell(dense, centre)
    cells = cells[grid.on_grid(cells)]
    out[cells[:, 0], cells[:, 1]] = 1.0
    return out


def trajectory_samples(points: np.ndarray, centre, grid: GridSpec) -> np.ndarray:
    """The points of a polyline that are rasterised onto the grid, (M, 2) world m.

    The samples of :func:`chain_cells` (each segment at a fifth of a cell, so no cell it
    crosses is skipped) that lie in the grid's window widened by one cell; each segment is
    clipped to that window first, so the work is bounded by the window's size, not by the
    segment's length (one far outlier pose in the history would otherwise be sampled all the
    way there and back). Non-finite points are dropped.

    Parameters
    ----------
    points : (K, 2) array, world m
    centre : (x, y) of the grid
    grid : GridSpec

    Returns
    -------
    (M, 2) array: the first point if it is in the window, then per segment its samples
    ``a + (i / m) (b - a)``, ``i = 1..m``, ``m = max(1, ceil(|b - a| / (resolution / 5)))``,
    that lie in the window.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    half = grid.extent / 2 + grid.resolution
    lo = np.asarray(centre, dtype=float) - half
    hi = np.asarray(centre, dtype=float) + half
    out = [points[:1][np.all((points[:1] >= lo) & (points[:1] <= hi), axis=1)]]
    if len(points) < 2:
        return out[0]
    a, b = points[:-1], points[1:]
    t0, t1 = _clip_to_box(a, b, lo, hi)
    m = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / (grid.resolution / 5)))
    first = np.maximum(1, np.ceil(t0 * m))
    last = np.floor(t1 * m)
    for k in np.flatnonzero(first <= last):
        f = (np.arange(first[k], last[k] + 1) / m[k])[:, None]
        out.append(a[k] + f * (b[k] - a[k]))
    return np.concatenate(out)


def _clip_to_box(
    a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval ``[t0, t1]`` of ``a + t (b - a)``, ``t in [0, 1]``, inside the box
    ``lo <= p <= hi`` for (K, 2) segments (slab method); empty where ``t0 > t1``."""
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    d = b - a
    for axis in (0, 1):
        da, pa = d[:, axis], a[:, axis]
        moving = da != 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo[axis] - pa) / da, (hi[axis] - pa) / da
        # A segment parallel to the slab is inside it for every t, or for none.
        inside = (pa >= lo[axis]) & (pa <= hi[axis])
        enter = np.where(moving, np.minimum(ta, tb), np.where(inside, 0.0, np.inf))
        leave = np.where(moving, np.maximum(ta, tb), np.where(inside, 1.0, -np.inf))
        t0, t1 = np.maximum(t0, enter), np.minimum(t1, leave)
    return t0, t1


def chain_cells(
    points: np.ndarray, centre, grid: GridSpec, stop_at_edge: bool = True
) -> np.ndarray:
    """Cells a polyline passes through, as a gap-free chain of 8-neighbours.

    Consecutive points are joined by sampling the segment at a fifth of a cell, so no cell
    the line crosses is skipped; repeated cells are merged.

    Parameters
    ----------
    points : (K, 2) array, world m
    centre : (x, y) of the grid
    stop_at_edge : bool
        End the chain at the last cell before the polyline first leaves the grid.

    Returns
    -------
    (L+1, 2) int64 array of (row, col); consecutive cells differ by at most 1 in each index.
    Empty (0, 2) when the first point is off the grid and ``stop_at_edge``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    seg_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    n_sub = np.maximum(1, np.ceil(seg_len / (grid.resolution / 5)).astype(int))
    dense = [points[:1]]
    for k, m in enumerate(n_sub):
        f = (np.arange(1, m + 1) / m)[:, None]
        dense.append(points[k] + f * (points[k + 1] - points[k]))
    cells = grid.world_to_cell(np.concatenate(dense), centre)
    if stop_at_edge:
        on = grid.on_grid(cells)
        first_off = int(np.argmin(on)) if not on.all() else len(cells)
        cells = cells[:first_off]
    if len(cells) == 0:
        return cells.reshape(0, 2)
    keep = np.concatenate([[True], np.any(np.diff(cells, axis=0) != 0, axis=1)])
    cells = cells[keep]
    # Sampling at a fifth of a cell can still step diagonally across a corner of a cell; that
    # is an 8-neighbour move. Anything larger would be a gap, which the sampling rules out.
    return cells


@dataclass(frozen=True)
class FeatureNormaliser:
    """Per-channel affine normalisation, fitted on training features."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    @classmethod
    def fit(cls, features: np.ndarray, min_std: float = 1e-3) -> FeatureNormaliser:
        """From a (N, C, H, W) stack; channels with (near) zero spread keep std ``min_std``."""
        features = np.asarray(features, dtype=np.float64)
        mean = features.mean(axis=(0, 2, 3))
        std = np.maximum(features.std(axis=(0, 2, 3)), min_std)
        return cls(tuple(map(float, mean)), tuple(map(float, std)))

    def apply(self, features: np.ndarray) -> np.ndarray:
        """Normalise (..., C, H, W) features (float32 out)."""
        mean = np.asarray(self.mean, dtype=np.float32)[:, None, None]
        std = np.asarray(self.std, dtype=np.float32)[:, None, None]
        return ((np.asarray(features, dtype=np.float32) - mean) / std).astype(np.float32)


#: How the velocity channels are presented to a network (``encode_kinematics``):
#: ``world`` (the raw world-frame vx, vy), ``goal`` (along and across the direction to the
#: docking target) or ``speed`` (the speed alone, vy channel zero: blind to the direction).
KINEMATIC_FRAMES = ("world", "goal", "speed")


def goal_directions(features: np.ndarray, grid: GridSpec) -> np.ndarray:
    """Unit vectors (N, 2) (x, y) from the vessel towards the docking target.

    Recovered from the goal proximity channel (``exp(-d / goal_scale)``): the distance ``d`` is
    differentiated across the grid's centre (central differences over the 2 x 2 cells around the
    vessel), and ``-grad d`` points at the target. Where the target is within a cell of the
    vessel the gradient is meaningless; (1, 0) is returned when it vanishes.

    Parameters
    ----------
    features : (N, C, H, W) raw feature stacks
    grid : GridSpec

    Returns
    -------
    (N, 2) float64 array of unit vectors.
    """
    prox = np.asarray(features, dtype=np.float64)[:, 1]
    d = -grid.goal_scale * np.log(np.clip(prox, 1e-300, None))
    c = grid.size // 2
    block = d[:, c - 1 : c + 1, c - 1 : c + 1]  # rows c-1, c (y) and columns c-1, c (x)
    gx = (block[:, :, 1] - block[:, :, 0]).mean(axis=1)
    gy = (block[:, 1, :] - block[:, 0, :]).mean(axis=1)
    g = -np.stack([gx, gy], axis=1)
    norm = np.linalg.norm(g, axis=1, keepdims=True)
    return np.where(norm > 1e-9, g / np.where(norm > 1e-9, norm, 1.0), [[1.0, 0.0]])


def check_kinematic_frame(frame: str) -> str:
    """``frame`` if it is one of :data:`KINEMATIC_FRAMES`, else a ConfigurationError."""
    if frame not in KINEMATIC_FRAMES:
        raise ConfigurationError(
            f"unknown kinematic frame {frame!r}; known frames: {', '.join(KINEMATIC_FRAMES)}"
        )
    return frame


def rotate_velocity(features: np.ndarray, angle_rad: float | np.ndarray) -> np.ndarray:
    """Raw features (N, C, H, W) with the world velocity (vx, vy) rotated counter-clockwise.

    Parameters
    ----------
    features : (N, C, H, W) array, raw (not normalised, world frame) feature stacks
    angle_rad : float or (N,) array
        Rotation of each sample's velocity, rad, counter-clockwise (x towards y).

    Returns
    -------
    A new float32 array; the other channels (the yaw rate included) are unchanged.
    """
    out = np.array(features, dtype=np.float32, copy=True)
    angle = np.broadcast_to(np.asarray(angle_rad, dtype=np.float64), (len(out),))
    c = np.cos(angle).astype(np.float32)[:, None, None]
    s = np.sin(angle).astype(np.float32)[:, None, None]
    vx, vy = out[:, 4].copy(), out[:, 5].copy()
    out[:, 4] = c * vx - s * vy
    out[:, 5] = s * vx + c * vy
    return out


def encode_kinematics(features: np.ndarray, grid: GridSpec, frame: str) -> np.ndarray:
    """Raw features (N, C, H, W) with the velocity channels (4, 5) in ``frame``.

    ``world`` returns the input unchanged; ``goal`` puts the velocity's component towards the
    docking target in channel 4 and its component to the left of that direction in channel 5;
    ``speed`` puts the speed in channel 4 and 0 in channel 5. The yaw rate (6) is kept. The
    feature stacks themselves (and the datasets) always hold the world frame, so one
    counterfactual rotation of (vx, vy) means the same for every encoding.

    Returns
    -------
    (N, C, H, W) float32 array (the input itself for ``world``).
    """
    check_kinematic_frame(frame)
    features = np.asarray(features, dtype=np.float32)
    if frame == "world":
        return features
    out = features.copy()
    vx, vy = features[:, 4], features[:, 5]
    if frame == "speed":
        out[:, 4] = np.hypot(vx, vy)
        out[:, 5] = 0.0
        return out
    u = goal_directions(features, grid).astype(np.float32)[:, :, None, None]
    out[:, 4] = u[:, 0] * vx + u[:, 1] * vy
    out[:, 5] = u[:, 0] * vy - u[:, 1] * vx
    return out
