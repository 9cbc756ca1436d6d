"""``asvdock export --format minari``: the round trip through Minari gives back the arrays of
``to_transitions``, the recovered env resets to the episode's scenario and steps like the
recording, the dataset lands under the chosen root only, and bad input is one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

minari = pytest.importorskip("minari")

from asv import export  # noqa: E402
from asv.cli import main  # noqa: E402
from asv.dataset import GenerationConfig, generate, load, load_manifest  # noqa: E402
from asv.envs import DockingEnv  # noqa: E402
from asv.errors import DatasetError  # noqa: E402
from asv.planner import PlannerConfig  # noqa: E402
from asv.transitions import to_transitions  # noqa: E402

PLANNER = PlannerConfig(iterations=300)


@pytest.fixture(scope="module")
def paper(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "paper"
    generate(out, GenerationConfig(n_train=3, n_test=1, seed=4, planner=PLANNER), progress=False)
    return out


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "mixed"
    config = GenerationConfig(n_train=2, n_test=0, seed=4, family="mixed", planner=PLANNER)
    generate(out, config, progress=False)
    return out


@pytest.fixture
def root(tmp_path, monkeypatch) -> Path:
    """Minari's datasets root for the test (never the user's ~/.minari)."""
    path = tmp_path / "minari"
    monkeypatch.setenv(export.ROOT_VARIABLE, str(path))
    return path


def _episodes(name: str) -> list:
    return list(minari.load_dataset(name).iterate_episodes())


def test_the_round_trip_gives_back_the_transitions(paper, root, tmp_path):
    summary = tmp_path / "s.json"
    argv = ["export", "--format", "minari", "--data", str(paper), "--out", "asv-docking/tiny-v0"]
    assert main([*argv, "--json", str(summary)]) == 0
    demos = load(paper, "train")
    t = to_transitions(demos)
    dataset = minari.load_dataset("asv-docking/tiny-v0")
    assert (dataset.total_episodes, dataset.total_steps) == (3, len(t))
    episodes = list(dataset.iterate_episodes())
    obs = np.concatenate([e.observations[:-1] for e in episodes])
    next_obs = np.concatenate([e.observations[1:] for e in episodes])
    np.testing.assert_array_equal(obs, t.obs)
    np.testing.assert_array_equal(next_obs, t.next_obs)
    np.testing.assert_array_equal(
        np.concatenate([e.actions for e in episodes]), t.acts.astype(np.float32)
    )
    np.testing.assert_array_equal(np.concatenate([e.rewards for e in episodes]), t.rewards)
    np.testing.assert_array_equal(
        np.concatenate([e.terminations for e in episodes]), t.terminations
    )
    np.testing.assert_array_equal(np.concatenate([e.truncations for e in episodes]), t.truncations)
    for episode, demo in zip(episodes, demos, strict=True):
        n = len(demo.tau)
        assert episode.observations.shape == (n + 1, 9) and episode.actions.shape == (n, 3)
        np.testing.assert_array_equal(episode.infos["t"], demo.t)
        np.testing.assert_array_equal(episode.infos["tau_applied"][1:], demo.tau)
        assert episode.infos["outcome"][-1].decode() == demo.outcome == "docked"
        assert episode.terminations[-1] and not episode.terminations[:-1].any()
    written = json.loads(summary.read_text())
    assert written["env_kwargs"] == {"family": "paper", "dt": 0.1, "max_time": 150.0}
    assert written["replayable_episodes"] == 3
    assert (root / "asv-docking" / "tiny-v0" / "data" / "metadata.json").is_file()
    assert sorted(p.name for p in root.iterdir()) == ["asv-docking"]  # no temporaries left


def test_the_recovered_env_resets_to_the_episode_and_steps_like_it(paper, root):
    export.export_minari(paper, "replay-v0")
    dataset = minari.load_dataset("replay-v0")
    env = dataset.recover_environment()
    assert isinstance(env.unwrapped, DockingEnv)
    assert env.unwrapped.config.family == "paper" and env.unwrapped.config.time_limit == 150.0
    (meta,) = dataset.storage.get_episode_metadata([1])
    episode = next(iter(dataset.iterate_episodes([1])))
    obs, _ = env.reset(options=meta["options"])
    assert meta["options"]["scenario_seed"] == load(paper, "train")[1].scenario.seed
    np.testing.assert_array_equal(obs, episode.observations[0])
    for k in range(20):  # the recorded actions drive the env along the recorded states
        obs, reward, *_ = env.step(episode.actions[k])
        np.testing.assert_allclose(obs, episode.observations[k + 1], atol=1e-6)
        assert reward == pytest.approx(episode.rewards[k], abs=1e-5)


def test_a_mixed_dataset_gets_the_varied_env_and_replays_its_varied_half(mixed, root):
    result = export.export_minari(mixed, "mixed-v0")
    assert result.env_kwargs["family"] == "varied" and result.replayable_episodes == 1
    dataset = minari.load_dataset("mixed-v0")
    env = dataset.recover_environment()
    space = env.observation_space
    for episode in dataset.iterate_episodes():
        assert all(space.contains(o) for o in episode.observations[::50])
    metas = list(dataset.storage.get_episode_metadata([0, 1]))
    assert "options" not in metas[0]  # demonstration 0 is a paper harbour's: not this env's
    obs, _ = env.reset(options=metas[1]["options"])
    np.testing.assert_array_equal(obs, next(iter(dataset.iterate_episodes([1]))).observations[0])


def test_root_chooses_where_it_is_written(paper, root, tmp_path):
    mine = tmp_path / "mine"
    argv = ["export", "--format", "minari", "--data", str(paper), "--out", "rooted-v2"]
    assert main([*argv, "--root", str(mine), "--split", "test"]) == 0
    assert not root.exists() or not any(root.iterdir())
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(export.ROOT_VARIABLE, str(mine))
        assert minari.load_dataset("rooted-v2").total_episodes == 1


@pytest.mark.parametrize(
    "name, message",
    [
        ("no-version", "not a Minari dataset id"),
        ("../escape-v0", "not a Minari dataset id"),
        ("/abs/path-v0", "not a Minari dataset id"),
        ("a/" * 5 + "deep-v0", "not a Minari dataset id"),
        ("taken-v0", "already exists"),
    ],
)
def test_a_bad_or_taken_name_is_one_line_and_writes_nothing(paper, root, capsys, name, message):
    (root / "taken-v0").mkdir(parents=True)
    before = sorted(p.name for p in root.iterdir())
    argv = ["export", "--format", "minari", "--data", str(paper), "--out", name]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("asvdock: error: ") and message in err[0], err
    assert sorted(p.name for p in root.iterdir()) == before


def test_a_root_that_is_a_file_is_one_line(paper, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    argv = ["export", "--format", "minari", "--data", str(paper), "--out", "x-v0"]
    assert main([*argv, "--root", str(tmp_path / "file")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0], err


def test_a_damaged_dataset_is_one_line(paper, root, tmp_path, capsys):
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("manifest.json", "test.npz"):
        (broken / name).write_bytes((paper / name).read_bytes())
    (broken / "train.npz").write_bytes((paper / "train.npz").read_bytes()[:5000])
    argv = ["export", "--format", "minari", "--data", str(broken), "--out", "broken-v0"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupt or truncated" in err[0], err
    assert not (root / "broken-v0").exists()


def test_a_failed_write_leaves_no_dataset_and_no_temporaries(paper, root, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", fail)
    with pytest.raises(OSError):
        export.export_minari(paper, "full-v0")
    assert not (root / "full-v0").exists() and list(root.iterdir()) == []


def test_what_the_env_spec_cannot_name_is_refused(paper):
    manifest = load_manifest(paper)
    assert export.env_kwargs(manifest) == {"family": "paper", "dt": 0.1, "max_time": 150.0}
    with pytest.raises(DatasetError, match="user's harbour file"):
        export.env_kwargs(manifest | {"harbour_file": {"name": "marina"}})
    layout = dict(manifest["harbour"], waterway_width=9.0)
    with pytest.raises(DatasetError, match="not the default one"):
        export.env_kwargs(manifest | {"harbour": layout})
    with pytest.raises(DatasetError, match="not a number"):
        export.env_kwargs(manifest | {"plant": {"dt": "fast"}})
