"""The reward and value fields at a lower rate, their work spread over several steps.

The maps change slowly (they are drawn around the vessel, which moves at most 0.04 m per
0.1 s control period), and their fields live in world coordinates (the coefficients come
with the grid centre), so a field computed a few steps ago is still a field of the same
harbour around nearly the same place. :class:`StagedFieldSource` recomputes the fields every
``every`` control steps from the state at the start of that period, ``ceil(4 / every)`` of
its four parts per step (features, network, soft value, fits:
:meth:`mpc.reward_field.RewardFieldSource.stages`), so that it ends within its period, and
hands out the last finished fields meanwhile. So no step pays for the whole pipeline, and some
pay for none of it. In between, the fields are moved with the vessel (``follow``): the learned
reward is drawn around the vessel and pulls it ahead, and a field left where it was drawn is a
target the vessel reaches and slows down at. The fields' normalisation (zero at the vessel's
cell when they were drawn) only shifts them by a constant, which no optimum depends on.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Generator

import numpy as np

from asv.errors import ConfigurationError
from asv.harbour import Scenario
from mpc.reward_field import FieldMaps, RewardFieldSource

__all__ = ["PARTS", "StagedFieldSource"]

#: Parts of one refresh (features, network, soft value, fits).
PARTS = 4


class StagedFieldSource:
    """:class:`~mpc.reward_field.RewardFieldSource` at one refresh every ``every`` steps.

    Parameters
    ----------
    source : RewardFieldSource
    every : int
        Control steps per refresh (>= 1; 1 recomputes the whole pipeline at every step).
    follow : bool
        Move the fields in use by the vessel's displacement since they were drawn (their
        centre follows the ``state`` given to :meth:`compute`).

    Notes
    -----
    :meth:`compute` has the signature of ``RewardFieldSource.compute`` and returns the fields
    in use at this step; their ``seconds`` are the time spent on map work in *this* call (0
    for a step without any). The first call of an episode (:meth:`reset`) computes the whole
    pipeline at once.
    """

    def __init__(self, source: RewardFieldSource, every: int, follow: bool = True) -> None:
        if isinstance(every, bool) or int(every) != every or every < 1:
            raise ConfigurationError(f"map refresh period must be an integer >= 1, got {every!r}")
        self.source = source
        self.every = int(every)
        self.follow = bool(follow)
        self.reward_grid = source.reward_grid
        self.value_grid = source.value_grid
        self.reset()

    def reset(self) -> None:
        """Forget the fields (a new episode)."""
        self._maps: FieldMaps | None = None
        self._pending: Generator[str, None, FieldMaps] | None = None
        self._calls = 0
        self.refreshes = 0

    def compute(
        self,
        scenario: Scenario,
        state: np.ndarray,
        history: np.ndarray | None,
        value: bool,
        traffic: np.ndarray | None = None,
    ) -> FieldMaps:
        """The fields to use now; advances the refresh in progress by ``ceil(4 / every)`` parts."""
        if self._maps is None:
            self._maps = self.source.compute(scenario, state, history, value, traffic)
            self._drawn_xy = np.array(state[:2], dtype=float)
            self._calls, self._pending = 1, None
            self.refreshes += 1
            return self._maps
        spent = dict.fromkeys(self._maps.seconds, 0.0)
        if self._calls % self.every == 0:
            past = None if history is None else np.array(history, dtype=float, copy=True)
            self._pending = self.source.stages(scenario, state, past, value, traffic)
            self._pending_xy = np.array(state[:2], dtype=float)
        self._calls += 1
        # Enough parts per call that a refresh ends within its period.
        for _ in range(math.ceil(PARTS / self.every)):
            if self._pending is None:
                break
            self._advance(spent)
        centre = self._maps.centre
        if self.follow:
            move = np.asarray(state[:2], dtype=float) - self._drawn_xy
            centre = (float(centre[0] + move[0]), float(centre[1] + move[1]))
        return dataclasses.replace(self._maps, seconds=spent, centre=centre)

    def _advance(self, spent: dict[str, float]) -> None:
        """One part of the refresh in progress; the new fields once its last part is done."""
        t0 = time.perf_counter()
        try:
            part = next(self._pending)
        except StopIteration as done:
            part = "fit"
            self._maps = done.value
            self._drawn_xy = self._pending_xy
            self._pending = None
            self.refreshes += 1
        spent[part] += time.perf_counter() - t0
