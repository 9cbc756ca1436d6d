"""Tests of ``asvdock dock``: summary keys, figure, config files and one-line errors."""

from __future__ import annotations

import json

import pytest

from asv.cli import main

KEYS = {
    "outcome",
    "time_to_dock_s",
    "final_pos_err_m",
    "final_heading_err_deg",
    "energy",
    "steps",
    "solver_failures",
    "solve_ms_median",
    "solve_ms_p95",
    "parts_ms_median",
    "min_clearance_m",
    "max_abs_tau",
    "tau_limits_ok",
    "slack_max_m",
    "controller",
    "seed",
}


def test_dock_writes_summary_and_figure(tmp_path):
    out = tmp_path / "figs"
    summary = tmp_path / "s.json"
    argv = ["dock", "--seed", "5", "--controller", "mpc-handcrafted", "--max-time", "1.0"]
    assert main([*argv, "--json", str(summary), "--out", str(out)]) == 0
    data = json.loads(summary.read_text())
    assert KEYS <= set(data)
    assert data["outcome"] == "timeout" and data["time_to_dock_s"] is None
    assert data["steps"] == 10 and data["seed"] == 5 and data["tau_limits_ok"]
    assert data["energy"] >= 0 and data["solve_ms_p95"] >= data["solve_ms_median"] > 0
    assert (out / "dock_mpc-handcrafted_5.png").is_file()


def test_dock_learned_with_stand_in_model_and_map_panels(tmp_path):
    argv = ["dock", "--index", "0", "--controller", "mpc-learned", "--model", "handcrafted"]
    summary = tmp_path / "s.json"
    assert main([*argv, "--max-time", "1.2", "--json", str(summary), "--out", str(tmp_path)]) == 0
    data = json.loads(summary.read_text())
    assert set(data["parts_ms_median"]) >= {"features", "network", "value", "fit", "solve"}
    assert (tmp_path / f"dock_mpc-learned_{data['seed']}.png").is_file()


def test_dock_from_config_file(tmp_path):
    cfg = tmp_path / "mine.toml"
    cfg.write_text(
        'name = "mine"\n[mpc]\nhorizon = 10\n'
        '[[terms]]\nname = "goal_pose"\nweight = 1.0\n'
        '[[terms]]\nname = "effort"\nweight = 0.1\n'
    )
    summary = tmp_path / "s.json"
    argv = ["dock", "--seed", "2", "--controller", str(cfg), "--max-time", "0.5"]
    assert main([*argv, "--json", str(summary)]) == 0
    assert json.loads(summary.read_text())["controller"] == "mine"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controller", "mpc-nonsense"], "unknown controller"),
        (["--controller", "mpc-handcrafted", "--max-time", "0"], "--max-time"),
        (["--controller", "BAD"], "unknown cost term"),
    ],
)
def test_dock_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[terms]]\nname = "teleport"\nweight = 1.0\n')
    argv = [str(bad) if a == "BAD" else a for a in argv]
    assert main(["dock", "--seed", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
