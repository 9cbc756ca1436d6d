"""Demonstrations as transitions (asv.dataset.to_transitions): the layout is the env's, checked
by replaying each demonstration's actions in the env itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from asv.dataset import GenerationConfig, generate, load, to_transitions
from asv.envs import DockingEnv
from asv.errors import ConfigurationError, DatasetError
from asv.vessel import CYBERSHIP_II

TAU_MAX = np.array(CYBERSHIP_II.tau_max)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    generate(out, GenerationConfig(n_train=2, n_test=1, seed=5), progress=False)
    return load(out, "train") + load(out, "test")


@pytest.mark.slow
def test_shapes_and_bookkeeping(demos):
    tr = to_transitions(demos)
    lengths = [len(d.tau) for d in demos]
    n = sum(lengths)
    assert len(tr) == n
    assert tr.obs.shape == tr.next_obs.shape == (n, 9) and tr.obs.dtype == np.float64
    assert tr.acts.shape == (n, 3) and np.all(np.abs(tr.acts) <= 1.0)
    assert tr.rewards.shape == tr.dones.shape == tr.infos.shape == (n,)
    ends = np.cumsum(lengths) - 1
    assert np.flatnonzero(tr.dones).tolist() == ends.tolist()
    assert all(d.outcome == "docked" for d in demos)
    np.testing.assert_array_equal(tr.terminations, tr.dones)
    assert not tr.truncations.any()
    np.testing.assert_array_equal(tr.episode_ids, np.repeat(np.arange(len(demos)), lengths))
    # Within a demonstration, next_obs is the following obs.
    inside = ~tr.dones[:-1]
    np.testing.assert_array_equal(tr.next_obs[:-1][inside], tr.obs[1:][inside])
    # The first transition starts at the spawn, at rest, with the target appended.
    sc = demos[0].scenario
    np.testing.assert_allclose(tr.obs[0], [*sc.spawn, 0, 0, 0, *sc.target])
    np.testing.assert_allclose(tr.acts[: lengths[0]], demos[0].tau / TAU_MAX)
    assert tr.infos[ends[0]] == {"t": (lengths[0] - 1) * 0.1, "episode": 0, "outcome": "docked"}
    assert tr.rewards[ends[0]] > 50  # the docking bonus on the last step
    fields = tr.imitation_fields()
    assert list(fields) == ["obs", "acts", "infos", "next_obs", "dones"]
    assert fields["dones"].dtype == bool


@pytest.mark.slow
def test_replaying_the_actions_in_the_env_gives_the_same_transitions(demos):
    tr = to_transitions(demos)
    env = DockingEnv()
    for i, demo in enumerate(demos):
        rows = np.flatnonzero(tr.episode_ids == i)
        obs, _ = env.reset(options={"scenario": demo.scenario})
        np.testing.assert_allclose(obs, tr.obs[rows[0]], rtol=0, atol=1e-12)
        for k in rows:
            obs, reward, terminated, truncated, info = env.step(tr.acts[k])
            np.testing.assert_allclose(obs, tr.next_obs[k], rtol=0, atol=1e-9)
            assert reward == pytest.approx(tr.rewards[k], abs=1e-9)
            assert terminated == tr.terminations[k] and truncated == tr.truncations[k]
        assert info["outcome"] == demo.outcome


@pytest.mark.slow
def test_feature_maps_match_the_env(demos):
    short = dataclasses.replace(demos[0], eta=demos[0].eta[:8], nu=demos[0].nu[:8])
    short = dataclasses.replace(
        short, tau=demos[0].tau[:7], tau_cmd=demos[0].tau_cmd[:7], t=demos[0].t[:8]
    )
    tr = to_transitions([short], feature_maps=True)
    assert tr.obs["maps"].shape == (7, 9, 40, 40) and tr.next_obs["state"].shape == (7, 6)
    env = DockingEnv(feature_maps=True)
    obs, _ = env.reset(options={"scenario": short.scenario})
    for k in range(7):
        np.testing.assert_array_equal(obs["maps"], tr.obs["maps"][k])
        obs, *_ = env.step(tr.acts[k])
        np.testing.assert_allclose(obs["state"], tr.next_obs["state"][k], atol=1e-9)
        np.testing.assert_array_equal(obs["maps"], tr.next_obs["maps"][k])


@pytest.mark.slow
def test_inconsistent_or_empty_demonstrations_raise(demos):
    bad = dataclasses.replace(demos[0], tau=demos[0].tau[:-1])
    with pytest.raises(DatasetError, match="demonstration 0: tau_cmd"):
        to_transitions([bad])
    bad = dataclasses.replace(bad, tau_cmd=demos[0].tau_cmd[:-1])
    with pytest.raises(DatasetError, match="demonstration 0"):
        to_transitions([bad])
    empty = dataclasses.replace(
        demos[0], eta=demos[0].eta[:1], nu=demos[0].nu[:1], tau=np.zeros((0, 3)), tau_cmd=None
    )
    with pytest.raises(DatasetError, match="no transitions"):
        to_transitions([empty])


@pytest.mark.slow
def test_actions_are_the_commanded_force_not_the_injected_noise(demos):
    """With DART-style noise the applied force holds what the plant added; the label must stay
    the expert's own command, or imitation would learn the noise."""
    demo = demos[0]
    noise = np.tile([0.3, -0.2, 0.1], (len(demo.tau), 1))
    noisy = dataclasses.replace(demo, tau=np.asarray(demo.tau) + noise)
    commanded = to_transitions([noisy])
    np.testing.assert_allclose(commanded.acts, np.clip(demo.tau_cmd / TAU_MAX, -1, 1))
    applied = to_transitions([noisy], action="applied")
    np.testing.assert_allclose(applied.acts, np.clip(noisy.tau / TAU_MAX, -1, 1))
    assert not np.allclose(commanded.acts, applied.acts)
    with pytest.raises(ConfigurationError, match="action"):
        to_transitions([noisy], action="executed")
