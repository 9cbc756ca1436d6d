"""Gymnasium environments of asv-docking (importing this module registers them).

``asv-docking/Dock-v0``: :class:`DockingEnv` (see :mod:`asv.envs.docking` and docs/envs.md)::

    import gymnasium as gym
    import asv.envs  # noqa: F401 - registers asv-docking/Dock-v0
    env = gym.make("asv-docking/Dock-v0", disturbances=("calm", "gusts"))
    env = gym.make("asv-docking/Dock-v0", family="varied")  # a new harbour per seed

or, without the import, ``gym.make("asv.envs:asv-docking/Dock-v0")`` (Gymnasium imports the
module before the id). Adapters to and from the controller protocol are in
:mod:`asv.envs.adapters`.
"""

from __future__ import annotations

import gymnasium

from asv.envs.adapters import ControllerPolicy, PolicyController, rollout
from asv.envs.docking import (
    OBS_SIZE,
    DockingEnv,
    EnvConfig,
    RewardWeights,
    flat_observation,
    split_observation,
)

ENV_ID = "asv-docking/Dock-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="asv.envs.docking:DockingEnv")

__all__ = [
    "ENV_ID",
    "OBS_SIZE",
    "ControllerPolicy",
    "DockingEnv",
    "EnvConfig",
    "PolicyController",
    "RewardWeights",
    "flat_observation",
    "rollout",
    "split_observation",
]
