"""The robustness suite end to end on a tiny matrix (toy controllers registered by this module,
which the runner imports in its workers too), the longest-stall metric on hand-made
trajectories, and the suite's command-line errors."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from asv.cli import available_cpus
from asv.conditions import Condition
from asv.controllers import register
from asv.errors import ConfigurationError
from asv.vessel import wrap_angle
from benchmarks.config import BenchConfig
from benchmarks.definitions import row_definitions
from benchmarks.metrics import longest_stall
from benchmarks.suite import SuiteConfig, run_suite, suite_table

GO = "test-suite-go-straight"
STILL = "test-suite-sits-still"
OPTIONS: list[dict] = []  # every factory call's options (workers=1: in this process)


class GoStraight:
    """Saturated PD law straight at the docking pose."""

    def reset(self, scenario) -> None:
        self.target = np.array(scenario.target, dtype=float)

    def act(self, t, state):
        c, s = math.cos(state[2]), math.sin(state[2])
        dx, dy = self.target[:2] - state[:2]
        err = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(self.target[2] - state[2])])
        return 3.0 * err - 15.0 * state[3:]


class SitsStill(GoStraight):
    def act(self, t, state):
        return np.zeros(3)


@register(GO)
def _go(**options):
    OPTIONS.append(dict(options))
    return GoStraight()


@register(STILL)
def _still(**options):
    OPTIONS.append(dict(options))
    return SitsStill()


CALM = Condition("calm")
COMBINED = Condition("current-0.15+lag-0.3", current_speed=0.15, thrust_time_constant=0.3)
BENCH = BenchConfig(
    scenarios=2, controllers=(GO, STILL), oracle=False, max_time=80.0, providers=(__name__,)
)
SUITE = SuiteConfig(conditions=(CALM, COMBINED), bench=BENCH, name="tiny")
NOISE = Condition("noise", position_noise=0.02)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("suite")
    OPTIONS.clear()
    summary = run_suite(SUITE, out, workers=1, progress=False)
    return out, summary


def _rows(out, condition: str) -> list[dict]:
    lines = (out / condition / "episodes.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines[1:]]
    # The condition's fields are part of each row's definition, so the rows of one condition
    # share their definitions, and no row of another condition has them.
    config = SUITE.config_of(next(c for c in SUITE.conditions if c.name == condition))
    definitions = row_definitions(config)
    assert all(row["definition"] == definitions[row["controller"]] for row in rows)
    return rows


@pytest.mark.slow
def test_the_table_counts_what_the_episodes_recorded(tiny):
    out, summary = tiny
    assert summary["rows"] == ["expert", GO, STILL]
    assert [c["name"] for c in summary["conditions"]] == [CALM.name, COMBINED.name]
    table = suite_table(summary)
    report = (out / "report.md").read_text()
    failures = 0
    for condition in (CALM.name, COMBINED.name):
        rows = _rows(out, condition)
        assert len(rows) == 2 * 3
        for name in summary["rows"]:
            mine = [r for r in rows if r["controller"] == name]
            cell = summary["cells"][condition][name]
            docked = sum(r["outcome"] == "docked" for r in mine)
            assert (cell["episodes"], cell["docked"]) == (len(mine), docked)
            for status in ("collision", "timeout"):
                count = sum(r["status"] == status for r in mine)
                assert cell[f"{status}_rate"] == pytest.approx(count / len(mine))
            stalls = [r["longest_stall_s"] for r in mine]
            assert cell["longest_stall_s_max"] == max(stalls)
            assert cell["final_pos_err_m_max"] == max(r["final_pos_err_m"] for r in mine)
            assert f"| {condition} | {name} | {docked}/{len(mine)} |" in table
            for r in mine:
                if r["status"] != "docked":
                    failures += 1
                    assert f"- {condition} / {name} / scenario {r['scenario']} (seed " in report
    assert len(summary["failures"]) == failures
    # The vessel that never moves in calm water: a timeout, stalled from start to end.
    for r in _rows(out, CALM.name):
        if r["controller"] == STILL:
            assert r["outcome"] == "timeout"
            assert r["longest_stall_s"] == pytest.approx(r["duration_s"]) == 80.0
        if r["controller"] == "expert":
            assert r["outcome"] == "docked" and r["longest_stall_s"] == 0.0
    assert (out / "heatmap.png").stat().st_size > 0
    assert len(summary["episodes"]) == 12 and summary["episodes"][0]["condition"] == CALM.name
    csv_lines = (out / "episodes.csv").read_text().splitlines()
    assert csv_lines[0].startswith("condition,scenario,controller") and len(csv_lines) == 13


@pytest.mark.slow
def test_the_condition_reaches_the_plant_not_the_controller(tiny):
    out, _ = tiny
    # Every factory call got the reward model option only, never the condition.
    assert OPTIONS and all(options == {"model": None} for options in OPTIONS)
    # The same controller on the same scenarios moved differently: the plant differed.
    calm = {(r["scenario"], r["controller"]): r for r in _rows(out, CALM.name)}
    other = {(r["scenario"], r["controller"]): r for r in _rows(out, COMBINED.name)}
    for key, row in calm.items():
        if key[1] == STILL:  # drifts with the 0.15 m/s current only when there is one
            assert row["path_length_m"] == 0.0
            assert other[key]["path_length_m"] > 1.0


@pytest.mark.slow
def test_the_suite_resumes_and_runs_only_a_new_condition(tiny, tmp_path):
    out, first = tiny
    again = run_suite(SUITE, out, workers=1, progress=False, figures=False)
    assert (again["run"]["episodes_run"], again["run"]["episodes_resumed"]) == (0, 12)
    untimed = lambda cells: {  # noqa: E731
        (c, r, k): v
        for c, block in cells.items()
        for r, values in block.items()
        for k, v in values.items()
        if "_ms_" not in k and not k.startswith("reset_s")
    }
    assert untimed(again["cells"]) == untimed(first["cells"])
    bigger = dataclasses.replace(SUITE, conditions=(*SUITE.conditions, NOISE))
    grown = run_suite(bigger, out, workers=1, progress=False, figures=False)
    assert (grown["run"]["episodes_run"], grown["run"]["episodes_resumed"]) == (6, 12)
    # An edited condition reruns exactly its own episodes (the calm ones stay).
    changed = dataclasses.replace(
        bigger, conditions=(CALM, dataclasses.replace(COMBINED, current_speed=0.1), NOISE)
    )
    rerun = run_suite(changed, out, workers=1, progress=False, figures=False)
    run = rerun["run"]
    assert (run["episodes_run"], run["episodes_resumed"], run["episodes_rerun_stale"]) == (
        6,
        12,
        6,
    )
    assert (
        run_suite(changed, out, workers=1, progress=False, figures=False)["run"]["episodes_run"]
        == 0
    )


def test_a_suite_refuses_duplicate_and_missing_conditions():
    with pytest.raises(ConfigurationError, match="'calm' appears twice"):
        SuiteConfig(conditions=(CALM, Condition("calm", current_speed=0.1)), bench=BENCH)
    with pytest.raises(ConfigurationError, match="at least one condition"):
        SuiteConfig(conditions=(), bench=BENCH)


# ------------------------------------------------------------------------ longest stall
def _trajectory(segments):
    """Concatenate (duration s, speed m/s along x, or None: hold at the target) pieces."""
    dt, x, xs, us = 0.1, 5.0, [], []
    for duration, speed in segments:
        for _ in range(int(round(duration / dt))):
            xs.append(x)
            us.append(speed)
            x -= speed * dt
    n = len(xs)
    eta = np.column_stack([xs, np.zeros(n), np.zeros(n)])
    nu = np.column_stack([us, np.zeros(n), np.zeros(n)])
    return np.arange(n) * dt, eta, nu


def test_longest_stall_on_a_hand_made_trajectory():
    # 0.3 s at rest at the spawn (getting under way), 2 s moving, 3.0 s still 4.8 m from the
    # target, moving again, then still at the target.
    t, eta, nu = _trajectory([(0.3, 0.0), (2.0, 0.1), (3.0, 0.0), (1.0, 0.1), (2.0, 0.019)])
    # Samples 23..52 are still: 30 samples, 2.9 s from the first to the last.
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == pytest.approx(2.9)
    # Near the target the stops are docking, not stalls.
    assert longest_stall(t, eta, nu, (eta[30, 0], 0.0)) == 0.0
    # The speed threshold is strict, and sway counts as much as surge.
    t, eta, nu = _trajectory([(1.0, 0.1), (2.0, 0.02), (1.0, 0.1)])
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == 0.0
    sway = np.column_stack([np.zeros(len(nu)), nu[:, 0], np.zeros(len(nu))])
    assert longest_stall(t, eta, sway, (0.0, 0.0)) == 0.0
    # A stall that lasts to the end counts to the last sample.
    t, eta, nu = _trajectory([(1.0, 0.1), (2.0, 0.0)])
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == pytest.approx(1.9)
    # Shorter than a second (a reversal through zero speed) or turning on the spot: not still.
    t, eta, nu = _trajectory([(1.0, 0.1), (0.9, 0.0), (1.0, 0.1), (3.0, 0.0)])
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == pytest.approx(2.9)
    assert longest_stall(t, eta, nu, (0.0, 0.0), min_duration=0.5) == pytest.approx(2.9)
    nu[-30:, 2] = 0.05  # the last 3 s turning at 0.05 rad/s
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == 0.0
    assert longest_stall(t, eta, nu, (0.0, 0.0), min_duration=0.5) == pytest.approx(0.8)
    nu[-30:, 2] = -0.019  # ... at 0.019 rad/s it is sitting still
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == pytest.approx(2.9)
    # Waiting at the spawn before getting under way is not a stall ...
    t, eta, nu = _trajectory([(2.0, 0.0), (1.0, 0.1)])
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == 0.0
    # ... but a vessel that never moves stalls for the whole episode.
    t, eta, nu = _trajectory([(4.0, 0.0)])
    assert longest_stall(t, eta, nu, (0.0, 0.0)) == pytest.approx(3.9)
    assert longest_stall(t, eta, nu, (5.1, 0.0)) == 0.0  # ... unless it is on the target


# ----------------------------------------------------------------------- command line
def test_suite_options_that_do_not_fit_exit_2_with_one_line(tmp_path, capsys):
    from test_cli_errors import assert_bad_input

    out = str(tmp_path / "out")
    bad = tmp_path / "bad.toml"
    bad.write_text('[[condition]]\nname = "a"\nmass = 1.3\n')
    cases = [
        (["--suite", "robustness", "--disturbance", "current"], "--disturbance"),
        (["--quick"], "--quick only go with --suite"),
        (["--oracle"], "--oracle only go with --suite"),
        (["--suite", "robustness", "--quick", "--scenarios", "3"], "drop --scenarios"),
        (["--suite", "robustness", "--oracle", "--no-oracle"], "contradict"),
        (["--conditions", str(bad)], f"{bad}: condition 1: unknown key(s) ['mass']"),
        (["--conditions", str(tmp_path / "none.toml")], "none.toml: cannot read"),
        (["--suite", "robustness", "--controllers", "nope"], "unknown controller(s) nope"),
    ]
    for argv, message in cases:
        assert_bad_input(["bench", *argv, "--out", out, "--no-progress"], message, tmp_path, capsys)


def test_the_command_line_builds_the_suite_it_says(tmp_path, monkeypatch, capsys):
    import benchmarks.suite as suite_module
    from asv.cli import main

    seen = []

    def fake_run_suite(config, out, **options):
        seen.append((config, out, options))
        return {
            "run": {
                "moved_stale_results_to": [],
                "episodes_run": 0,
                "episodes_resumed": 0,
                "episodes_wall_time_s": 0.0,
            },
            "files": {"report_md": "report.md"},
        }

    monkeypatch.setattr(suite_module, "run_suite", fake_run_suite)
    monkeypatch.setattr(suite_module, "suite_table", lambda summary: "")
    extra = tmp_path / "more.toml"
    extra.write_text(
        '[[condition]]\nname = "c+l"\ncurrent_speed = 0.1\nthrust_time_constant = 0.3\n'
    )
    for argv, scenarios, n_conditions, oracle in [
        (["--suite", "robustness", "--quick"], 5, 11, False),
        (["--suite", "robustness"], 20, 11, False),
        (["--suite", "robustness", "--scenarios", "7", "--oracle"], 7, 11, True),
        (["--suite", "robustness", "--conditions", str(extra)], 20, 12, False),
        (["--conditions", str(extra), "--quick"], 5, 1, False),
    ]:
        assert main(["bench", *argv, "--no-progress", "--workers", "3"]) == 0
        config, out, options = seen.pop()
        assert config.bench.scenarios == scenarios and len(config.conditions) == n_conditions
        assert config.bench.oracle is oracle and out == "out/suite"
        assert config.bench.controllers == ("mpc-learned", "mpc-handcrafted")
        # --workers above the CPUs this process may use is lowered to them (asv.cli.cpus_arg).
        assert options["workers"] == min(3, available_cpus())
    capsys.readouterr()
    clash = tmp_path / "clash.toml"
    clash.write_text('[[condition]]\nname = "calm"\n')
    assert main(["bench", "--suite", "robustness", "--conditions", str(clash)]) == 2
    assert "'calm' appears twice" in capsys.readouterr().err


def test_the_traffic_condition_draws_its_vessels_into_the_cells_scenarios():
    from asv.conditions import ROBUSTNESS
    from benchmarks.config import scenario_of

    config = SuiteConfig(ROBUSTNESS, BenchConfig(scenarios=2))
    busy = config.config_of(next(c for c in ROBUSTNESS if c.name == "traffic-2"))
    calm = config.config_of(ROBUSTNESS[0])
    assert busy.traffic == 2 and calm.traffic == 0
    assert len(scenario_of(busy, 0).traffic) == 2 and scenario_of(calm, 0).traffic == ()
    for bad in (4, 1.5, True):
        with pytest.raises(ConfigurationError, match="traffic"):
            Condition("x", traffic=bad)
