"""Reward maps -> smooth fields: what the NMPC's map terms see at each control step.

Each step (:meth:`RewardFieldSource.compute`):

1. features of the current state (and the last 5 s of positions) on the vessel-centred grid
   (:mod:`asv.features`), the reward network's map ``R`` and, when a term needs it, the soft
   value map ``V_K`` (:func:`irl.mdp.soft_value_last`);
2. both maps normalised, ``(M - M(vessel cell)) / spread(M)`` (:func:`_normalise`), so that
   the fields are 0 at the vessel and of order 1 across the map whatever the network's scale,
   and the term weights mean the same at every step;
3. cubic B-spline coefficients of the normalised maps (:mod:`mpc.field`), which the NLP takes
   as parameters.

:func:`resolve_reward_model` turns what a user passes (a model, a keyword, a checkpoint path)
into the reward model that feeds this pipeline. Nothing here imports torch until a reward
model is actually used, so controllers without map terms never load it.
"""

from __future__ import annotations

import time
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv.harbour import Scenario
from mpc.config import ControllerSpec, MpcConfig
from mpc.field import FieldGrid, coeffs_to_vector, fit_coefficients, grid_centre

__all__ = ["MAP_KINDS", "MAP_PARTS", "FieldMaps", "RewardFieldSource", "resolve_reward_model"]


#: The parts of the pipeline, the keys of :attr:`FieldMaps.seconds`.
MAP_PARTS: tuple[str, ...] = ("features", "network", "value", "fit")
#: The maps the pipeline computes, by the name a cost term declares in ``maps``: each gives
#: the term the parameters ``<kind>_coeffs`` and ``<kind>_centre`` (see :mod:`mpc.costs`).
MAP_KINDS: tuple[str, ...] = ("reward", "value")


@dataclass(frozen=True)
class FieldMaps:
    """The maps of one step and their fitted fields (values are normalised, see costs)."""

    reward: np.ndarray  # (H, W) raw reward map
    value: np.ndarray | None  # (H, W) raw soft value V_K, or None when not needed
    x_centres: np.ndarray  # (W,) m
    y_centres: np.ndarray  # (H,) m
    centre: tuple[float, float]  # grid centre (world, m): the fields' local origin
    reward_coeffs: np.ndarray  # (n_y n_x,) column-major
    value_coeffs: np.ndarray | None
    seconds: dict[str, float]  # features, network, value, fit


def _normalise(m: np.ndarray, cell: tuple[int, int], floor: float) -> np.ndarray:
    """``(m - m[cell]) / spread``, spread the 5-95 % inter-percentile range (>= floor)."""
    lo, hi = np.percentile(m, (5.0, 95.0))
    return (m - m[cell]) / max(float(hi - lo), floor)


class RewardFieldSource:
    """features -> reward network -> soft value -> normalised maps -> spline coefficients.

    Parameters
    ----------
    model : irl.model.RewardModel
        Gives ``grid``, ``horizon`` and its maps (:meth:`irl.model.RewardModel.map_parts`).
    config : MpcConfig
        Field sizes, value horizon, spread floor.
    """

    def __init__(self, model: Any, config: MpcConfig) -> None:
        self.model = model
        self.config = config
        off = model.grid.offsets()
        self.reward_grid = FieldGrid.covering(off, off, *config.reward_field)
        self.value_grid = FieldGrid.covering(off, off, *config.value_field)
        self.value_horizon = int(config.value_horizon or model.horizon)

    def reset(self) -> None:
        """A new episode: nothing is kept between steps (see the staged source)."""

    def compute(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        value: bool,
        traffic: np.ndarray | None = None,
    ) -> FieldMaps:
        """The maps and fitted fields for ``state`` (6,) with past positions ``history``
        (K, 2) m; the soft value only when ``value``. ``traffic``: the predicted traffic boxes
        (3, K, 5) that a model with traffic channels reads (:meth:`irl.model.RewardModel.features`).
        """
        from irl.model import run_parts  # noqa: PLC0415 - torch, with the model

        return run_parts(self.stages(scenario, state, history, value, traffic))

    def stages(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        value: bool,
        traffic: np.ndarray | None = None,
    ) -> Generator[str, None, FieldMaps]:
        """:meth:`compute` in four parts: a generator that yields the name of each of the
        first three parts once done (features, network, value) and returns the
        :class:`FieldMaps` after the fourth (the fits; ``seconds`` holds every part's time),
        so that a caller can spread the work over several control steps
        (:class:`mpc.map_schedule.StagedFieldSource`)."""
        state = np.array(state, dtype=float)
        horizon = self.value_horizon if value else None
        # Only a model that reads traffic gets it: another model's map_parts may not take it.
        extra = {} if traffic is None else {"traffic": traffic}
        parts = self.model.map_parts(scenario, state, history, horizon, **extra)
        t0 = time.perf_counter()
        next(parts)  # features
        t1 = time.perf_counter()
        yield "features"
        t1b = time.perf_counter()
        next(parts)  # network
        t2 = time.perf_counter()
        yield "network"
        t2b = time.perf_counter()
        try:
            next(parts)
        except StopIteration as done:  # the soft value, the last part
            maps = done.value
        reward, v_map = maps.reward, maps.value
        t3 = time.perf_counter()
        yield "value"
        t3b = time.perf_counter()
        xs, ys = self.model.grid.cell_centres((float(state[0]), float(state[1])))
        cell = tuple(self.model.grid.world_to_cell(np.asarray(state[:2]), state[:2])[0])
        floor = self.config.spread_floor
        r_c = fit_coefficients(_normalise(reward, cell, floor), xs, ys, self.reward_grid)
        v_c = None
        if v_map is not None:
            v_c = fit_coefficients(_normalise(v_map, cell, floor), xs, ys, self.value_grid)
        t4 = time.perf_counter()
        return FieldMaps(
            reward=reward,
            value=v_map,
            x_centres=xs,
            y_centres=ys,
            centre=grid_centre(xs, ys),
            reward_coeffs=coeffs_to_vector(r_c),
            value_coeffs=None if v_c is None else coeffs_to_vector(v_c),
            seconds={
                "features": t1 - t0,
                "network": t2 - t1b,
                "value": t3 - t2b,
                "fit": t4 - t3b,
            },
        )


def resolve_reward_model(model: Any, spec: ControllerSpec) -> Any:
    """The reward model a controller uses: ``model`` (an instance, a keyword or a checkpoint
    path, made by :func:`irl.model.reward_model`), or the spec's ``reward_model`` when None."""
    from irl.model import reward_model  # noqa: PLC0415 - torch, only for map terms

    return reward_model(spec.reward_model if model is None else model)
