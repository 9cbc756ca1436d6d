"""The benchmark runner when things go wrong: Ctrl-C, a worker process that dies, results files
that are not ours, stale results moved aside twice, more workers than episodes; and the
disturbance realisation, which must not depend on the worker process.

The controllers below are registered when this module is imported, in the workers too
(``providers=(__name__,)``). Which scenario they misbehave on is read from the environment,
which spawned workers inherit.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import signal

import numpy as np
import pytest

import asv.parallel
from asv.controllers import register
from asv.errors import ConfigurationError
from asv.vessel import wrap_angle
from benchmarks.docking import BenchConfig, comparable, run_episodes
from benchmarks.records import EXPERT
from benchmarks.store import EpisodeStore

INTERRUPTS = "test-bench-interrupts"
KILLS = "test-bench-kills-its-process"
KILLS_ONCE = "test-bench-kills-its-process-once"
INTERRUPT_SEED = "ASV_TEST_INTERRUPT_SEED"
KILL_SEED = "ASV_TEST_KILL_SEED"
KILL_ONCE = "ASV_TEST_KILL_ONCE_DIR"  # with KILL_SEED: die only while no marker file is there


class Approach:
    """Saturated PD law straight at the docking pose; ``misbehave()`` from t = 0.5 s on the
    scenario whose seed the environment variable ``trigger`` names."""

    trigger = ""

    def reset(self, scenario) -> None:
        self.target = np.array(scenario.target, dtype=float)
        self.armed = os.environ.get(self.trigger) == str(scenario.seed)

    def act(self, t, state):
        if self.armed and t >= 0.5:
            self.misbehave()
        c, s = math.cos(state[2]), math.sin(state[2])
        dx, dy = self.target[:2] - state[:2]
        err = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(self.target[2] - state[2])])
        return 3.0 * err - 15.0 * state[3:]


class Interrupts(Approach):
    trigger = INTERRUPT_SEED

    def misbehave(self):
        raise KeyboardInterrupt  # what the NMPC raises when Ctrl-C arrives during a solve


class Kills(Approach):
    trigger = KILL_SEED

    def misbehave(self):
        os.kill(os.getpid(), signal.SIGKILL)  # a segfault in native code looks the same


class KillsOnce(Kills):
    """Kills its process on the first attempt only (a marker file in KILL_ONCE remembers)."""

    def reset(self, scenario) -> None:
        super().reset(scenario)
        once = os.environ.get(KILL_ONCE)
        if self.armed and once:
            marker = os.path.join(once, f"killed-{scenario.seed}")
            self.armed = not os.path.exists(marker)
            open(marker, "w").close()


register(INTERRUPTS)(lambda **options: Interrupts())
register(KILLS)(lambda **options: Kills())
register(KILLS_ONCE)(lambda **options: KillsOnce())


def _config(controller: str, scenarios: int = 3, **changes) -> BenchConfig:
    config = BenchConfig(scenarios=scenarios, controllers=(controller,), oracle=False)
    return dataclasses.replace(config, max_time=8.0, providers=(__name__,), **changes)


def _seed(config: BenchConfig, index: int) -> str:
    from benchmarks.docking import scenario_of

    return str(scenario_of(config, index).seed)


def _keys(path) -> list[tuple[int, str]]:
    import json

    rows = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    return [(r["scenario"], r["controller"]) for r in rows]


# Two workers in make test-acceptance (CI runs it): with the next two, make test's longest
# tests (15 s each); make test keeps one worker's case.
@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.acceptance)])
def test_ctrl_c_stops_the_run_and_a_resume_redoes_the_interrupted_episode(
    workers, tmp_path, monkeypatch
):
    config = _config(INTERRUPTS)
    monkeypatch.setenv(INTERRUPT_SEED, _seed(config, 1))
    with pytest.raises(KeyboardInterrupt):
        run_episodes(config, tmp_path, workers=workers, progress=False)
    assert not mp.active_children()  # the pool is gone
    path = tmp_path / "episodes.jsonl"
    saved = path.read_bytes()
    keys = _keys(path)
    assert sorted(k for k in keys if k[1] == EXPERT) == [(0, EXPERT), (1, EXPERT), (2, EXPERT)]
    assert (1, INTERRUPTS) not in keys
    if workers == 1:  # in order: nothing after the interrupted episode ran
        assert keys[-1] == (0, INTERRUPTS)

    monkeypatch.delenv(INTERRUPT_SEED)
    result = run_episodes(config, tmp_path, workers=workers, progress=False)
    assert result.ran == 6 - len(keys) and result.resumed == len(keys)
    assert path.read_bytes().startswith(saved)  # no saved row altered
    row = {r.key: r for r in result.records}[(1, INTERRUPTS)]
    assert row.outcome == "timeout" and row.n_steps == 80  # a whole episode, not a torn one


@pytest.mark.acceptance
def test_a_worker_that_dies_costs_one_error_row_and_the_run_goes_on(tmp_path, monkeypatch):
    config = dataclasses.replace(_config(KILLS, scenarios=2), controllers=(KILLS, KILLS_ONCE))
    monkeypatch.setenv(KILL_SEED, _seed(config, 1))
    (tmp_path / "markers").mkdir()
    monkeypatch.setenv(KILL_ONCE, str(tmp_path / "markers"))
    result = run_episodes(config, tmp_path / "out", workers=2, progress=False)
    rows = {r.key: r for r in result.records}
    dead = rows[(1, KILLS)]  # died on the first attempt and on the retry
    assert dead.outcome == "runner_error" and dead.status == "error"
    assert dead.message == "worker process died (signal SIGKILL)"
    retried = rows[(1, KILLS_ONCE)]  # died once: the retry ran the whole episode
    assert (tmp_path / "markers" / f"killed-{_seed(config, 1)}").exists()
    assert retried.outcome == "timeout" and retried.n_steps == 80
    assert rows[(0, KILLS)].outcome == "timeout" and rows[(0, KILLS)].n_steps == 80
    assert rows[(1, EXPERT)].n_steps == 80
    assert result.ran == 6 and len(_keys(tmp_path / "out" / "episodes.jsonl")) == 6
    assert not mp.active_children()


@pytest.mark.acceptance  # both in make test-acceptance (CI runs it): make test's longest file
@pytest.mark.parametrize("disturbance", ["gusts", "current"])
def test_disturbed_rows_match_an_independent_run_for_one_and_two_workers(tmp_path, disturbance):
    """The disturbance is a function of the scenario alone: the expert's rows agree with
    run_episode on a plant built here, for 1 and for 2 worker processes."""
    from asv.dataset import scenario_seed
    from asv.expert import RrtStarPdExpert
    from asv.harbour import make_scenario
    from asv.sim import Disturbance, PlantConfig, run_episode

    config = BenchConfig(scenarios=2, controllers=(), oracle=False, disturbance=disturbance)
    config = dataclasses.replace(config, max_time=15.0)
    one = run_episodes(config, tmp_path / "one", workers=1, progress=False).records
    two = run_episodes(config, tmp_path / "two", workers=2, progress=False).records
    for i, (a, b) in enumerate(zip(one, two, strict=True)):
        assert comparable(a) == comparable(b)
        scenario = make_scenario(scenario_seed(0, "test", i))
        finals = {}
        for name in (disturbance, "calm"):
            dist = Disturbance.named(name, seed=scenario.seed)
            plant = PlantConfig(dt=0.1, max_time=15.0, disturbance=dist)
            finals[name] = run_episode(scenario, RrtStarPdExpert(), plant).eta[-1]
        np.testing.assert_allclose(a.trace[-1, 1:], finals[disturbance], rtol=0, atol=1e-12)
        # The test can fail: the disturbance moves the vessel measurably.
        assert np.abs(finals[disturbance] - finals["calm"]).max() > 1e-4


def test_a_file_that_is_not_ours_is_refused_untouched(tmp_path):
    path = tmp_path / "episodes.jsonl"
    for junk in (b"\x00\x01 junk without a newline", b"junk\nmore junk without a newline"):
        path.write_bytes(junk)
        for fresh in (False, True):
            with pytest.raises(ConfigurationError, match="not a benchmark results file"):
                EpisodeStore(path, {}, "code", fresh=fresh)
            assert path.read_bytes() == junk


def _row(scenario: int):
    from benchmarks.records import error_record

    return error_record(scenario, "c", "test row")


def test_stale_results_moved_aside_twice_keep_both_copies(tmp_path):
    path = tmp_path / "episodes.jsonl"
    EpisodeStore(path, {}, "old").append(_row(0))
    first = EpisodeStore(path, {}, "new")
    assert first.moved_stale_to == tmp_path / "episodes.old.jsonl"
    EpisodeStore(path, {}, "old", fresh=True).append(_row(1))
    second = EpisodeStore(path, {}, "new")
    assert second.moved_stale_to == tmp_path / "episodes.old.2.jsonl"
    assert _keys(first.moved_stale_to) == [(0, "c")]
    assert _keys(second.moved_stale_to) == [(1, "c")]


def test_no_more_worker_processes_than_episodes(tmp_path, monkeypatch):
    started = []

    class Counted(asv.parallel._Worker):
        def __init__(self, *args, **kwargs):
            started.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(asv.parallel, "_Worker", Counted)
    # One scenario: one expert episode, then one other episode; each runs in this process.
    result = run_episodes(_config(INTERRUPTS, scenarios=1), tmp_path, workers=8, progress=False)
    assert result.ran == 2 and started == []
    got = []
    asv.parallel.run_jobs(abs, [-1, -2, -3], 8, lambda i, r: got.append(r))
    assert sorted(got) == [1, 2, 3] and len(started) == 3
