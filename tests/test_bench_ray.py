"""The ``ray`` engine: the same rows as the local process pool for the same seeds, worker
deaths recorded after one retry, Ctrl-C inside a task stops the run. One local Ray runtime,
started and stopped here (by the engine's own start-up code), serves every test of the module.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

ray = pytest.importorskip("ray")

from asv.cli import main  # noqa: E402
from benchmarks.docking import BenchConfig, comparable, run_episodes, scenario_of  # noqa: E402
from benchmarks.ray_engine import RayEngine  # noqa: E402

pytestmark = pytest.mark.slow
PROVIDER = "test_bench_failures"  # registers the misbehaving controllers below
APPROACH = "test-bench-interrupts"  # a plain approach unless ASV_TEST_INTERRUPT_SEED names it
KILLS = "test-bench-kills-its-process"
KILLS_ONCE = "test-bench-kills-its-process-once"


def _config(controller: str, scenarios: int = 2, **changes) -> BenchConfig:
    config = BenchConfig(scenarios=scenarios, controllers=(controller,), oracle=False)
    return dataclasses.replace(config, max_time=8.0, providers=(PROVIDER,), **changes)


# Ray's workers keep the environment of the moment the runtime started: the controllers'
# triggers are set before, once. The interrupt is on scenario 2, which only its test runs.
TRIGGERS = {
    "ASV_TEST_KILL_SEED": str(scenario_of(_config(KILLS), 1).seed),
    "ASV_TEST_INTERRUPT_SEED": str(scenario_of(_config(APPROACH), 2).seed),
}


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        for name, value in TRIGGERS.items():
            patch.setenv(name, value)
        patch.setenv("ASV_TEST_KILL_ONCE_DIR", str(tmp_path_factory.mktemp("kill-once")))
        engine = RayEngine(workers=2)
        with engine:
            assert ray.is_initialized()
            yield
    assert not ray.is_initialized()


def test_ray_gives_the_rows_of_the_process_pool(local_ray, tmp_path, capsys):
    """Expert and a toy controller in gusts (the disturbance is seeded by the scenario)."""
    config = _config(APPROACH, disturbance="gusts")
    local = run_episodes(config, tmp_path / "local", workers=2, progress=False).records
    args = ["bench", "--engine", "ray", "--workers", "2", "--scenarios", "2", "--no-oracle"]
    args += ["--controllers", APPROACH, "--provider", PROVIDER, "--disturbance", "gusts"]
    args += ["--max-time", "8", "--out", str(tmp_path / "ray"), "--json", str(tmp_path / "s.json")]
    assert main([*args, "--no-figures", "--no-progress"]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["run"]["engine"] == "ray" and summary["run"]["episodes_run"] == 4
    on_ray = run_episodes(config, tmp_path / "ray", workers=2, progress=False, engine="ray")
    assert on_ray.ran == 0  # the CLI's rows are resumed: same settings, same file
    assert [r.key for r in on_ray.records] == [r.key for r in local]
    for a, b in zip(local, on_ray.records, strict=True):
        assert comparable(a) == comparable(b), a.key
    capsys.readouterr()


def test_a_task_whose_worker_dies_is_retried_then_recorded(local_ray, tmp_path):
    config = _config(KILLS)
    result = run_episodes(config, tmp_path, workers=2, progress=False, engine="ray")
    rows = {r.key: r for r in result.records}
    assert rows[(1, KILLS)].outcome == "runner_error"
    assert rows[(1, KILLS)].message.startswith("worker process died (Ray WorkerCrashedError")
    assert rows[(0, KILLS)].outcome == "timeout" and rows[(0, KILLS)].n_steps == 80
    assert result.ran == 4


def test_a_task_whose_worker_dies_once_gives_the_episode_on_the_retry(local_ray, tmp_path):
    result = run_episodes(_config(KILLS_ONCE), tmp_path, workers=2, progress=False, engine="ray")
    row = {r.key: r for r in result.records}[(1, KILLS_ONCE)]
    assert row.outcome == "timeout" and row.n_steps == 80


def test_ctrl_c_inside_a_task_stops_the_run(local_ray, tmp_path, monkeypatch):
    config = _config(APPROACH, scenarios=3)
    with pytest.raises(KeyboardInterrupt):
        run_episodes(config, tmp_path, workers=2, progress=False, engine="ray")
    rows = [json.loads(x) for x in (tmp_path / "episodes.jsonl").read_text().splitlines()[1:]]
    assert (2, APPROACH) not in [(r["scenario"], r["controller"]) for r in rows]
    # Resumed on the local engine (its workers start now, without the trigger).
    monkeypatch.delenv("ASV_TEST_INTERRUPT_SEED")
    again = run_episodes(config, tmp_path, workers=2, progress=False)
    assert again.ran == 6 - len(rows) and again.resumed == len(rows)
    assert {r.key: r for r in again.records}[(2, APPROACH)].n_steps == 80
