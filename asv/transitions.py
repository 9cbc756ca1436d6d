"""Demonstrations as (obs, act, next_obs, done) transitions in the env's observation layout.

:func:`to_transitions` (re-exported as ``asv.dataset.to_transitions``) turns recorded expert
demonstrations into flat arrays that the ``imitation`` library takes as they are
(``imitation.data.types.Transitions(**t.imitation_fields())``) and that Minari-style users split
into episodes with ``episode_ids`` (``rewards``, ``terminations``, ``truncations`` included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv.envs.docking import RewardWeights, flat_observation, shaped_reward
from asv.errors import ConfigurationError, DatasetError
from asv.features import GridSpec, feature_maps
from asv.history import HistoryWindow
from asv.vessel import CYBERSHIP_II, VesselParams

TERMINAL_OUTCOMES = ("docked", "collision", "traffic_collision", "invalid_state")


@dataclass(frozen=True)
class Transitions:
    """T transitions of all demonstrations, concatenated in order.

    ``obs`` and ``next_obs`` are (T, 9) float64 arrays in the flat layout of
    :class:`asv.envs.DockingEnv`, or dicts of arrays (``state`` (T, 6), ``target`` (T, 3),
    ``maps`` (T, 9, 40, 40)) with ``feature_maps=True``.
    """

    obs: Any  # (T, 9) or dict of (T, ...) arrays
    acts: np.ndarray  # (T, 3) normalised force in [-1, 1], from the recorded force
    next_obs: Any  # like obs
    dones: np.ndarray  # (T,) bool: the last transition of each demonstration
    infos: np.ndarray  # (T,) object array of dicts: t, episode, outcome
    rewards: np.ndarray  # (T,) float64: the env's shaped reward (default weights)
    terminations: np.ndarray  # (T,) bool: last step of a docked/collision demonstration
    truncations: np.ndarray  # (T,) bool: last step of a timeout
    episode_ids: np.ndarray  # (T,) int64: index of the demonstration in the input

    def __len__(self) -> int:
        return len(self.acts)

    def imitation_fields(self) -> dict[str, Any]:
        """The five fields ``imitation.data.types.Transitions`` takes, by its names."""
        return {
            "obs": self.obs,
            "acts": self.acts,
            "infos": self.infos,
            "next_obs": self.next_obs,
            "dones": self.dones,
        }


def to_transitions(
    demos: Sequence[Any],
    vessel: VesselParams = CYBERSHIP_II,
    feature_maps: bool = False,
    weights: RewardWeights | None = None,
    dt: float = 0.1,
    action: str = "commanded",
) -> Transitions:
    """Transitions of recorded demonstrations (:class:`asv.dataset.Demonstration` or anything
    with ``scenario``, ``eta`` (N+1, 3), ``nu`` (N+1, 3), ``tau`` (N, 3), ``outcome`` and,
    optionally, ``tau_cmd`` (N, 3)).

    Parameters
    ----------
    demos : sequence of demonstrations
    vessel : VesselParams
        ``acts = clip(force / tau_max, -1, 1)`` for the force chosen by ``action``.
    feature_maps : bool
        Observations as the env's ``Dict`` layout with the feature maps (memory: 57 kB a step).
    weights : RewardWeights, optional
        Weights of ``rewards`` (the env's defaults when omitted).
    dt : float
        s, control period of the demonstrations (for the feature maps' 5 s history).
    action : {"commanded", "applied"}
        Which force labels the actions. "commanded" (the default) is the expert's own decision,
        ``tau_cmd`` (``tau`` for records without it): with DART-style force noise the applied
        ``tau`` also holds the injected force, which the expert did not choose, and imitating it
        would teach the noise. "applied" is what the plant executed (replays the states exactly).

    Raises
    ------
    DatasetError
        A demonstration whose arrays do not line up.
    ConfigurationError
        An unknown ``action``.
    """
    if action not in ("commanded", "applied"):
        raise ConfigurationError(f"action must be 'commanded' or 'applied', got {action!r}")
    weights = weights or RewardWeights()
    tau_max = np.asarray(vessel.tau_max, dtype=float)
    parts = [
        _demo_transitions(i, demo, action, tau_max, weights, dt, feature_maps)
        for i, demo in enumerate(demos)
    ]
    parts = [p for p in parts if p is not None]
    if not parts:
        raise DatasetError("no transitions: every demonstration is empty")

    def stacked(key: str) -> np.ndarray:
        return np.concatenate([p[key] for p in parts])

    flat_obs, flat_next = stacked("obs"), stacked("next_obs")
    if feature_maps:
        # maps of states 0..N per demonstration: obs takes 0..N-1, next_obs 1..N.
        m_obs = np.concatenate([p["maps"][:-1] for p in parts])
        m_next = np.concatenate([p["maps"][1:] for p in parts])
        o = {"state": flat_obs[:, :6], "target": flat_obs[:, 6:], "maps": m_obs}
        no = {"state": flat_next[:, :6], "target": flat_next[:, 6:], "maps": m_next}
    else:
        o, no = flat_obs, flat_next
    infos = [info for p in parts for info in p["infos"]]
    info_arr = np.empty(len(infos), dtype=object)
    info_arr[:] = infos
    return Transitions(
        obs=o,
        acts=stacked("acts"),
        next_obs=no,
        dones=stacked("dones"),
        infos=info_arr,
        rewards=stacked("rewards"),
        terminations=stacked("terms"),
        truncations=stacked("truncs"),
        episode_ids=stacked("ids"),
    )


def _demo_transitions(
    i: int,
    demo: Any,
    action: str,
    tau_max: np.ndarray,
    weights: RewardWeights,
    dt: float,
    feature_maps: bool,
) -> dict[str, Any] | None:
    """The transitions of demonstration ``i`` as arrays by name (None when it is empty)."""
    states = np.hstack([np.asarray(demo.eta, float), np.asarray(demo.nu, float)])
    tau = np.asarray(demo.tau, dtype=float).reshape(-1, 3)
    commanded = getattr(demo, "tau_cmd", None)
    if action == "commanded" and commanded is not None:
        commanded = np.asarray(commanded, dtype=float).reshape(-1, 3)
        if commanded.shape != tau.shape:
            raise DatasetError(
                f"demonstration {i}: tau_cmd {commanded.shape} and tau {tau.shape} differ"
            )
        tau = commanded
    n = len(tau)
    if len(states) != n + 1:
        raise DatasetError(
            f"demonstration {i}: {len(states)} states need {len(states) - 1} forces, got {n}"
        )
    if n == 0:
        return None
    sc = demo.scenario
    flat = np.array([flat_observation(s, sc.target) for s in states])
    a = np.clip(tau / tau_max, -1.0, 1.0)
    last = np.zeros(n, dtype=bool)
    last[-1] = True
    outcome = [""] * n
    outcome[-1] = demo.outcome if demo.outcome in (*TERMINAL_OUTCOMES, "timeout") else ""
    rewards = [
        shaped_reward(sc, states[k], states[k + 1], a[k], outcome[k], weights) for k in range(n)
    ]
    return {
        "obs": flat[:-1],
        "next_obs": flat[1:],
        "acts": a,
        "dones": last,
        "terms": last & (demo.outcome in TERMINAL_OUTCOMES),
        "truncs": last & (demo.outcome == "timeout"),
        "ids": np.full(n, i, dtype=np.int64),
        "rewards": np.array(rewards),
        "infos": [{"t": k * dt, "episode": i, "outcome": outcome[k]} for k in range(n)],
        "maps": _maps(sc, states, dt) if feature_maps else None,
    }


def _maps(scenario, states: np.ndarray, dt: float) -> np.ndarray:
    """Feature maps (N+1, 9, H, W) along a demonstration, with the env's history window."""
    grid = GridSpec()
    history = HistoryWindow(grid.history_s, dt)
    out = []
    for s in states:
        history.push(s)
        out.append(feature_maps(scenario, s, history.positions(), grid))
    return np.array(out)
