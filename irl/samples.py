"""Training samples: feature stacks and future cell chains cut from expert trajectories.

A sample is taken every ``every_s`` seconds of a demonstration. Its features are the stack of
:func:`asv.features.feature_maps` at that state (with the past ``history_s`` seconds of
positions), and its target is the demonstration's *future* path from that state until it
leaves the grid, as a gap-free chain of cells (:func:`asv.features.chain_cells`). When the
trajectory ends on the grid, the vessel is docked and stays: ``dock_stay`` stay moves are
appended, so the learned reward makes staying in the bay the likely thing to do there. Chains
longer than ``max_horizon`` moves are cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asv.dataset import Demonstration
from asv.errors import ConfigurationError
from asv.features import TRAFFIC_LEADS_S, GridSpec, chain_cells, feature_maps
from asv.history import HistoryWindow
from asv.traffic_tracker import replayed_predictions


@dataclass(frozen=True)
class SampleConfig:
    """How samples are cut from demonstrations."""

    every_s: float = 2.0  # s between samples along a trajectory
    max_horizon: int = 60  # moves per chain at most (the MDP's horizon)
    dock_stay: int = 10  # stay moves appended when the trajectory ends on the grid

    def __post_init__(self) -> None:
        if self.every_s <= 0 or self.max_horizon < 1 or self.dock_stay < 0:
            raise ConfigurationError(
                f"every_s > 0, max_horizon >= 1, dock_stay >= 0 needed; got {self.every_s}, "
                f"{self.max_horizon}, {self.dock_stay}"
            )


@dataclass(frozen=True)
class SampleSet:
    """Samples of many demonstrations, stacked."""

    features: np.ndarray  # (N, C, H, W) float32, not normalised
    paths: list[np.ndarray]  # N chains (L_n + 1, 2) int64 of (row, col)
    demo_index: np.ndarray  # (N,) which demonstration each sample came from
    step_index: np.ndarray  # (N,) time step within that demonstration
    centres: np.ndarray  # (N, 2) world position of each grid centre, m

    def __len__(self) -> int:
        return len(self.paths)

    def subset(self, mask: np.ndarray) -> SampleSet:
        """Samples where the boolean ``mask`` (N,) is True."""
        mask = np.asarray(mask)
        if mask.dtype != bool or mask.shape != (len(self),):
            raise ConfigurationError(f"subset wants a boolean mask of shape ({len(self)},)")
        idx = np.flatnonzero(mask)
        return SampleSet(
            self.features[idx],
            [self.paths[i] for i in idx],
            self.demo_index[idx],
            self.step_index[idx],
            self.centres[idx],
        )


def history_window(eta: np.ndarray, k: int, dt: float, grid: GridSpec) -> np.ndarray:
    """Positions (K, 2) from ``grid.history_s`` seconds before step k up to step k."""
    return HistoryWindow(grid.history_s, dt).of(eta, k)


def future_chain(eta: np.ndarray, k: int, grid: GridSpec, config: SampleConfig) -> np.ndarray:
    """Cells of the path from step k until it leaves the grid (see the module docstring)."""
    centre = (eta[k, 0], eta[k, 1])
    chain = chain_cells(eta[k:, :2], centre, grid, stop_at_edge=True)
    # Docked on the grid only if the whole rest of the path stays on it: a path that leaves and
    # comes back was cut at the edge, where the vessel is not docked.
    ends_on_grid = bool(grid.on_grid(grid.world_to_cell(eta[k:, :2], centre)).all())
    if ends_on_grid and len(chain) and config.dock_stay:
        chain = np.concatenate([chain, np.repeat(chain[-1:], config.dock_stay, axis=0)])
    return chain[: config.max_horizon + 1]


def samples_from_demos(
    demos: list[Demonstration],
    grid: GridSpec,
    config: SampleConfig,
    traffic: bool = False,
) -> SampleSet:
    """Cut samples from every docked demonstration (others are skipped). With ``traffic``
    the stacks have the traffic channels: the boxes a tracker watching the recorded traffic
    predicts (:func:`asv.traffic_tracker.replayed_predictions`; none for a demonstration
    without traffic)."""
    feats, paths, demo_idx, step_idx, centres = [], [], [], [], []
    for d, demo in enumerate(demos):
        if demo.outcome != "docked" or len(demo.t) < 2:
            continue
        dt = float(demo.t[1] - demo.t[0])
        stride = max(1, int(round(config.every_s / dt)))
        steps = range(0, len(demo.t) - 1, stride)
        boxes = _traffic_boxes(demo, steps) if traffic else None
        for k in steps:
            chain = future_chain(demo.eta, k, grid, config)
            if len(chain) < 2:
                continue
            state = np.concatenate([demo.eta[k], demo.nu[k]])
            history = history_window(demo.eta, k, dt, grid)
            seen = None if boxes is None else boxes[k]
            feats.append(feature_maps(demo.scenario, state, history, grid, seen))
            paths.append(chain)
            demo_idx.append(d)
            step_idx.append(k)
            centres.append(demo.eta[k, :2])
    if not feats:
        raise ConfigurationError("no samples: no docked demonstration with at least two steps")
    return SampleSet(
        np.stack(feats),
        paths,
        np.array(demo_idx),
        np.array(step_idx),
        np.array(centres, dtype=float),
    )


def _traffic_boxes(demo: Demonstration, steps: range) -> dict[int, np.ndarray]:
    """Per step, the traffic boxes (3, K, 5) predicted at :data:`TRAFFIC_LEADS_S`."""
    vessels = demo.scenario.traffic
    if demo.traffic is None or not vessels:
        return {k: np.zeros((len(TRAFFIC_LEADS_S), 0, 5)) for k in steps}
    sizes = np.array([[v.length, v.beam] for v in vessels])
    return replayed_predictions(demo.traffic, sizes, demo.t, np.array(steps), TRAFFIC_LEADS_S)
