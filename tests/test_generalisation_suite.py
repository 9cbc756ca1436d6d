"""The generalisation suite: its (family, condition) cells, the Wilson interval against
hand-computed values, the worst cells on hand-made records, the results layout and resume on a
tiny run (a toy controller registered by this module, which the runner imports in its workers
too), and the command line that builds it."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from test_suite import GoStraight  # the suite tests' cheap controller

from asv.conditions import GENERALISATION, ROBUSTNESS, SUITES, Condition
from asv.controllers import register
from asv.errors import ConfigurationError
from benchmarks import settings
from benchmarks.config import BenchConfig
from benchmarks.records import EpisodeRecord
from benchmarks.suite import SuiteConfig, run_suite, suite_table, summarise_suite
from benchmarks.suite_stats import overall_by_controller, wilson_interval, worst_cells

GO = "test-generalisation-go-straight"
FAMILIES = settings.SUITE_FAMILIES["generalisation"]


@register(GO)
def _go(**options):
    return GoStraight()


BENCH = BenchConfig(scenarios=1, controllers=(GO,), oracle=False, providers=(__name__,))


def _suite(conditions=GENERALISATION, bench=BENCH, **options) -> SuiteConfig:
    return SuiteConfig(
        conditions=conditions, bench=bench, name="generalisation", families=FAMILIES, **options
    )


# ---------------------------------------------------------------------------------- cells
def test_the_cells_are_both_families_under_the_five_conditions():
    assert settings.SUITES == tuple(SUITES) and FAMILIES == ("paper", "varied")
    names = ("calm", "current-0.10", "gusts", "lag-0.3", "mass-damping-1.3")
    assert tuple(c.name for c in GENERALISATION) == names
    robust = {c.name: c for c in ROBUSTNESS}
    assert all(c == robust[c.name] for c in GENERALISATION)  # the very same plants
    suite = _suite()
    assert [c.name for c in suite.cells] == [f"{f}/{n}" for f in FAMILIES for n in names]
    configs = [suite.config_of(cell) for cell in suite.cells]
    assert [(c.family, c.condition.name) for c in configs] == [
        (f, n) for f in FAMILIES for n in names
    ]
    # Each family keeps its own time limit; the family is in the results' settings.
    assert {(c.family, c.max_time) for c in configs} == {("paper", 150.0), ("varied", 300.0)}
    assert [c.result_settings().get("family") for c in configs[::5]] == [None, "varied"]
    assert {c.max_time for c in map(_suite(max_time=90.0).config_of, suite.cells)} == {90.0}
    # A suite without families is the robustness suite's: cells named after the condition.
    plain = SuiteConfig(conditions=ROBUSTNESS, bench=BENCH)
    assert [c.name for c in plain.cells] == [c.name for c in ROBUSTNESS]
    assert plain.config_of(plain.cells[1]) == plain.config_of(ROBUSTNESS[1])


def test_a_suite_refuses_unknown_families_and_a_harbour_file():
    from asv.harbour_file import load_harbour

    with pytest.raises(ConfigurationError, match="must be distinct names of paper, varied"):
        SuiteConfig(conditions=GENERALISATION, bench=BENCH, families=("paper", "mixed"))
    with pytest.raises(ConfigurationError, match="must be distinct"):
        SuiteConfig(conditions=GENERALISATION, bench=BENCH, families=("paper", "paper"))
    with pytest.raises(ConfigurationError, match="max_time must be positive"):
        _suite(max_time=-1.0)
    marina = load_harbour(Path(__file__).parents[1] / "examples" / "harbours" / "marina.toml")
    with pytest.raises(ConfigurationError, match="sets the harbour family per cell"):
        _suite(bench=dataclasses.replace(BENCH, harbour=marina))


# ------------------------------------------------------------------------------- statistics
Z = 1.959963984540054  # the normal quantile of 0.975


def _wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    p = k / n
    centre = (p + Z**2 / (2 * n)) / (1 + Z**2 / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z**2 / (4 * n**2)) / (1 + Z**2 / n)
    return centre - half, centre + half


def test_the_wilson_interval_matches_the_hand_computed_values():
    # 0/10: (0, z^2 / (n + z^2)); 10/10 its mirror; 7/10 the textbook (0.3968, 0.8922).
    assert wilson_interval(0, 10) == pytest.approx((0.0, Z**2 / (10 + Z**2)))
    assert wilson_interval(0, 10)[1] == pytest.approx(0.27753, abs=1e-5)
    assert wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)
    assert wilson_interval(7, 10) == pytest.approx((0.39678, 0.89221), abs=1e-5)
    for k, n in ((7, 10), (1, 3), (95, 100), (0, 1)):
        assert wilson_interval(k, n) == pytest.approx(_wilson_by_hand(k, n), abs=1e-12)
    assert wilson_interval(0, 0) is None
    for bad in ((3, 2), (-1, 2), (1.0, 2)):
        with pytest.raises(ConfigurationError, match="0 <= successes <= trials"):
            wilson_interval(*bad)


def _record(scenario: int, controller: str, status: str) -> EpisodeRecord:
    outcome = {"docked": "docked", "collision": "collision", "timeout": "timeout"}[status]
    return EpisodeRecord(
        scenario=scenario,
        controller=controller,
        scenario_seed=100 + scenario,
        goal_bay=0,
        outcome=outcome,
        status=status,
        message="",
        n_steps=10,
        duration_s=1.0,
        time_to_dock_s=1.0 if status == "docked" else None,
        path_length_m=1.0,
        energy=1.0,
        final_pos_err_m=0.05,
        final_heading_err_deg=1.0,
        min_clearance_m=0.5,
        solver_failures=0,
        frechet_to_expert_m=None,
        dtw_to_expert_m=None,
        longest_stall_s=0.0,
    )


def _records(go_statuses: list[str]) -> tuple[EpisodeRecord, ...]:
    rows = []
    for i, status in enumerate(go_statuses):
        rows += [_record(i, "expert", "docked"), _record(i, GO, status)]
    return tuple(rows)


def test_the_worst_cells_are_those_with_the_lowest_lower_bound():
    calm, lag = GENERALISATION[0], GENERALISATION[3]
    suite = _suite(conditions=(calm, lag), bench=BenchConfig(scenarios=4, controllers=(GO,)))
    d, c, t = "docked", "collision", "timeout"
    records = {
        "paper/calm": _records([d, d, d, d]),
        "paper/lag-0.3": _records([d, d, t, d]),  # 3/4, no collision
        "varied/calm": _records([d, c, t, c]),  # 1/4, 2 collisions
        "varied/lag-0.3": _records([d, d, c, d]),  # 3/4, 1 collision: before paper/lag-0.3
    }
    summary = summarise_suite(records, suite)
    worst = summary["worst_cells"]
    assert [(w["cell"], w["controller"]) for w in worst] == [
        ("varied/calm", GO),
        ("varied/lag-0.3", GO),
        ("paper/lag-0.3", GO),
        ("paper/calm", "expert"),  # ties (4/4) in table order
        ("paper/calm", GO),
    ]
    assert worst[0] == {
        "cell": "varied/calm",
        "family": "varied",
        "condition": "calm",
        "controller": GO,
        "episodes": 4,
        "docked": 1,
        "success_rate": 0.25,
        "success_ci95": pytest.approx(list(_wilson_by_hand(1, 4))),
        "collisions": 2,
    }
    cell = summary["cells"]["varied/calm"][GO]
    assert cell["collisions"] == 2 and cell["success_ci95"] == worst[0]["success_ci95"]
    overall = summary["overall"][GO]
    assert (overall["episodes"], overall["docked"], overall["collisions"]) == (16, 11, 3)
    assert overall["success_ci95"] == pytest.approx(list(_wilson_by_hand(11, 16)))
    assert summary["overall"]["expert"]["success_ci95"] == pytest.approx(
        list(_wilson_by_hand(16, 16))
    )
    assert overall_by_controller(records.values(), [GO]) == {GO: overall}
    assert worst_cells([{"success_ci95": None, "success_rate": None, "collisions": 0}]) == []
    assert summary["settings"]["max_time"] == {"paper": 150.0, "varied": 300.0}
    assert {f["family"] for f in summary["failures"]} == {"paper", "varied"}
    assert "| varied | calm | " + GO + " | 1/4 |" in suite_table(summary)


# --------------------------------------------------------------------------- end to end
TINY = _suite(
    conditions=(Condition("calm"), Condition("lag-0.3", thrust_time_constant=0.3)),
    max_time=60.0,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("generalisation")
    return out, run_suite(TINY, out, workers=1, progress=False)


def test_the_results_lie_per_family_and_condition(tiny):
    out, summary = tiny
    assert [g["name"] for g in summary["grid"]] == [
        "paper/calm",
        "paper/lag-0.3",
        "varied/calm",
        "varied/lag-0.3",
    ]
    for g in summary["grid"]:
        lines = (out / g["family"] / g["condition"] / "episodes.jsonl").read_text().splitlines()
        header, rows = json.loads(lines[0]), [json.loads(line) for line in lines[1:]]
        assert header["settings"].get("family") == (None if g["family"] == "paper" else "varied")
        assert header["settings"]["max_time"] == 60.0
        assert sorted(r["controller"] for r in rows) == ["expert", GO]
    assert not (out / "calm").exists()  # no robustness-style directory
    assert summary["files"]["episodes_jsonl"] == [
        str(out / g["name"] / "episodes.jsonl") for g in summary["grid"]
    ]
    csv_lines = (out / "episodes.csv").read_text().splitlines()
    assert csv_lines[0].startswith("family,condition,scenario,controller") and len(csv_lines) == 9
    assert summary["episodes"][-1]["family"] == "varied"
    report = (out / "report.md").read_text()
    assert report.startswith("# Generalisation suite `generalisation`")
    assert "## Success with 95 % intervals" in report and "## Worst cells" in report
    assert "time limit 60 s" in report and (out / "heatmap.png").stat().st_size > 0
    on_disk = json.loads((out / "summary.json").read_text())
    assert len(on_disk["worst_cells"]) == 5 and set(on_disk["overall"]) == {"expert", GO}


def test_the_generalisation_suite_resumes(tiny):
    out, first = tiny
    again = run_suite(TINY, out, workers=1, progress=False, figures=False)
    assert (again["run"]["episodes_run"], again["run"]["episodes_resumed"]) == (0, 8)
    assert again["overall"] == first["overall"]
    # Another time limit asks for another benchmark: refused, not mixed.
    longer = _suite(conditions=TINY.conditions, max_time=61.0)
    with pytest.raises(ConfigurationError, match="max_time"):
        run_suite(longer, out, workers=1, progress=False, figures=False)


# ----------------------------------------------------------------------- command line
def test_the_command_line_builds_the_generalisation_suite(tmp_path, monkeypatch, capsys):
    import benchmarks.suite as suite_module
    from asv.cli import main

    seen = []

    def fake_run_suite(config, out, **options):
        seen.append((config, out))
        run = {"moved_stale_results_to": [], "episodes_run": 0, "episodes_resumed": 0}
        return {"run": {**run, "episodes_wall_time_s": 0.0}, "files": {"report_md": "r.md"}}

    monkeypatch.setattr(suite_module, "run_suite", fake_run_suite)
    monkeypatch.setattr(suite_module, "suite_table", lambda summary: "")
    for argv, scenarios, max_times in [
        ([], 100, {150.0, 300.0}),
        (["--quick"], 5, {150.0, 300.0}),
        (["--scenarios", "2", "--max-time", "200"], 2, {200.0}),
    ]:
        assert main(["bench", "--suite", "generalisation", *argv, "--no-progress"]) == 0
        config, out = seen.pop()
        assert out == "out/generalisation" and config.families == FAMILIES
        assert len(config.cells) == 10 and config.bench.scenarios == scenarios
        assert {config.config_of(c).max_time for c in config.cells} == max_times
        assert config.bench.controllers == settings.DEFAULT_CONTROLLERS
    assert main(["bench", "--suite", "robustness", "--no-progress"]) == 0
    assert seen.pop()[0].families == () and "0 resumed" in capsys.readouterr().out


def test_the_generalisation_suite_refuses_a_family_with_one_line(tmp_path, capsys):
    from test_cli_errors import assert_bad_input

    harbour = tmp_path / "h.toml"
    harbour.write_text("")
    out = ["--out", str(tmp_path / "out"), "--no-progress"]
    for argv, message in [
        (["--family", "varied"], "--family picks the harbours: --suite generalisation runs"),
        (["--family", "paper"], "the families paper and varied itself"),
        (["--harbour", str(harbour)], "--harbour picks the harbours"),
        (["--disturbance", "gusts"], "--disturbance is a plant preset"),
    ]:
        assert_bad_input(
            ["bench", "--suite", "generalisation", *argv, *out], message, tmp_path, capsys
        )
