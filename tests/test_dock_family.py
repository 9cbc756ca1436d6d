"""Harbour families in ``asv-docking/Dock-v0`` and ``asvdock dock``: the scenario of a family
(or a user's harbour), the vessel's moving start and the family's time limit.

The references are the families' own draws (:func:`asv.families.family_scenario`,
:func:`asv.families.draw_harbour`) and the benchmark's episode of the same item
(:func:`benchmarks.docking.run_job`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from asv import controllers
from asv.cli import main
from asv.envs import DockingEnv
from asv.errors import ConfigurationError
from asv.families import CLUTTER_KINDS, draw_harbour, family_scenario
from asv.harbour import HarbourConfig
from asv.harbour_file import load_harbour

MARINA = Path(__file__).resolve().parents[1] / "examples" / "harbours" / "marina.toml"


# ------------------------------------------------------------------------------ the env
def test_scenario_seed_gives_the_family_scenario_and_the_vessel_starts_moving():
    env = DockingEnv(family="varied", max_time=1.0)
    for k in (3, 11):
        obs, info = env.reset(options={"scenario_seed": k})
        reference = family_scenario("varied", k)
        assert env.scenario == reference and info["scenario_seed"] == k
        nu0 = np.array(reference.spawn_velocity)
        assert np.linalg.norm(nu0[:2]) >= 0.05  # the varied family's least spawn speed
        np.testing.assert_array_equal(env.plant.state, [*reference.spawn, *nu0])
        np.testing.assert_array_equal(obs[3:6], nu0)
        np.testing.assert_array_equal(obs[6:], reference.target)
        assert env.observation_space.contains(obs)


def test_reset_with_a_seed_reproduces_the_varied_scenario():
    env = DockingEnv(family="varied", max_time=1.0)
    first_obs, first = env.reset(seed=7)
    scenario = env.scenario
    env.reset(seed=8)
    assert env.scenario != scenario  # a new harbour per seed
    obs, info = env.reset(seed=7)
    assert env.scenario == scenario and info["scenario_seed"] == first["scenario_seed"]
    assert scenario == family_scenario("varied", first["scenario_seed"])
    np.testing.assert_array_equal(obs, first_obs)


def test_varied_harbours_step_inside_the_observation_space():
    """Different bay counts, clutter, targets far beyond the paper harbour's bounds: every
    observation lies in the space, and so does the largest harbour the family can draw."""
    env = DockingEnv(family="varied", max_time=0.5)
    env.action_space.seed(0)
    n_bays, kinds = set(), set()
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        sc = env.scenario
        n_bays.add(sc.config.n_bays)
        kinds |= {o.kind for o in sc.obstacles} & set(CLUTTER_KINDS)
        x0, y0, x1, y1 = env.config.bounds
        bx0, by0, bx1, by1 = sc.config.bounds
        assert x0 <= bx0 and y0 <= by0 and bx1 <= x1 and by1 <= y1
        assert env.observation_space.contains(obs)
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
    assert len(n_bays) >= 2 and kinds  # the draws did differ from the paper harbour


def test_varied_feature_maps_are_the_reward_models_maps_of_that_harbour():
    from irl.model import load_model

    env = DockingEnv(family="varied", feature_maps=True, max_time=0.5)
    obs, _ = env.reset(options={"scenario_seed": 5})
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(np.zeros(3))
    assert env.observation_space.contains(obs)
    model = load_model(None)
    history = np.array([env.scenario.spawn[:2], env.plant.state[:2]])
    expected = model.features(env.scenario, env.plant.state, history)
    np.testing.assert_array_equal(obs["maps"], expected)


def test_time_limit_follows_the_family_unless_set():
    assert DockingEnv().config.time_limit == 150.0
    env = DockingEnv(family="varied")
    env.reset(options={"scenario_seed": 2})
    assert env.config.time_limit == 300.0 and env.plant.n_steps == 3000
    assert DockingEnv(family="varied", max_time=5.0).config.time_limit == 5.0
    spec = load_harbour(MARINA)
    assert DockingEnv(harbour_spec=spec).config.time_limit == 300.0


def test_a_users_harbour_draws_its_scenarios():
    spec = load_harbour(MARINA)
    env = DockingEnv(harbour_spec=spec, max_time=1.0)
    obs, _ = env.reset(options={"scenario_seed": 4})
    reference = draw_harbour(spec, 4).scenario
    assert env.scenario == reference and env.scenario.family == "marina"
    np.testing.assert_array_equal(env.plant.state[3:], reference.spawn_velocity)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"family": "nope"}, "unknown harbour family"),
        # A string is a harbour file's path (loaded as a TOML harbour); anything else is no spec.
        ({"family": "varied", "harbour_spec": "missing-marina.toml"}, "no such file"),
        ({"family": "varied", "harbour_spec": 42}, "HarbourSpec"),
        ({"family": "varied", "harbour": HarbourConfig(n_bays_per_side=5)}, "draws its own"),
    ],
)
def test_bad_family_options_are_refused(options, message):
    with pytest.raises(ConfigurationError, match=message):
        DockingEnv(**options)


def test_a_family_beside_a_users_harbour_is_refused():
    with pytest.raises(ConfigurationError, match="give one of them"):
        DockingEnv(family="varied", harbour_spec=load_harbour(MARINA))


# ---------------------------------------------------------------------------- asvdock dock
class _FirstState:
    """Zero force; keeps the first measured state (calm water, no noise: the true one)."""

    name = "test-first-state"
    seen: list[np.ndarray] = []

    def reset(self, scenario) -> None:
        pass

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        _FirstState.seen.append(np.array(state, dtype=float))
        return np.zeros(3)


class _Stops(_FirstState):
    """Raises at the first step: the episode ends at once (outcome controller_error)."""

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        raise RuntimeError("stop")


@pytest.fixture()
def test_controllers(monkeypatch):
    controllers.names()  # load the providers first, so ours are added, not replaced
    monkeypatch.setitem(controllers._REGISTRY, "test-first-state", lambda **_: _FirstState())
    monkeypatch.setitem(controllers._REGISTRY, "test-stops", lambda **_: _Stops())
    _FirstState.seen = []


def _dock(tmp_path, *argv) -> dict:
    out = tmp_path / "s.json"
    assert main(["dock", *argv, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_dock_varied_seed_starts_at_the_spawn_velocity(tmp_path, test_controllers):
    argv = ["--family", "varied", "--seed", "6", "--controller", "test-first-state"]
    data = _dock(tmp_path, *argv, "--max-time", "0.3", "--out", str(tmp_path))
    reference = family_scenario("varied", 6)
    assert data["family"] == "varied" and data["seed"] == 6 and data["steps"] == 3
    assert data["goal_bay"] == reference.goal_bay and data["max_time_s"] == 0.3
    start = [*reference.spawn, *reference.spawn_velocity]
    np.testing.assert_array_equal(_FirstState.seen[0], start)
    assert (tmp_path / "dock_test-first-state_varied_6.png").is_file()


def test_dock_max_time_defaults_to_the_familys(tmp_path, test_controllers):
    varied = _dock(tmp_path, "--family", "varied", "--seed", "1", "--controller", "test-stops")
    paper = _dock(tmp_path, "--seed", "1", "--controller", "test-stops")
    marina = _dock(tmp_path, "--harbour", str(MARINA), "--seed", "1", "--controller", "test-stops")
    assert (varied["max_time_s"], paper["max_time_s"], marina["max_time_s"]) == (300, 150, 300)
    assert (varied["family"], paper["family"], marina["family"]) == ("varied", "paper", "marina")
    assert marina["goal_bay"] == draw_harbour(load_harbour(MARINA), 1).scenario.goal_bay


def test_dock_varied_index_repeats_the_benchmarks_episode(tmp_path):
    """`dock --family varied --index I --controller expert` and the benchmark's varied row for
    item I: the same scenario seed and metrics (the expert is deterministic)."""
    from benchmarks.docking import BenchConfig, EpisodeJob, run_job

    config = BenchConfig(scenarios=2, oracle=False, max_time=4.0, family="varied")
    row = run_job(EpisodeJob(config, 1, "expert"))
    argv = ["--family", "varied", "--index", "1", "--controller", "expert", "--max-time", "4"]
    data = _dock(tmp_path, *argv)
    assert data["family"] == "varied" and data["seed"] == row.scenario_seed
    assert data["steps"] == row.n_steps
    for key in ("energy", "min_clearance_m", "final_pos_err_m", "final_heading_err_deg"):
        assert data[key] == pytest.approx(getattr(row, key), rel=1e-12, abs=1e-12), key
