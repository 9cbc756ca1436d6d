"""Tests of ``asvdock dock``: summary keys, figure, config files and one-line errors."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from asv.cli import main
from asv.vessel import CYBERSHIP_II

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
    "step_ms_median",
    "step_ms_p95",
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
    assert data["step_ms_median"] > data["solve_ms_median"]  # act() includes the solve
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


# ------------------------------------------------- the summary's definitions (benchmark's)
class _Constant:
    """A test controller: the same force at every step, optionally a reported solve time."""

    def __init__(self, tau, solve_ms=None):
        self.tau, self.solve_ms = np.asarray(tau, dtype=float), solve_ms

    def reset(self, scenario):
        pass

    def act(self, t, state):
        time.sleep(0.002)  # an act() time clearly unlike the reported solve time
        return self.tau.copy()

    def step_diagnostics(self):
        return {} if self.solve_ms is None else {"solve_ms": self.solve_ms}


@pytest.fixture()
def constant_controllers(monkeypatch):
    from asv import controllers

    tau_max = np.asarray(CYBERSHIP_II.tau_max)
    controllers.names()  # load the providers first, so ours are added, not replaced
    made = {
        "test-too-strong": lambda **_: _Constant([2 * tau_max[0], 0.0, 0.0]),
        "test-gentle": lambda **_: _Constant(0.25 * tau_max, solve_ms=5000.0),
    }
    for name, factory in made.items():
        monkeypatch.setitem(controllers._REGISTRY, name, factory)


def _dock(tmp_path, *argv) -> dict:
    out = tmp_path / "s.json"
    assert main(["dock", "--seed", "4", *argv, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_tau_limits_ok_judges_the_commanded_force_not_the_saturated_one(
    tmp_path, constant_controllers
):
    """The plant saturates what it applies, so only the commanded force can show a
    controller that asks for twice the surge limit."""
    data = _dock(tmp_path, "--controller", "test-too-strong", "--max-time", "0.5")
    assert data["steps"] == 5
    assert data["tau_limits_ok"] is False
    assert data["max_abs_tau"] == pytest.approx([2 * CYBERSHIP_II.tau_max[0], 0.0, 0.0])
    # Energy is of the APPLIED (saturated) force: 2 N held for 0.5 s.
    assert data["energy"] == pytest.approx(CYBERSHIP_II.tau_max[0] ** 2 * 0.5)
    gentle = _dock(tmp_path, "--controller", "test-gentle", "--max-time", "0.5")
    assert gentle["tau_limits_ok"] is True


def test_solve_ms_is_the_reported_solve_time_and_step_ms_the_act_time(
    tmp_path, constant_controllers
):
    data = _dock(tmp_path, "--controller", "test-gentle", "--max-time", "0.5")
    assert data["solve_ms_median"] == data["solve_ms_p95"] == data["solve_ms_max"] == 5000.0
    # The reported solve time is far above the 2 ms act() so a loaded machine cannot blur them.
    assert 2.0 <= data["step_ms_median"] <= data["step_ms_p95"] <= data["step_ms_max"] < 5000.0
    # A controller that reports no solve time: solve_ms is its act() time, as in the benchmark.
    data = _dock(tmp_path, "--controller", "test-too-strong", "--max-time", "0.5")
    assert data["solve_ms_median"] == data["step_ms_median"] >= 2.0


def test_dock_summary_agrees_with_the_benchmark_row_of_the_same_episode(tmp_path):
    """`dock --index I` and the benchmark's row for scenario I: the same metrics, by the same
    definitions (benchmarks.metrics), on the same episode (the expert is deterministic)."""
    from benchmarks.docking import BenchConfig, EpisodeJob, run_job

    config = BenchConfig(scenarios=1, oracle=False, max_time=4.0, disturbance="gusts")
    row = run_job(EpisodeJob(config, 0, "expert"))
    out = tmp_path / "s.json"
    argv = ["dock", "--index", "0", "--controller", "expert", "--max-time", "4"]
    assert main([*argv, "--disturbance", "gusts", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["seed"] == row.scenario_seed and data["steps"] == row.n_steps
    for key in ("energy", "min_clearance_m", "final_pos_err_m", "final_heading_err_deg"):
        assert data[key] == pytest.approx(getattr(row, key), rel=1e-12, abs=1e-12), key
    assert data["solver_failures"] == row.solver_failures
