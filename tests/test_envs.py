"""The Gymnasium environment (asv.envs): Gymnasium's own checker, seeding, vector envs, the
reward against hand computations, and agreement with asv.sim.run_episode step by step."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import asv.envs  # noqa: F401 - registers the env
from asv.envs import (
    ENV_ID,
    ControllerPolicy,
    DockingEnv,
    PolicyController,
    RewardWeights,
    rollout,
)
from asv.errors import ConfigurationError
from asv.expert import RrtStarPdExpert
from asv.harbour import HarbourConfig, make_scenario
from asv.sim import Disturbance, PlantConfig, check_controller, run_episode
from asv.vessel import CYBERSHIP_II

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


# check_env warns about the unbounded state components (position and velocity are unbounded).
UNBOUNDED = pytest.mark.filterwarnings("ignore:.*Box observation space m.*:UserWarning")


def test_registered_and_made_by_id():
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, DockingEnv)
    env2 = gym.make("asv.envs:asv-docking/Dock-v0", max_time=5.0)
    assert env2.unwrapped.config.max_time == 5.0
    with pytest.raises(ConfigurationError, match="unknown DockingEnv option"):
        DockingEnv(max_tme=5.0)
    with pytest.raises(ConfigurationError, match="render_mode"):
        DockingEnv(render_mode="ascii")
    with pytest.raises(ConfigurationError, match="unknown disturbance"):
        DockingEnv(disturbances=("storm",))


def test_spaces():
    env = DockingEnv()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.observation_space.shape == (9,)
    assert env.observation_space.dtype == np.float64
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    sc = env.scenario
    np.testing.assert_array_equal(obs, [*sc.spawn, 0.0, 0.0, 0.0, *sc.target])
    assert info["scenario_seed"] == sc.seed and info["t"] == 0.0 and info["outcome"] == ""


@UNBOUNDED
def test_gymnasium_check_env_passes():
    # Made by id (the env then has a spec, so the checker tries the other render modes too).
    check_env(gym.make(ENV_ID, max_time=3.0).unwrapped)
    check_env(DockingEnv(max_time=3.0, disturbances=("calm", "current", "gusts")))
    check_env(gym.make(ENV_ID, max_time=3.0, render_mode="rgb_array").unwrapped)


@UNBOUNDED
@pytest.mark.slow
def test_gymnasium_check_env_with_feature_maps_and_learned_reward():
    env = DockingEnv(max_time=2.0, feature_maps=True, reward="learned")
    check_env(env)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"state", "target", "maps"} and obs["maps"].shape == (9, 40, 40)


def test_seeded_resets_reproduce():
    def run(seed):
        env = DockingEnv(disturbances=("calm", "current", "gusts"))
        env.action_space.seed(seed)
        obs, info = env.reset(seed=seed)
        out = [obs]
        for _ in range(15):
            obs, reward, *_ = env.step(env.action_space.sample())
            out.append(np.append(obs, reward))
        return info, out

    (i1, a), (i2, b) = run(7), run(7)
    assert i1.pop("tau_applied").tolist() == i2.pop("tau_applied").tolist() == [0.0] * 3
    assert i1 == i2
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    seeds = {DockingEnv().reset(seed=s)[1]["scenario_seed"] for s in range(8)}
    assert len(seeds) == 8
    # The disturbance preset is drawn too; all three appear over a few seeds.
    env = DockingEnv(disturbances=("calm", "current", "gusts"))
    assert {env.reset(seed=s)[1]["disturbance"] for s in range(12)} == {"calm", "current", "gusts"}


def test_reset_options_fix_scenario_and_disturbance():
    env = DockingEnv()
    _, info = env.reset(options={"scenario_seed": 5, "disturbance": "gusts"})
    assert info["scenario_seed"] == 5 and info["disturbance"] == "gusts"
    assert env.scenario == make_scenario(5)
    assert env.plant.config.disturbance == Disturbance.named("gusts", seed=5)
    with pytest.raises(ConfigurationError, match="unknown reset option"):
        env.reset(options={"seed": 1})


def _state_of(obs):
    return np.asarray(obs[:6])


def test_shaped_reward_by_hand():
    w = RewardWeights()
    env = DockingEnv()
    obs0, _ = env.reset(options={"scenario_seed": 0})
    sc = env.scenario
    action = np.array([0.5, -0.2, 0.1])
    obs1, reward, terminated, truncated, info = env.step(action)
    assert not terminated and not truncated
    x0, x1 = _state_of(obs0), _state_of(obs1)
    d = [math.dist(x[:2], sc.target[:2]) for x in (x0, x1)]
    h = [abs((x[2] - sc.target[2] + math.pi) % (2 * math.pi) - math.pi) for x in (x0, x1)]
    expected = (
        w.progress * (d[0] - d[1])
        + w.heading * (h[0] - h[1])
        - w.effort * np.mean(action**2)
        - w.time
    )
    assert reward == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(info["tau_applied"], action * TAU_MAX)
    # Out-of-range actions are clipped: 5 acts as 1.
    e1, e2 = DockingEnv(), DockingEnv()
    e1.reset(options={"scenario_seed": 0})
    e2.reset(options={"scenario_seed": 0})
    np.testing.assert_array_equal(e1.step([5.0, -5.0, 0.0])[0], e2.step([1.0, -1.0, 0.0])[0])


def test_collision_terminates_with_the_penalty():
    # Heading north from mid waterway at x = 7.0, into the pier between bays 1 and 2.
    sc = dataclasses.replace(make_scenario(0), spawn=(7.0, 0.0, math.pi / 2))
    env = DockingEnv()
    env.reset(options={"scenario": sc})
    rewards, terminated, truncated = [], False, False
    while not (terminated or truncated):
        obs, r, terminated, truncated, info = env.step([1.0, 0.0, 0.0])
        rewards.append(r)
    assert terminated and not truncated and info["outcome"] == "collision"
    assert sc.in_collision(_state_of(obs))
    assert rewards[-1] < -RewardWeights().collision + 1.0  # the penalty, plus a small progress
    assert max(rewards[:-1]) < 1.0
    with pytest.raises(ConfigurationError, match="after the episode ended"):
        env.step([0.0, 0.0, 0.0])


def test_docking_terminates_with_the_bonus():
    sc = make_scenario(0)
    sc = dataclasses.replace(sc, spawn=sc.target)
    env = DockingEnv()
    env.reset(options={"scenario": sc})
    _, reward, terminated, truncated, info = env.step([0.0, 0.0, 0.0])
    assert terminated and not truncated and info["outcome"] == "docked"
    assert reward == pytest.approx(RewardWeights().docked - RewardWeights().time, abs=1e-6)


def test_time_limit_truncates():
    env = DockingEnv(max_time=0.5)
    env.reset(seed=3)
    flags = [env.step([0.0, 0.0, 0.0])[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]


def test_bad_actions_and_order():
    env = DockingEnv()
    with pytest.raises(ConfigurationError, match="before reset"):
        env.step([0.0, 0.0, 0.0])
    env.reset(seed=0)
    with pytest.raises(ConfigurationError, match="finite"):
        env.step([np.nan, 0.0, 0.0])


def test_render_rgb_array():
    env = DockingEnv(render_mode="rgb_array")
    env.reset(seed=2)
    for _ in range(3):
        env.step([1.0, 0.0, 0.0])
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 10  # a picture, not a blank canvas
    env.close()
    assert DockingEnv().render() is None  # no render mode: nothing


# ------------------------------------------------------------------- the same plant as sim
@pytest.mark.parametrize(
    "disturbance, lag",
    [("calm", None), ("gusts", 0.3), ("current", None)],
)
def test_env_episode_agrees_with_run_episode(disturbance, lag):
    seed = 1
    sc = make_scenario(seed)
    plant = PlantConfig(thrust_time_constant=lag, disturbance=Disturbance.named(disturbance, seed))
    ep = run_episode(sc, RrtStarPdExpert(), plant)
    env = DockingEnv(thrust_time_constant=lag)
    out = rollout(
        env,
        ControllerPolicy(RrtStarPdExpert()),
        options={"scenario_seed": seed, "disturbance": disturbance},
    )
    assert out["outcome"] == ep.outcome
    states = np.hstack([ep.eta, ep.nu])
    assert out["obs"].shape == (len(states), 9)
    np.testing.assert_allclose(out["obs"][:, :6], states, rtol=0, atol=1e-9)
    applied = np.array([info["tau_applied"] for info in out["infos"][1:]])
    np.testing.assert_allclose(applied, ep.tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["actions"] * TAU_MAX, ep.tau_cmd, rtol=0, atol=1e-9)


def test_policy_controller_round_trip_matches_the_expert():
    """expert -> policy -> controller is the expert again, in run_episode."""
    sc = make_scenario(2)
    plant = PlantConfig(max_time=20.0)
    direct = run_episode(sc, RrtStarPdExpert(), plant)
    wrapped = run_episode(sc, PolicyController(ControllerPolicy(RrtStarPdExpert())), plant)
    assert wrapped.outcome == direct.outcome
    np.testing.assert_allclose(wrapped.eta, direct.eta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(wrapped.tau_cmd, direct.tau_cmd, rtol=0, atol=1e-9)


def test_policy_controller_passes_the_conformance_checker():
    def wild(obs):  # a policy that returns NaN for odd inputs and too much otherwise
        return 3.0 * np.tanh(obs[6:9] - obs[0:3])

    report = check_controller(lambda: PolicyController(wild, name="wild"))
    assert report.controller == "wild"
    assert np.all(np.array(report.max_abs_force) <= TAU_MAX)
    with pytest.raises(ConfigurationError, match="before reset"):
        PolicyController(wild).act(0.0, np.zeros(6))
    with pytest.raises(ConfigurationError, match="callable"):
        PolicyController("not a policy")


def test_policy_controller_with_feature_maps():
    seen = []

    def policy(obs):
        seen.append(obs)
        return np.zeros(3)

    sc = make_scenario(0)
    ctrl = PolicyController(policy, feature_maps=True)
    ep = run_episode(sc, ctrl, PlantConfig(max_time=0.3))
    assert len(seen) == 3 and seen[0]["maps"].shape == (9, 40, 40)
    env = DockingEnv(feature_maps=True)
    obs, _ = env.reset(options={"scenario": sc})
    np.testing.assert_array_equal(seen[0]["maps"], obs["maps"])
    np.testing.assert_array_equal(seen[0]["state"], obs["state"])
    assert ep.outcome == "timeout"


def test_learned_reward_is_the_models_reward_at_the_vessel_cell():
    from irl.model import load_model

    env = DockingEnv(reward="learned")
    env.reset(options={"scenario_seed": 0})
    action = np.zeros(3)
    history = [env.plant.state[:2].copy()]
    obs, reward, *_ = env.step(action)
    state = _state_of(obs)
    history.append(state[:2].copy())
    pred = load_model(None).predict(env.scenario, state, np.array(history), with_svf=False)
    # The vessel sits at the centre of its own grid: cell (n/2, n/2) holds the centre point.
    n = pred.reward.shape[0]
    expected = pred.reward[n // 2, n // 2] - RewardWeights().time
    assert reward == pytest.approx(expected, rel=1e-5)


class _PlaneReward:
    """A reward model of floor 1's shape: the reward is the world x of each cell (m)."""

    def __init__(self):
        from asv.features import GridSpec, feature_maps

        self.grid, self._features, self.calls = GridSpec(), feature_maps, 0

    def features(self, scenario, state, history):
        self._centre = np.asarray(state[:2], dtype=float)
        return self._features(scenario, state, history, self.grid)

    def reward_maps(self, features):
        self.calls += 1
        xs, _ = self.grid.cell_centres(self._centre)
        return np.broadcast_to(xs[None, None, :], (len(features), self.grid.size, xs.size))


def test_an_injected_reward_model_gives_the_learned_reward_and_nothing_is_loaded(monkeypatch):
    import asv.envs.docking as docking

    def refuse(spec):
        raise AssertionError(f"the env loaded a reward model ({spec!r}) although given one")

    monkeypatch.setattr(docking, "load_reward_model", refuse)
    model = _PlaneReward()
    env = DockingEnv(reward="learned", model=model)
    env.reset(options={"scenario_seed": 0})
    obs, reward, *_ = env.step(np.zeros(3))
    state = _state_of(obs)
    # The centre cell of a grid of even size lies half a cell east of the vessel.
    cell_x = state[0] + 0.5 * model.grid.resolution
    assert model.calls == 1
    assert reward == pytest.approx(cell_x - RewardWeights().time, abs=1e-9)


def test_a_reward_model_is_given_once_and_must_have_what_the_env_uses():
    with pytest.raises(ConfigurationError, match="not both"):
        DockingEnv(reward="learned", model=_PlaneReward(), reward_model="other.pt")
    with pytest.raises(ConfigurationError, match="reward_maps"):
        DockingEnv(reward="learned", model=object())


# --------------------------------------------------------------------------- vector envs
def test_sync_vector_env_runs():
    envs = gym.vector.SyncVectorEnv([lambda: DockingEnv(max_time=1.0) for _ in range(2)])
    obs, infos = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 9)
    for _ in range(12):  # past the time limit: autoreset
        obs, rewards, terminated, truncated, infos = envs.step(np.zeros((2, 3), np.float32))
    assert obs.shape == (2, 9) and rewards.shape == (2,)
    envs.close()


@pytest.mark.slow
def test_async_vector_env_runs_like_sync():
    fns = [lambda: DockingEnv(max_time=1.0) for _ in range(2)]
    results = []
    for cls in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        envs = cls(fns)
        obs, _ = envs.reset(seed=[3, 4])
        trace = [obs]
        for k in range(5):
            action = np.full((2, 3), 0.2 * k, dtype=np.float32)
            obs, rewards, *_ = envs.step(action)
            trace.append(np.hstack([obs, rewards[:, None]]))
        envs.close()
        results.append(trace)
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------ what the env refuses
MARINA = Path(__file__).resolve().parents[1] / "examples" / "harbours" / "marina.toml"


@pytest.mark.parametrize("field", ["harbour", "harbour_spec"])
def test_a_harbour_file_path_is_read_as_the_users_harbour(field):
    from asv.harbour_file import load_harbour

    spec = load_harbour(MARINA)
    for given in (str(MARINA), MARINA):
        env = DockingEnv(max_time=2.0, **{field: given})
        assert env.config.harbour_spec == spec and env.config.harbour == HarbourConfig()
        env.reset(seed=0)
        assert env.scenario.family == spec.name
    with pytest.raises(ConfigurationError, match="give one of them"):
        DockingEnv(harbour=str(MARINA), harbour_spec=str(MARINA))
    with pytest.raises(ConfigurationError, match="no such file"):
        DockingEnv(**{field: "file.toml"})


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"harbour": 3}, "harbour must be an asv.harbour.HarbourConfig or the path"),
        ({"max_time": 1e308}, "max_time must be"),
        ({"max_time": 3600.5}, "max_time must be"),
        ({"max_time": float("nan")}, "max_time must be"),
        ({"max_time": "10"}, "max_time must be"),
        ({"dt": 1e-300}, "dt must be"),
        ({"dt": True}, "dt must be"),
        ({"family": ["paper"]}, "unknown harbour family"),
    ],
)
def test_bad_options_are_one_clear_configuration_error(overrides, match):
    with pytest.raises(ConfigurationError, match=match) as info:
        DockingEnv(**overrides)
    assert "\n" not in str(info.value)


def test_the_longest_allowed_episode_is_accepted():
    from asv.cli import MAX_EPISODE_TIME_S

    env = DockingEnv(max_time=MAX_EPISODE_TIME_S)
    env.reset(seed=0)
    assert env.plant.n_steps == round(MAX_EPISODE_TIME_S / env.config.dt)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"scenario": "x"}, "'scenario' must be an asv.harbour.Scenario"),
        ({"scenario": 3}, "'scenario' must be an asv.harbour.Scenario"),
        ({"scenario_seed": "7"}, "'scenario_seed' must be an integer"),
        ({"scenario_seed": 1.5}, "'scenario_seed' must be an integer"),
        ({"scenario_seed": True}, "'scenario_seed' must be an integer"),
        ({"scenario_seed": -1}, "'scenario_seed' must be from 0"),
        ({"scenario_seed": 2**40}, "'scenario_seed' must be from 0"),
        ({"disturbance": 1}, "'disturbance' must be a preset name"),
        ({"disturbance": "storm"}, "unknown disturbance"),
    ],
)
def test_bad_reset_options_say_what_is_accepted(options, match):
    env = DockingEnv(max_time=2.0)
    with pytest.raises(ConfigurationError, match=match):
        env.reset(seed=0, options=options)
    # A scenario and a seed of the right types are accepted.
    env.reset(options={"scenario": make_scenario(4), "scenario_seed": np.int64(4)})
    assert env.scenario.seed == 4


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.array([0.5 + 0.5j, 0.0, 0.0]), "real numbers"),
        (np.array([0.5 + 0j, 0.0, 0.0]), "real numbers"),  # even with no imaginary part
        (["a", "b", "c"], "real numbers"),
        (np.array([0.1, 0.2, 0.3], dtype=object), "real numbers"),
        ([0.1, 0.2], "3 numbers"),
        ([[0.1, 0.2, 0.3]] * 2, "3 numbers"),
        ([np.nan, 0.0, 0.0], "finite"),
        ([0.0, np.inf, 0.0], "finite"),
    ],
)
def test_non_real_or_non_finite_actions_are_refused_not_truncated(action, match):
    env = DockingEnv(max_time=2.0)
    env.reset(seed=0)
    before = env.plant.state.copy()
    with pytest.raises(ConfigurationError, match=match):
        env.step(action)
    np.testing.assert_array_equal(env.plant.state, before)  # nothing was applied
    # Real actions of any real dtype (ints, float32, a nested list) are fine.
    for ok in ([1, 0, 0], np.array([0.5, 0, 0], np.float32), [[0.1], [0.2], [0.3]]):
        env.step(ok)


# ------------------------------------------------------------------------------- traffic
@UNBOUNDED
def test_gymnasium_check_env_passes_with_traffic():
    check_env(gym.make(ENV_ID, max_time=3.0, traffic=2).unwrapped)


def test_traffic_is_observed_nearest_first_in_the_vessels_body_frame():
    from asv.harbour import make_scenario
    from asv.traffic import TrafficVessel

    env = DockingEnv(traffic=1)
    base = make_scenario(4)
    x, y, psi = base.spawn
    # One vessel 3 m ahead of the bow, coming towards it at 0.2 m/s.
    ahead = (x + 3 * math.cos(psi), y + 3 * math.sin(psi))
    towards = (ahead[0] - 20 * math.cos(psi), ahead[1] - 20 * math.sin(psi))
    vessel = TrafficVessel("transit", (ahead, towards), 0.2, vanish=False)
    scenario = dataclasses.replace(base, traffic=(vessel,))
    obs, _ = env.reset(options={"scenario": scenario})
    assert obs["traffic"].shape == (1, 7)
    np.testing.assert_allclose(obs["traffic"][0, :5], [1.0, 3.0, 0.0, -1.0, 0.0], atol=1e-9)
    obs, *_ = env.step(np.zeros(3))
    np.testing.assert_allclose(obs["traffic"][0, 5:], [-0.2, 0.0], atol=1e-9)
    assert env.observation_space.contains(obs)
    with pytest.raises(ConfigurationError, match="traffic"):
        DockingEnv(traffic=4)


def test_running_into_traffic_ends_the_episode_as_a_collision():
    from asv.harbour import make_scenario
    from asv.traffic import TrafficVessel

    env = DockingEnv(traffic=1)
    base = make_scenario(4)
    x, y, psi = base.spawn
    ahead = (x + 1.5 * math.cos(psi), y + 1.5 * math.sin(psi))
    back = (x - 5 * math.cos(psi), y - 5 * math.sin(psi))
    vessel = TrafficVessel("transit", (ahead, back), 0.4, yields=False)
    env.reset(options={"scenario": dataclasses.replace(base, traffic=(vessel,))})
    for _ in range(100):
        _, reward, terminated, _, info = env.step(np.zeros(3))
        if terminated:
            break
    assert info["outcome"] == "traffic_collision"
    assert reward < -50  # the collision penalty
