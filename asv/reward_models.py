"""The reward model floor 1 uses when it is given none, found through package metadata.

The env's learned reward and feature maps (:class:`asv.envs.docking.DockingEnv`) and the CLI's
``--model`` check need a reward model, and floor 1 names no module above it: ``irl``
announces its factory in ``pyproject.toml`` (the ``load`` entry of the
``asv_docking.reward_models`` table, :func:`irl.model.reward_model`), and it is found here.
A caller that has a model passes it instead (``DockingEnv(model=...)``), as imitation passes a
reward function to an env rather than the env loading one.

What floor 1 uses of a model (:class:`MapRewardModel`): its feature ``grid``
(:class:`asv.features.GridSpec`), ``features(scenario, state, history)`` (the vessel-centred
feature maps, (9, H, W)) and ``reward_maps(features)`` (reward per cell, (N, H, W) for
features (N, 9, H, W)).
"""

from __future__ import annotations

from importlib import metadata
from typing import Any, Protocol

import numpy as np

from asv.errors import ConfigurationError
from asv.features import GridSpec

__all__ = ["GROUP", "MapRewardModel", "check_reward_model", "load_reward_model"]

GROUP = "asv_docking.reward_models"


class MapRewardModel(Protocol):
    """A reward model as floor 1 sees it (see the module docstring)."""

    grid: GridSpec

    def features(self, scenario: Any, state: np.ndarray, history: np.ndarray | None) -> Any: ...

    def reward_maps(self, features: Any) -> Any: ...


def check_reward_model(model: Any) -> Any:
    """``model`` if it has what :class:`MapRewardModel` needs, else a ConfigurationError."""
    missing = [name for name in ("grid", "features", "reward_maps") if not hasattr(model, name)]
    if missing:
        raise ConfigurationError(
            f"a reward model needs {missing} (grid, features, reward_maps); got {model!r}"
        )
    return model


def load_reward_model(spec: str | None) -> Any:
    """The reward model ``spec`` names (None or ``"default"``: the shipped checkpoint;
    ``"handcrafted"``, ``"random"`` or a checkpoint path), made by the announced factory.

    Raises
    ------
    ConfigurationError
        No factory is announced (the package metadata is missing: reinstall), or the
        factory refuses ``spec``.
    """
    points = {p.name: p for p in metadata.entry_points(group=GROUP)}
    if "load" not in points:
        raise ConfigurationError(
            f"no reward model factory is announced (entry point 'load' of {GROUP!r}); "
            "reinstall the package: pip install -e . (or make)"
        )
    return check_reward_model(points["load"].load()(spec))
