"""benchmarks.baselines_table: the docs' baselines table from a bench summary."""

from __future__ import annotations

import json

from benchmarks.baselines_table import baselines_table, main


def _row(docked, episodes, collision, timeout, ratio, p90, step, p95):
    return {
        "docked": docked,
        "episodes": episodes,
        "collision_rate": collision / episodes,
        "timeout_rate": timeout / episodes,
        "time_ratio_to_oracle_median": ratio,
        "time_ratio_to_oracle_p90": p90,
        "step_ms_median": step,
        "step_ms_p95": p95,
    }


SUMMARY = {
    "settings": {"scenarios": 50},
    "rows": ["oracle", "bc", "mystery"],
    "controllers": {
        "oracle": _row(50, 50, 0, 0, 1.0, 1.0, 0.06, 0.08),
        "bc": _row(3, 50, 40, 7, 3.301, None, 1.47, 1.79),
        "mystery": _row(0, 50, 0, 50, None, None, 0.5, 0.7),
    },
}


def test_rows_count_outcomes_and_format_the_ratios():
    lines = baselines_table(SUMMARY).splitlines()
    assert len(lines) == 2 + 3
    assert lines[2].startswith("| `oracle` | 50/50 | 0 | 0 | 1.00 / 1.00 | 0.06 / 0.08 | none")
    assert lines[3].startswith("| `bc` | 3/50 | 40 | 7 | 3.30 / - | 1.47 / 1.79 | 150 + 30 demos")
    assert lines[4] == "| `mystery` | 0/50 | 0 | 50 | - / - | 0.50 / 0.70 | - |"


def test_the_command_prints_one_table_per_summary(tmp_path, capsys):
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(SUMMARY))
    assert main([str(path), str(path)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("**50 scenarios**") == 2


def test_the_learning_table_shows_every_rule_measure_and_dashes_what_is_missing():
    from benchmarks.baselines_table import learning_table

    row = _row(20, 20, 0, 0, 1.564, 2.1, 40.0, 60.0) | {
        "lane_share_median": 0.403,
        "vessel_clearance_m_min": 0.61,
        "slow_zone_speed_p95_mps_median": 0.2345,
        "slow_zone_share_median": 0.81,
        "mouth_heading_err_deg_median": 3.25,
    }
    summary = {"rows": ["mpc-learned-route", "oracle"]}
    summary["controllers"] = {"mpc-learned-route": row, "oracle": _row(20, 20, 0, 0, 1, 1, 0, 0)}
    lines = learning_table(summary).splitlines()
    assert lines[0].count("|") == lines[1].count("|") == 9
    assert (
        lines[2]
        == "| `mpc-learned-route` | 20/20 | 1.56 / 2.10 | 40 % | 0.61 | 0.234 | 81 % | 3.2 |"
    )
    assert lines[3] == "| `oracle` | 20/20 | 1.00 / 1.00 | - | - | - | - | - |"
