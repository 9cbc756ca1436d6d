"""``DockingEnv``: the docking task as a Gymnasium environment, on the simulator's own plant.

The environment steps :class:`asv.sim.Plant`, the object :func:`asv.sim.run_episode` steps, so
an agent meets exactly the saturation, thruster lag, current and gusts a controller meets in
the benchmark (see docs/envs.md for the spaces and the reward in full).

Observation (``feature_maps=False``, the default): a ``Box`` of shape (9,), float64,
``[x, y, psi, u, v, r, x_t, y_t, psi_t]``: the plant state (m, m, rad wrapped to (-pi, pi],
m/s, m/s, rad/s) and the docking target pose. With ``feature_maps=True`` a ``Dict`` of
``state`` (6,), ``target`` (3,) and ``maps`` (9, 40, 40) float32, the vessel-centred feature
maps the reward model sees (:func:`asv.features.feature_maps`, with the last 5 s of positions).

Action: a ``Box`` [-1, 1]^3, float32: the generalised force normalised by the thrust limits,
``tau = action * tau_max`` (N, N, N m); out-of-range values are clipped, non-finite ones raise.

Episodes end as :func:`asv.sim.run_episode` ends them: ``terminated`` on docked, collision or a
non-finite state, ``truncated`` when the time limit is reached; ``info["outcome"]`` names it.

Scenarios come from a harbour family (``family``, :mod:`asv.families`: ``paper``, the default,
or ``varied``, a new harbour with clutter per seed) or a user's harbour (``harbour_spec``, a
:class:`~asv.families.HarbourSpec`, e.g. from :func:`asv.harbour_file.load_harbour`); the vessel
starts at the scenario's spawn pose and ``spawn_velocity``, as in the benchmark.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from asv.errors import ConfigurationError, ScenarioError
from asv.families import FAMILIES, VARIED, HarbourSpec, episode_time_limit, scenario_for
from asv.harbour import HarbourConfig, Scenario
from asv.history import HistoryWindow
from asv.reward_models import check_reward_model, load_reward_model
from asv.sim import Disturbance, Plant, PlantConfig
from asv.traffic import drawn_count
from asv.vessel import CYBERSHIP_II, VesselParams, wrap_angle

REWARDS = ("shaped", "learned")
OBS_SIZE = 9  # state (6) + target pose (3)
SCENARIO_DRAWS = 20  # scenario seeds tried by reset before it gives up
MIN_DT_S = 1e-3
"""Shortest control period, s: with :data:`asv.cli.MAX_EPISODE_TIME_S` (the longest
``max_time``) at most 3.6 million steps an episode (the plant sizes its arrays by them)."""
MAX_DT_S = 10.0  # longest control period, s
MAX_SCENARIO_SEED = 2**32 - 1  # options={"scenario_seed": k}: numpy's 32-bit seed range


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the shaped reward (see :meth:`DockingEnv.step`); all finite, >= 0."""

    progress: float = 10.0  # per m the distance to the target shrinks
    heading: float = 1.0  # per rad the heading error to the target shrinks
    docked: float = 100.0  # bonus on docking
    collision: float = 100.0  # penalty on a collision (or a non-finite state)
    effort: float = 0.1  # per step, times the mean squared normalised action
    time: float = 0.01  # per step

    def __post_init__(self) -> None:
        values = [getattr(self, f) for f in self.__dataclass_fields__]
        if not all(math.isfinite(v) and v >= 0 for v in values):
            raise ConfigurationError(f"reward weights must be finite and >= 0, got {self}")


@dataclass(frozen=True)
class EnvConfig:
    """What :class:`DockingEnv` simulates and rewards.

    ``family`` (a name in :data:`asv.families.FAMILIES`) or ``harbour_spec`` (a user's harbour,
    which then must come without a family other than ``paper``) say where the scenarios come
    from; ``harbour`` is the paper family's layout and is refused beside the others, which
    draw their own. A path (``str`` or ``os.PathLike``) as ``harbour`` or ``harbour_spec`` is
    a TOML harbour file (``asvdock --harbour FILE``), read with
    :func:`asv.harbour_file.load_harbour` into ``harbour_spec``. ``dt`` is at least
    :data:`MIN_DT_S`, ``max_time`` at most :data:`asv.cli.MAX_EPISODE_TIME_S` (1 h);
    ``max_time`` None: :func:`asv.families.episode_time_limit` (150 s for the paper family,
    300 s otherwise), see :attr:`time_limit`.
    """

    harbour: HarbourConfig = field(default_factory=HarbourConfig)
    vessel: VesselParams = CYBERSHIP_II
    dt: float = 0.1  # s, control period
    max_time: float | None = None  # s, then truncated; None: the family's time limit
    thrust_time_constant: float | None = None  # s; None: the vessel's own (as PlantConfig)
    disturbances: tuple[str, ...] = ("calm",)  # presets of Disturbance.named; reset draws one
    reward: str = "shaped"  # or "learned": the reward model's reward at the vessel's cell
    reward_model: str | None = None  # checkpoint for reward="learned"; None: the shipped one
    weights: RewardWeights = field(default_factory=RewardWeights)
    feature_maps: bool = False  # observe the reward model's feature maps too (a Dict space)
    family: str = "paper"  # harbour family of the scenarios (asv.families)
    harbour_spec: HarbourSpec | None = None  # a user's harbour instead of a family
    # Moving vessels drawn into every scenario (asv.traffic_draw, seeded by the scenario),
    # 0..3; with traffic the observation is a Dict with a "traffic" entry (TRAFFIC_FEATURES).
    traffic: int = 0

    def __post_init__(self) -> None:
        self._read_harbour_files()
        drawn_count(self.traffic)
        if not isinstance(self.harbour, HarbourConfig):
            raise ConfigurationError(
                f"harbour must be an asv.harbour.HarbourConfig or the path of a TOML harbour "
                f"file, got {type(self.harbour).__name__} {self.harbour!r:.60}"
            )
        if not isinstance(self.family, str) or self.family not in FAMILIES:
            raise ConfigurationError(
                f"unknown harbour family {self.family!r:.60}; known: {', '.join(FAMILIES)}"
            )
        self._check_times()
        if self.harbour_spec is not None:
            if not isinstance(self.harbour_spec, HarbourSpec):
                raise ConfigurationError(
                    f"harbour_spec must be an asv.families.HarbourSpec (asv.harbour_file."
                    f"load_harbour reads one from a TOML file), got {self.harbour_spec!r}"
                )
            if self.family != "paper":
                raise ConfigurationError(
                    f"family {self.family!r} and harbour_spec {self.harbour_spec.name!r}: "
                    "give one of them"
                )
        if self.drawn_harbour and self.harbour != HarbourConfig():
            raise ConfigurationError(
                f"harbour (a HarbourConfig) is the paper family's layout; the "
                f"{self.scenario_source} harbour draws its own: leave harbour at its default"
            )
        if self.reward not in REWARDS:
            raise ConfigurationError(f"unknown reward {self.reward!r}; known: {REWARDS}")
        if not self.disturbances:
            raise ConfigurationError("disturbances needs at least one preset name")
        for name in self.disturbances:
            Disturbance.named(name)  # raises on an unknown name
        PlantConfig(dt=self.dt, max_time=self.time_limit)  # validates dt and max_time

    def _read_harbour_files(self) -> None:
        """A path (str or os.PathLike) as ``harbour`` or ``harbour_spec``: the TOML harbour
        file it names, read with :func:`asv.harbour_file.load_harbour` (as ``--harbour FILE``)."""
        given = [
            name
            for name in ("harbour", "harbour_spec")
            if isinstance(getattr(self, name), str | os.PathLike)
        ]
        if not given:
            return
        if len(given) == 2 or (given == ["harbour_spec"] and self.harbour != HarbourConfig()):
            raise ConfigurationError("harbour and harbour_spec: give one of them")
        from asv.harbour_file import load_harbour  # noqa: PLC0415

        spec = load_harbour(getattr(self, given[0]))
        object.__setattr__(self, "harbour_spec", spec)
        object.__setattr__(self, "harbour", HarbourConfig())

    def _check_times(self) -> None:
        """``dt`` and ``max_time`` within their limits, before the plant sizes its arrays."""
        from asv.cli import MAX_EPISODE_TIME_S  # noqa: PLC0415 - the CLI's limits, the same

        checks = [("dt", self.dt, MIN_DT_S, MAX_DT_S)]
        if self.max_time is not None:  # at least one step of this env's dt
            checks.append(("max_time", self.max_time, self.dt, MAX_EPISODE_TIME_S))
        for name, value, low, high in checks:
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0 and low <= value <= high):
                raise ConfigurationError(
                    f"{name} must be a number of seconds > 0, from {low:g} to {high:g}, got "
                    f"{value!r:.60}"
                )

    @property
    def drawn_harbour(self) -> bool:
        """True when the scenarios are not the paper family's (varied or a user's harbour)."""
        return self.family != "paper" or self.harbour_spec is not None

    @property
    def scenario_source(self) -> str:
        """The family's name, or the user's harbour's (as recorded in ``Scenario.family``)."""
        return self.family if self.harbour_spec is None else self.harbour_spec.name

    @property
    def time_limit(self) -> float:
        """s, the episode time limit: ``max_time``, or the family's when that is None."""
        if self.max_time is not None:
            return self.max_time
        return episode_time_limit(self.family, self.harbour_spec)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax), m, that holds every scenario's basin (and so its target).

        The varied family's basins grow with each of its ranges, so the harbour of all the
        largest values bounds them all.
        """
        if self.harbour_spec is not None:
            return self.harbour_spec.config.bounds
        if self.family == "varied":
            r = VARIED
            return HarbourConfig(
                n_bays_per_side=r.bays_per_side[1],
                bay_width=r.bay_width[1],
                bay_depth=r.bay_depth[1],
                waterway_width=r.waterway_width[1],
                pier_width=r.pier_width[1],
                end_margin=r.end_margin[1],
            ).bounds
        return self.harbour.bounds

    def scenario(self, seed: int) -> Scenario:
        """Scenario ``seed`` of the configured family or harbour (the benchmark's, index 0),
        with ``traffic`` vessels drawn into it."""
        from asv.traffic_draw import with_traffic  # noqa: PLC0415

        scenario = scenario_for(
            self.family, seed, harbour=self.harbour_spec, config=self.harbour, vessel=self.vessel
        )
        return with_traffic(scenario, self.traffic)

    def plant(self, disturbance: str, seed: int) -> PlantConfig:
        """The plant of one episode: the benchmark's convention, gusts seeded by the scenario."""
        return PlantConfig(
            dt=self.dt,
            max_time=self.time_limit,
            thrust_time_constant=self.thrust_time_constant,
            disturbance=Disturbance.named(disturbance, seed=seed),
        )


def _scenario_seed(value: object) -> int:
    """``options["scenario_seed"]``: an integer in ``[0, MAX_SCENARIO_SEED]``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigurationError(
            f"reset option 'scenario_seed' must be an integer, got {type(value).__name__} "
            f"{value!r:.60}"
        )
    if not 0 <= value <= MAX_SCENARIO_SEED:
        raise ConfigurationError(
            f"reset option 'scenario_seed' must be from 0 to {MAX_SCENARIO_SEED}, got {value}"
        )
    return int(value)


def _action(action: object) -> np.ndarray:
    """The action as 3 real, finite float64 numbers; anything else raises (a complex action
    would lose its imaginary part, a string or object array would be parsed or fail later)."""
    raw = np.asarray(action)
    if raw.dtype.kind not in "biuf":
        raise ConfigurationError(
            f"action must be 3 real numbers (normalised force), got dtype {raw.dtype}"
        )
    if raw.size != 3:
        raise ConfigurationError(f"action must have 3 numbers, got shape {raw.shape}")
    a = raw.astype(float).reshape(3)
    if not np.all(np.isfinite(a)):
        raise ConfigurationError(f"action must be finite, got {a}")
    return a


def flat_observation(state: np.ndarray, target: tuple[float, float, float]) -> np.ndarray:
    """The default observation (9,) float64: state (psi wrapped) then target pose."""
    state = np.asarray(state, dtype=float).reshape(6)
    obs = np.concatenate([state, np.asarray(target, dtype=float)])
    obs[2] = wrap_angle(obs[2]) if math.isfinite(obs[2]) else obs[2]
    return obs


#: Per traffic slot of the observation: present (1/0), its position in the vessel's body frame
#: (m), its heading relative to the vessel's (cos, sin), its velocity in the body frame (m/s,
#: from its last two poses).
TRAFFIC_FEATURES = (
    "present",
    "x_body",
    "y_body",
    "cos_heading",
    "sin_heading",
    "vx_body",
    "vy_body",
)


def traffic_observation(
    state: np.ndarray, poses: np.ndarray, previous: np.ndarray | None, dt: float, slots: int
) -> np.ndarray:
    """The ``traffic`` entry (slots, 7): the present vessels nearest first
    (:data:`TRAFFIC_FEATURES`), empty slots all zero.

    Parameters
    ----------
    state : (6,) the vessel's state
    poses, previous : (M, 3) the traffic's poses now and a step before (NaN: gone)
    dt : float, s between them
    slots : int
    """
    out = np.zeros((slots, len(TRAFFIC_FEATURES)))
    if not np.all(np.isfinite(state[:3])):
        return out
    present = [m for m in range(len(poses)) if np.all(np.isfinite(poses[m]))]
    present.sort(key=lambda m: math.dist(poses[m, :2], state[:2]))
    c, s = math.cos(state[2]), math.sin(state[2])
    to_body = np.array([[c, s], [-s, c]])
    for j, m in enumerate(present[:slots]):
        vel = np.zeros(2)
        if previous is not None and np.all(np.isfinite(previous[m])):
            vel = (poses[m, :2] - previous[m, :2]) / dt
        rel = wrap_angle(poses[m, 2] - state[2])
        out[j] = [1.0, *(to_body @ (poses[m, :2] - state[:2])), math.cos(rel), math.sin(rel),
                  *(to_body @ vel)]  # fmt: skip
    return out


def split_observation(obs: Any) -> tuple[np.ndarray, np.ndarray]:
    """State (6,) and target (3,) from either observation layout (flat or ``Dict``)."""
    if isinstance(obs, dict):
        return np.asarray(obs["state"], dtype=float), np.asarray(obs["target"], dtype=float)
    obs = np.asarray(obs, dtype=float)
    if obs.shape != (OBS_SIZE,):
        raise ConfigurationError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
    return obs[:6], obs[6:]


def shaped_reward(
    scenario: Scenario,
    before: np.ndarray,
    after: np.ndarray,
    action: np.ndarray,
    outcome: str,
    weights: RewardWeights,
    learned: float | None = None,
) -> float:
    """The env's reward for one step from state ``before`` to ``after`` (6,) each.

    ``progress * (d0 - d1) + heading * (h0 - h1) - effort * mean(action**2) - time``, plus
    ``docked`` when ``outcome == "docked"``, minus ``collision`` for ``"collision"``,
    ``"traffic_collision"`` or ``"invalid_state"`` (then the progress terms are left out).
    ``learned`` (the reward model's reward at the vessel's cell) replaces the two progress
    terms when given.
    """
    w = weights
    reward = -w.effort * float(np.mean(np.square(action))) - w.time
    if outcome == "invalid_state":
        return reward - w.collision
    if learned is not None:
        reward += learned
    else:
        d0, h0 = scenario.target_errors(before[:3])
        d1, h1 = scenario.target_errors(after[:3])
        reward += w.progress * (d0 - d1) + w.heading * (h0 - h1)
    if outcome in ("collision", "traffic_collision"):
        reward -= w.collision
    elif outcome == "docked":
        reward += w.docked
    return float(reward)


class DockingEnv(gym.Env):
    """Dock a fully actuated 3-DOF vessel in a harbour scenario; ``asv-docking/Dock-v0``.

    Parameters
    ----------
    config : EnvConfig, optional
    render_mode : {None, "rgb_array", "human"}
        ``rgb_array``: :meth:`render` returns an (H, W, 3) uint8 image of the scenario and the
        trajectory so far (the figures of :mod:`asv.plotting`); ``human``: the same figure,
        redrawn every step (a window only with an interactive matplotlib backend).
    model : reward model, optional
        The reward model of ``reward="learned"`` and of ``feature_maps`` (anything with
        ``grid``, ``features`` and ``reward_maps``: :class:`asv.reward_models.MapRewardModel`),
        injected; without it the env gets the one ``reward_model`` names from irl's announced
        factory (:func:`asv.reward_models.load_reward_model`). Not both.
    **overrides
        Fields of :class:`EnvConfig` (``gymnasium.make("asv-docking/Dock-v0", reward=...)``).

    Notes
    -----
    ``reset(seed=s)`` draws, from ``self.np_random``, the scenario seed (then
    :meth:`EnvConfig.scenario`: :func:`asv.families.family_scenario` of ``family``, or a draw
    in ``harbour_spec``) and the disturbance preset; the gusts are seeded with the scenario
    seed, as in the benchmark. ``options={"scenario_seed": k}`` or
    ``options={"scenario": scenario}`` and ``options={"disturbance": name}`` fix them. The
    vessel starts at the scenario's spawn, moving at its ``spawn_velocity`` (at rest in the
    paper family).

    Reward (``reward="shaped"``), per step from state s to s'::

        progress * (d(s) - d(s')) + heading * (h(s) - h(s'))
        - effort * mean(action**2) - time
        + docked [docked at s'] - collision [collision or non-finite state at s']

    with d the distance (m) to the target and h the absolute heading error (rad). With
    ``reward="learned"`` the first line is replaced by the reward model's raw reward at the
    vessel's cell (the centre of its vessel-centred map at s'), the terminal terms kept.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import asv.envs  # registers asv-docking/Dock-v0
    >>> env = gym.make("asv-docking/Dock-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        model: Any = None,
        **overrides,
    ) -> None:
        super().__init__()
        config = config or EnvConfig()
        if overrides:
            unknown = sorted(set(overrides) - set(EnvConfig.__dataclass_fields__))
            if unknown:
                raise ConfigurationError(
                    f"unknown DockingEnv option(s) {unknown}; known: "
                    f"{sorted(EnvConfig.__dataclass_fields__)}"
                )
            config = replace(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigurationError(
                f"unknown render_mode {render_mode!r}; known: {self.metadata['render_modes']}"
            )
        self.config = config
        self.render_mode = render_mode
        self.tau_max = np.asarray(config.vessel.tau_max, dtype=float)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        x0, y0, x1, y1 = config.bounds
        state_low = np.array([-np.inf, -np.inf, -np.pi, -np.inf, -np.inf, -np.inf])
        state_high = np.array([np.inf, np.inf, np.pi, np.inf, np.inf, np.inf])
        target_low, target_high = np.array([x0, y0, -np.pi]), np.array([x1, y1, np.pi])
        self._model = None
        if model is not None:  # injected: the env loads nothing
            if config.reward_model is not None:
                raise ConfigurationError(
                    f"give the reward model once: model= or reward_model "
                    f"({config.reward_model!r}), not both"
                )
            self._model = check_reward_model(model)
        elif config.feature_maps or config.reward == "learned":
            self._model = load_reward_model(config.reward_model)
        if config.feature_maps or config.traffic:
            entries = {
                "state": spaces.Box(state_low, state_high, dtype=np.float64),
                "target": spaces.Box(target_low, target_high, dtype=np.float64),
            }
            if config.feature_maps:
                size = self._model.grid.size
                shape = (9, size, size)
                entries["maps"] = spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)
            if config.traffic:
                shape = (config.traffic, len(TRAFFIC_FEATURES))
                entries["traffic"] = spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float64)
            self.observation_space = spaces.Dict(entries)
        else:
            self.observation_space = spaces.Box(
                np.concatenate([state_low, target_low]),
                np.concatenate([state_high, target_high]),
                dtype=np.float64,
            )
        self.scenario: Scenario | None = None
        self.plant: Plant | None = None
        self.disturbance = config.disturbances[0]
        self.outcome = ""
        self._trajectory: list[np.ndarray] = []
        self._figure = None

    # ---------------------------------------------------------------------------- gymnasium
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"scenario", "scenario_seed", "disturbance"})
        if unknown:
            raise ConfigurationError(f"unknown reset option(s) {unknown}")
        cfg = self.config
        scenario = options.get("scenario")
        if scenario is not None and not isinstance(scenario, Scenario):
            raise ConfigurationError(
                f"reset option 'scenario' must be an asv.harbour.Scenario, got "
                f"{type(scenario).__name__} {scenario!r:.60}; for a scenario by its seed give "
                "options={'scenario_seed': k}"
            )
        if scenario is None and "scenario_seed" in options:
            scenario = cfg.scenario(_scenario_seed(options["scenario_seed"]))
        if "disturbance" in options:
            if not isinstance(options["disturbance"], str):
                raise ConfigurationError(
                    f"reset option 'disturbance' must be a preset name (str), got "
                    f"{options['disturbance']!r:.60}"
                )
            Disturbance.named(options["disturbance"])  # raises on an unknown name
        failure = None
        for _ in range(SCENARIO_DRAWS):
            if scenario is not None:
                break
            try:
                seed_k = int(self.np_random.integers(0, 2**31 - 1))
                scenario = cfg.scenario(seed_k)
            except ScenarioError as exc:  # no solvable scenario from this seed: draw again
                failure = exc
        if scenario is None:
            raise ScenarioError(
                f"{SCENARIO_DRAWS} {cfg.scenario_source} scenario draws in a row failed "
                f"(the last: {failure})"
            )
        if "disturbance" in options:
            self.disturbance = str(options["disturbance"])
        elif len(cfg.disturbances) > 1:
            self.disturbance = cfg.disturbances[int(self.np_random.integers(len(cfg.disturbances)))]
        else:
            self.disturbance = cfg.disturbances[0]
        self.scenario = scenario
        self.plant = Plant(cfg.plant(self.disturbance, scenario.seed), cfg.vessel)
        state = self.plant.reset(scenario)
        self.outcome = ""
        history_s = self._model.grid.history_s if self._model else 0.0
        self._history = HistoryWindow(history_s, cfg.dt)
        self._history.push(state)
        self._trajectory = [state.copy()]
        self._last_traffic = None  # the traffic's poses a step before (velocities)
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(np.zeros(3))

    def step(self, action):
        if self.plant is None:
            raise ConfigurationError("step() before reset()")
        if self.outcome:
            raise ConfigurationError(f"step() after the episode ended ({self.outcome}); reset()")
        a = _action(action)
        a = np.clip(a, -1.0, 1.0)
        plant, sc, w = self.plant, self.scenario, self.config.weights
        before = self.plant.state.copy()
        self._last_traffic = plant.traffic.poses() if self.config.traffic else None
        applied = plant.step(a * self.tau_max)
        state = plant.state
        self._trajectory.append(state.copy())
        self._history.push(state)
        terminated, truncated = False, False
        if not np.all(np.isfinite(state)):
            self.outcome, terminated = "invalid_state", True
        elif plant.in_collision():
            self.outcome, terminated = "collision", True
        elif plant.in_traffic_collision():
            self.outcome, terminated = "traffic_collision", True
        elif plant.is_docked():
            self.outcome, terminated = "docked", True
        elif plant.k >= plant.n_steps:
            self.outcome, truncated = "timeout", True
        learned = None
        if self.config.reward == "learned" and self.outcome != "invalid_state":
            learned = self._learned_reward(state)
        reward = shaped_reward(sc, before, state, a, self.outcome, w, learned)
        if self.render_mode == "human":
            self.render()
        obs = self._observation()
        return obs, float(reward), terminated, truncated, self._info(applied)

    def render(self):
        if self.render_mode is None or self.scenario is None:
            return None
        import matplotlib.pyplot as plt

        from asv.plotting import draw_scenario, draw_trajectory

        if self._figure is None:
            self._figure = plt.figure(figsize=(8, 4.8), dpi=80)
        fig = self._figure
        fig.clf()
        ax = fig.add_subplot()
        draw_scenario(ax, self.scenario, label_bays=False)
        eta = np.array(self._trajectory)[:, :3]
        if np.all(np.isfinite(eta)):
            draw_trajectory(ax, self.scenario, eta, outline_every_m=2.0)
        t = self.plant.t if self.plant else 0.0
        ax.set_title(f"t = {t:.1f} s {self.outcome}", fontsize=9)
        fig.canvas.draw()
        if self.render_mode == "human":
            plt.pause(1.0 / self.metadata["render_fps"])
            return None
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None

    # ------------------------------------------------------------------------------ helpers
    def _observation(self):
        state = self.plant.state
        cfg = self.config
        obs = flat_observation(state, self.scenario.target)
        if not (cfg.feature_maps or cfg.traffic):
            return obs
        out = {"state": obs[:6], "target": obs[6:]}
        if cfg.feature_maps:
            maps = self._maps(state) if np.all(np.isfinite(state)) else None
            size = self._model.grid.size
            out["maps"] = maps if maps is not None else np.zeros((9, size, size), np.float32)
        if cfg.traffic:
            out["traffic"] = traffic_observation(
                state, self.plant.traffic.poses(), self._last_traffic, cfg.dt, cfg.traffic
            )
        return out

    def _maps(self, state: np.ndarray) -> np.ndarray:
        # One feature stack per step, shared by the observation and the learned reward.
        key = (id(self.plant), self.plant.k)
        if getattr(self, "_maps_key", None) != key:
            self._maps_cache = self._model.features(self.scenario, state, self._history.positions())
            self._maps_key = key
        return self._maps_cache

    def _learned_reward(self, state: np.ndarray) -> float:
        import torch  # a network's maps need no gradient here

        with torch.no_grad():
            reward = np.asarray(self._model.reward_maps(self._maps(state)[None])[0])
        centre = state[:2]
        row, col = self._model.grid.world_to_cell(centre, centre)[0]
        return float(reward[row, col])

    def _info(self, applied: np.ndarray) -> dict:
        pos_err, heading_err = self.scenario.target_errors(self.plant.state[:3])
        return {
            "t": self.plant.t,
            "scenario_seed": self.scenario.seed,
            "disturbance": self.disturbance,
            "outcome": self.outcome,
            "distance_m": pos_err,
            "heading_error_rad": heading_err,
            "tau_applied": np.asarray(applied, dtype=float),
        }
