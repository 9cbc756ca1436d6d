"""The benchmark runner end to end on a tiny benchmark: documented keys, worker-count
independence, resume, and errors that are recorded instead of stopping the run.

The small controllers below are registered when this module is imported; the runner imports it
in its worker processes too (``providers=(__name__,)``), as a user's own module would be.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest

from asv.controllers import register
from asv.errors import ConfigurationError
from asv.vessel import wrap_angle
from benchmarks import docking
from benchmarks.docking import BenchConfig, comparable, run_benchmark, run_episodes
from benchmarks.report import CONTROLLER_KEYS, EPISODE_COLUMNS

GO = "test-bench-go-straight"
RAISES_IN_ACT = "test-bench-raises-in-act"
BAD_DIAGNOSTICS = "test-bench-bad-diagnostics"
FACTORY_RAISES = "test-bench-factory-raises"
FACTORY_REFUSES = "test-bench-factory-refuses"
RESETS = {"count": 0}

# The keys issue 5 names for every controller of --json.
DOCUMENTED_KEYS = (
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "time_to_dock_s_median",
    "time_ratio_to_oracle_median",
    "path_length_m_median",
    "energy_median",
    "final_pos_err_m_median",
    "final_heading_err_deg_median",
    "min_clearance_m_median",
    "solve_ms_median",
    "solve_ms_p95",
    "frechet_to_expert_m_median",
)


class GoStraight:
    """Saturated PD law straight at the docking pose (no planning); reports solver-like
    diagnostics: solve_ms and a 'failure' every tenth step."""

    def reset(self, scenario) -> None:
        RESETS["count"] += 1
        self.target = np.array(scenario.target, dtype=float)
        self.k = 0

    def act(self, t, state):
        c, s = math.cos(state[2]), math.sin(state[2])
        dx, dy = self.target[:2] - state[:2]
        err = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(self.target[2] - state[2])])
        self.k += 1
        return 3.0 * err - 15.0 * state[3:]

    def step_diagnostics(self) -> dict:
        return {"solve_ms": 1.0 + self.k % 3, "solver_success": float(self.k % 10 != 1)}


class RaisesInAct(GoStraight):
    def act(self, t, state):
        if t >= 1.0:
            raise RuntimeError("solver exploded")
        return super().act(t, state)


@register(GO)
def _go(**options):
    return GoStraight()


@register(RAISES_IN_ACT)
def _raises(**options):
    return RaisesInAct()


class BadDiagnostics(GoStraight):
    """Diagnostics the simulator cannot turn into numbers: the episode raises outside the
    controller's calls, which the runner records as runner_error."""

    def step_diagnostics(self) -> dict:
        return {"solve_ms": "not a number"}


@register(BAD_DIAGNOSTICS)
def _bad_diagnostics(**options):
    return BadDiagnostics()


@register(FACTORY_RAISES)
def _factory_raises(**options):
    raise ValueError("cannot build this controller")


@register(FACTORY_REFUSES)
def _factory_refuses(**options):
    raise ConfigurationError(f"model {options.get('model')!r} does not fit")


CONFIG = BenchConfig(
    scenarios=2,
    controllers=(GO, RAISES_IN_ACT, BAD_DIAGNOSTICS),
    oracle=True,
    max_time=80.0,
    providers=(__name__,),
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    summary = run_benchmark(CONFIG, out, workers=1, progress=False, gif=True)
    return out, summary


def test_tiny_benchmark_has_every_documented_key_and_file(tiny):
    out, summary = tiny
    text = (out / "summary.json").read_text()
    loaded = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert loaded["rows"] == ["expert", "oracle", GO, RAISES_IN_ACT, BAD_DIAGNOSTICS]
    for name in loaded["rows"]:
        block = loaded["controllers"][name]
        assert set(DOCUMENTED_KEYS) <= set(CONTROLLER_KEYS) == set(block)
        assert block["episodes"] == 2
    assert len(loaded["episodes"]) == 10
    for row in loaded["episodes"]:
        assert set(row) == set(EPISODE_COLUMNS)
    expert, oracle = loaded["controllers"]["expert"], loaded["controllers"]["oracle"]
    assert expert["success_rate"] == 1.0 and oracle["success_rate"] == 1.0
    assert oracle["time_ratio_to_oracle_median"] == pytest.approx(1.0)
    assert expert["time_ratio_to_oracle_median"] > 1.5  # the expert flies at 0.3 m/s
    assert loaded["oracle"]["failed"] == 0 and loaded["oracle"]["ocp_time_s_median"] > 0
    # GoStraight's diagnostics: pooled solve_ms over steps valued 1, 2, 3 ms, and failures.
    go = loaded["controllers"][GO]
    assert go["solve_ms_median"] == pytest.approx(2.0, abs=1.0)
    assert go["solver_failures"] > 0
    csv_lines = (out / "episodes.csv").read_text().splitlines()
    assert csv_lines[0].split(",") == list(EPISODE_COLUMNS) and len(csv_lines) == 11
    report = (out / "report.md").read_text()
    assert "| controller |" in report and "solver exploded" in report
    for name in ("success_and_time_ratio.png", "compute_hist.png", "episode.gif"):
        assert (out / name).stat().st_size > 0
    assert (out / "trajectories_00.png").exists() and (out / "trajectories_01.png").exists()


def test_raising_controllers_are_recorded_and_the_run_goes_on(tiny):
    _, summary = tiny
    rows = {(r["scenario"], r["controller"]): r for r in summary["episodes"]}
    for i in range(2):
        act = rows[(i, RAISES_IN_ACT)]
        assert act["outcome"] == "controller_error" and "solver exploded" in act["message"]
        bad = rows[(i, BAD_DIAGNOSTICS)]
        assert bad["outcome"] == "runner_error" and "not a number" in bad["message"]
        assert bad["status"] == "error"
    assert summary["controllers"][BAD_DIAGNOSTICS]["error_rate"] == 1.0
    assert summary["controllers"][GO]["episodes"] == 2  # rows after the failures still ran


def test_two_workers_give_the_same_episodes_as_one(tiny, tmp_path):
    out, _ = tiny
    config = dataclasses.replace(CONFIG, oracle=False)
    parallel = run_episodes(config, tmp_path, workers=2, progress=False)
    serial = {r.key: r for r in run_episodes(config, out, workers=1, progress=False).records}
    assert len(parallel.records) == 8 and parallel.ran == 8
    for record in parallel.records:
        assert comparable(record) == comparable(serial[record.key]), record.key


def test_resume_skips_finished_episodes(tiny, tmp_path):
    out, _ = tiny
    shutil.copy(out / "episodes.jsonl", tmp_path / "episodes.jsonl")
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines(keepends=True)
    keep = [ln for ln in lines if not (f'"controller": "{GO}"' in ln and '"scenario": 1,' in ln)]
    assert len(keep) == len(lines) - 1
    # Drop one finished episode and leave a torn line, as a run killed mid-write would.
    (tmp_path / "episodes.jsonl").write_text("".join(keep) + '{"type": "episode", "scen')
    before = RESETS["count"]
    result = run_episodes(CONFIG, tmp_path, workers=1, progress=False)
    assert RESETS["count"] - before == 1  # only the missing GoStraight episode ran
    assert result.ran == 1 and result.resumed == 9
    original = {r.key: r for r in run_episodes(CONFIG, out, workers=1, progress=False).records}
    for record in result.records:
        assert comparable(record) == comparable(original[record.key])
    again = run_episodes(CONFIG, tmp_path, workers=1, progress=False)
    assert again.ran == 0 and RESETS["count"] - before == 1


def test_resume_with_other_settings_is_refused(tiny):
    out, _ = tiny
    other = dataclasses.replace(CONFIG, disturbance="current")
    with pytest.raises(ConfigurationError, match="disturbance"):
        run_episodes(other, out, workers=1, progress=False)


def test_results_of_other_code_are_moved_aside_not_mixed(tmp_path, monkeypatch):
    config = BenchConfig(scenarios=1, controllers=(GO,), oracle=False, max_time=20.0)
    config = dataclasses.replace(config, providers=(__name__,))
    first = run_episodes(config, tmp_path, workers=1, progress=False)
    monkeypatch.setattr(docking, "code_fingerprint", lambda model=None: "edited-code")
    second = run_episodes(config, tmp_path, workers=1, progress=False)
    assert second.ran == 2 and second.resumed == 0 and second.code == "edited-code"
    moved = tmp_path / f"episodes.{first.code}.jsonl"
    assert second.moved_stale_to == str(moved) and moved.exists()
    assert run_episodes(config, tmp_path, workers=1, progress=False).ran == 0


def test_failed_oracle_is_recorded_and_left_out_of_ratios(tmp_path, monkeypatch):
    import benchmarks.oracle as oracle

    def fail(*args, **kwargs):
        raise oracle.OracleFailure("IPOPT Maximum_Iterations_Exceeded (test)")

    monkeypatch.setattr(oracle, "solve_min_time", fail)
    config = BenchConfig(scenarios=1, controllers=(), max_time=80.0)
    summary = run_benchmark(config, tmp_path, workers=1, progress=False, figures=False)
    row = next(r for r in summary["episodes"] if r["controller"] == "oracle")
    assert row["outcome"] == "oracle_failed" and "Maximum_Iterations" in row["message"]
    assert summary["oracle"]["failed"] == 1
    assert summary["controllers"]["expert"]["time_ratio_to_oracle_median"] is None
    assert summary["controllers"]["expert"]["success_rate"] == 1.0


def test_unknown_controller_fails_before_running(tmp_path):
    config = BenchConfig(scenarios=1, controllers=("no-such-controller",))
    with pytest.raises(ConfigurationError, match="no-such-controller"):
        run_episodes(config, tmp_path, workers=1, progress=False)
    assert not (tmp_path / "episodes.jsonl").exists()


@pytest.mark.parametrize(
    ("name", "error", "match"),
    [
        (FACTORY_REFUSES, ConfigurationError, f"controller '{FACTORY_REFUSES}'.*'/some.pt'"),
        (FACTORY_RAISES, ValueError, "cannot build this controller"),  # a bug: not disguised
    ],
)
def test_a_controller_that_cannot_be_built_fails_before_any_episode(tmp_path, name, error, match):
    config = BenchConfig(scenarios=2, controllers=(GO, name), model="/some.pt")
    config = dataclasses.replace(config, providers=(__name__,))
    before = RESETS["count"]
    with pytest.raises(error, match=match):
        run_episodes(config, tmp_path / "out", workers=1, progress=False)
    assert RESETS["count"] == before and not (tmp_path / "out").exists()


def test_cli_writes_json_and_rejects_bad_input(tmp_path, capsys):
    from asv.cli import main

    args = ["bench", "--scenarios", "1", "--controllers", f"expert,{GO}", "--no-oracle"]
    args += ["--workers", "1", "--out", str(tmp_path / "o"), "--json", str(tmp_path / "s.json")]
    args += ["--max-time", "30", "--provider", __name__, "--no-figures", "--no-progress"]
    assert main(args) == 0
    captured = capsys.readouterr()
    printed = captured.out
    # The compact terminal table: one row per controller (the full table is in report.md).
    rows = [line.split("|")[1].strip() for line in printed.splitlines() if line.startswith("| ")]
    assert rows[0] == "controller" and rows[1:] == ["expert", GO]
    # The expert timed out at 30 s: no similarity reference, said on stderr.
    assert "asvdock: warning:" in captured.err
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["rows"] == ["expert", GO]
    assert data["controllers"]["expert"]["timeout_rate"] == 1.0  # 30 s is too short for it
    assert main(["bench", "--scenarios", "0", "--out", str(tmp_path / "p")]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["bench", "--workers", "0", "--out", str(tmp_path / "q"), "--no-oracle"]) == 2


def test_status_of_every_outcome_is_known():
    from asv.sim import OUTCOMES

    assert set(OUTCOMES) <= set(docking.STATUS_OF_OUTCOME)
    assert set(docking.STATUS_OF_OUTCOME.values()) == {"docked", "collision", "timeout", "error"}


def test_the_code_fingerprint_covers_the_variant_files(tmp_path, monkeypatch):
    """An edited mpc/variants/*.toml (a weight, a solver setting) marks stored rows stale like
    an edited .py file: the fingerprint of a copy of the mpc package changes with it."""
    import sys
    from pathlib import Path

    import mpc
    from benchmarks.store import code_fingerprint

    copy = tmp_path / "mpc"
    shutil.copytree(Path(mpc.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setitem(sys.modules, "mpc", type(sys)("mpc"))
    sys.modules["mpc"].__file__ = str(copy / "__init__.py")
    before = code_fingerprint()
    variant = copy / "variants" / "mpc-learned-ipopt.toml"
    variant.write_text(variant.read_text().replace("weight = 2.0", "weight = 2.5", 1))
    assert code_fingerprint() != before
