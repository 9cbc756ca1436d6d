"""Adapters both ways between the controller protocol and Gymnasium policies.

* :class:`ControllerPolicy`: a controller (the expert, an NMPC variant, anything of
  :mod:`asv.controllers`) as a policy, observation -> normalised action in [-1, 1]^3.
* :class:`PolicyController`: a policy (any callable observation -> normalised action) as a
  controller, so :func:`asv.sim.run_episode` and ``asvdock bench`` can run it.

A policy becomes a benchmark row through a provider module that registers it by name; the
benchmark imports the module in every worker process::

    # my_policies.py (importable: on sys.path, e.g. the current directory with python -m)
    from asv.controllers import register
    from asv.envs import PolicyController

    @register("my-policy")
    def build(**options):
        options.pop("model", None)  # the bench passes its reward-model option to every factory
        return PolicyController(load_my_policy(), name="my-policy")

    # then: python -m asv.cli bench --provider my_policies --controllers my-policy,mpc-learned

``examples/bc_policy.py`` is a complete one (a behaviour-cloned MLP).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from asv import features
from asv.envs.docking import flat_observation, split_observation
from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.history import HistoryWindow
from asv.vessel import CYBERSHIP_II, VesselParams


class ControllerPolicy:
    """A controller as a policy: ``policy(obs) -> action`` (3,), normalised by ``tau_max``.

    The controller needs a scenario and the time: call :meth:`reset` with the episode's
    scenario (``env.unwrapped.scenario`` after ``env.reset``); time advances by ``dt`` per
    call, as in :func:`asv.sim.run_episode`.

    Parameters
    ----------
    controller : controller or registry name
        A name is built with :func:`asv.controllers.build` and ``options``.
    vessel : VesselParams
        Its ``tau_max`` normalises the force.
    dt : float
        s, the env's control period.
    """

    def __init__(
        self,
        controller: Any,
        vessel: VesselParams = CYBERSHIP_II,
        dt: float = 0.1,
        **options: Any,
    ) -> None:
        if isinstance(controller, str):
            from asv import controllers

            controller = controllers.build(controller, **options)
        self.controller = controller
        self.tau_max = np.asarray(vessel.tau_max, dtype=float)
        self.dt = float(dt)
        self.k = 0

    def reset(self, scenario: Scenario) -> None:
        self.controller.reset(scenario)
        self.k = 0

    def __call__(self, obs: Any) -> np.ndarray:
        state, _ = split_observation(obs)
        tau = np.asarray(self.controller.act(self.k * self.dt, state.copy()), dtype=float)
        self.k += 1
        return np.clip(tau.reshape(3) / self.tau_max, -1.0, 1.0)


class PolicyController:
    """A policy as a controller of :mod:`asv.sim`'s protocol.

    Parameters
    ----------
    policy : callable obs -> action
        Takes the env's observation (flat (9,) float64, or the ``Dict`` one with
        ``feature_maps=True``) and returns a normalised action (3,) in [-1, 1]. If it has a
        ``reset(scenario)`` method, that is called at every ``reset``.
    vessel : VesselParams
        ``tau = action * tau_max``.
    name : str
        The controller's name (benchmark rows, error messages).
    feature_maps : bool
        Build the ``Dict`` observation with the feature maps (the reward model's grid).
    dt : float
        s, control period (for the history of the past trajectory map).

    Notes
    -----
    Robust by construction, as the conformance checker asks: non-finite observation entries
    reach the policy as 0, a non-finite action counts as 0 (no force), and the action is
    clipped to [-1, 1], so the force is always finite and within the limits.
    """

    def __init__(
        self,
        policy: Callable[[Any], Any],
        vessel: VesselParams = CYBERSHIP_II,
        name: str = "policy",
        feature_maps: bool = False,
        dt: float = 0.1,
    ) -> None:
        if not callable(policy):
            raise ConfigurationError(f"policy must be callable obs -> action, got {policy!r}")
        self.policy = policy
        self.name = name
        self.tau_max = np.asarray(vessel.tau_max, dtype=float)
        self.feature_maps = feature_maps
        self.dt = float(dt)
        self._grid = None
        if feature_maps:
            self._grid = features.GridSpec()
        self.scenario: Scenario | None = None

    def reset(self, scenario: Scenario) -> None:
        self.scenario = scenario
        history_s = self._grid.history_s if self._grid else 0.0
        self._history = HistoryWindow(history_s, self.dt)
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(scenario)

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        if self.scenario is None:
            raise ConfigurationError(f"{self.name}: act() before reset()")
        state = np.asarray(state, dtype=float).reshape(6)
        clean = np.nan_to_num(state, nan=0.0, posinf=0.0, neginf=0.0)
        obs: Any = flat_observation(clean, self.scenario.target)
        if self.feature_maps:
            if np.all(np.isfinite(state)):
                self._history.push(state)
            hist = self._history.positions() if len(self._history) else None
            obs = {
                "state": obs[:6],
                "target": obs[6:],
                "maps": features.feature_maps(self.scenario, clean, hist, self._grid),
            }
        action = np.asarray(self.policy(obs), dtype=float).reshape(3)
        action = np.clip(np.nan_to_num(action, nan=0.0), -1.0, 1.0)
        return action * self.tau_max


def rollout(
    env: Any,
    policy: Callable[[Any], Any],
    seed: int | None = None,
    options: dict | None = None,
) -> dict[str, Any]:
    """Run one episode of ``policy`` in ``env`` (a ``DockingEnv``, wrapped or not).

    ``policy.reset(scenario)`` is called after ``env.reset`` when the policy has one (a
    :class:`ControllerPolicy` needs it).

    Returns
    -------
    dict
        ``obs`` (T+1, ...) observations (flat layout: an (T+1, 9) array), ``actions`` (T, 3),
        ``rewards`` (T,), ``outcome`` (str), ``return`` (float), ``infos`` (list of T+1 dicts).
    """
    obs, info = env.reset(seed=seed, options=options)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(env.unwrapped.scenario)
    observations, actions, rewards, infos = [obs], [], [], [info]
    done = False
    while not done:
        action = np.asarray(policy(obs), dtype=float)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        infos.append(info)
        done = terminated or truncated
    flat = not isinstance(observations[0], dict)
    return {
        "obs": np.array(observations) if flat else observations,
        "actions": np.array(actions).reshape(-1, 3),
        "rewards": np.array(rewards),
        "outcome": infos[-1]["outcome"],
        "return": float(np.sum(rewards)),
        "infos": infos,
    }
