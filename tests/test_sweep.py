"""``asvdock sweep``: the grid (file and options, bounded), the interval table against hand
computations, training as ``asvdock train`` does, resuming without redoing a finished row, and
the same rows on local Ray tasks. On a 3 + 2 demonstration dataset, one epoch per training."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from asv.cli import main
from asv.dataset import GenerationConfig, generate
from asv.errors import ConfigurationError
from asv.planner import PlannerConfig
from benchmarks import sweep_cli
from benchmarks.engines import LocalEngine
from irl import sweep
from irl.metrics import paired_difference
from irl.sweep import Grid, Setting, make_grid, read_grid, run_sweep, summarise, t_interval

T_975_2 = 4.302652729911275  # Student t quantile 0.975, 2 degrees of freedom (tables)
CODE = "test-code"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "ds"
    config = GenerationConfig(n_train=3, n_test=2, seed=4, planner=PlannerConfig(iterations=300))
    generate(out, config, workers=1, progress=False)
    return out


def _grid(seeds=(0, 1), reference="two-stage") -> Grid:
    settings = [Setting("two-stage"), Setting("env-only", variant="env-only")]
    return make_grid(settings, seeds, reference, epochs=1)


# ----------------------------------------------------------------------------- the grid
def test_the_cli_limits_are_the_modules(tmp_path):
    assert (sweep_cli.MAX_SETTINGS, sweep_cli.MAX_SEEDS) == (sweep.MAX_SETTINGS, sweep.MAX_SEEDS)


def test_a_grid_file_gives_named_settings_on_common_options(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(
        'seeds = 2\nreference = "env-only"\n[common]\ndemos = 150\nepochs = 2\n'
        "[settings.two-stage]\nrotate_velocity_p = 0.5\n"
        '[settings.env-only]\nvariant = "env-only"\nepochs = 3\n'
    )
    settings, seeds, reference = read_grid(path)
    assert [s.name for s in settings] == ["two-stage", "env-only"]
    assert settings[0] == Setting("two-stage", demos=150, epochs=2, rotate_velocity_p=0.5)
    assert settings[1] == Setting("env-only", variant="env-only", demos=150, epochs=3)
    assert seeds == [0, 1] and reference == "env-only"
    grid = make_grid(settings, seeds, reference, epochs=1)  # the command line's --epochs wins
    assert [s.epochs for s in grid.settings] == [1, 1]
    command = grid.settings[0].command(1)
    assert command == (
        "asvdock train --data DATA --out models/two-stage-seed1.pt --variant two-stage --seed 1 "
        "--epochs 1 --demos 150 --rotate-velocity-p 0.5"
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("seeds = 2\n", "needs a [settings.NAME] table"),
        ("colour = 1\n[settings.a]\n", "unknown key(s) ['colour']"),
        ("[settings.a]\nlearning_rate = 1\n", "unknown option(s) ['learning_rate']"),
        ('[settings.a]\nepochs = "4"\n', "epochs must be int"),
        ("[settings.a]\nepochs = 0\n", "epochs must be an integer from 1"),
        ("[settings.a]\ndrop_env_p = 1.5\n", "drop_env_p must be a probability"),
        ('[settings."../up"]\n', "setting name"),
        ("seeds = 101\n[settings.a]\n", "seeds = 101: a count from 1 to 100"),
        ("seeds = [1, 1]\n[settings.a]\n", None),  # refused by the Grid (seeds must differ)
        ("".join(f"[settings.s{i}]\n" for i in range(33)), "33 settings, at most 32"),
    ],
)
def test_a_bad_grid_file_is_one_line_before_any_work(tiny, tmp_path, capsys, text, message):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    argv = ["sweep", "--data", str(tiny), "--out", str(tmp_path / "out"), "--grid", str(path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("asvdock: error: "), err
    if message is not None:
        assert message in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--variants", "two-stage,no-such-net"], "setting no-such-net"),
        (["--reference", "linear"], "reference setting 'linear' is not in the grid"),
        (["--seeds", "101"], "--seeds"),
        (["--address", "auto"], "--address joins a Ray cluster"),
    ],
)
def test_bad_options_are_one_line(tiny, tmp_path, capsys, argv, message):
    base = ["sweep", "--data", str(tiny), "--out", str(tmp_path / "out")]
    assert main([*base, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_bad_dataset_is_one_line(tmp_path, capsys):
    (tmp_path / "ds").mkdir()
    assert main(["sweep", "--data", str(tmp_path / "ds"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "manifest.json" in err[0]


# ---------------------------------------------------------------------------- the table
def test_t_interval_matches_the_textbook():
    mean, low, high = t_interval([1.0, 2.0, 3.0])
    half = T_975_2 * 1.0 / math.sqrt(3)  # sample standard deviation 1
    assert mean == pytest.approx(2.0) and low == pytest.approx(2 - half)
    assert high == pytest.approx(2 + half)
    assert t_interval([5.0]) == (5.0, None, None)


def _row(name: str, seed: int, scores: list[float], demo_index: list[int]) -> dict:
    return {
        "setting": name,
        "seed": seed,
        "definition": "x",
        "scores": {s: list(scores) for s in sweep.SCORES},
        "demo_index": demo_index,
        "train_seconds": 1.0,
        "eval_seconds": 1.0,
    }


def test_the_summary_pairs_by_seed_and_sample():
    index = [0, 0, 1, 1, 2]
    ref = {0: [1.0, 1.0, 2.0, 2.0, 3.0], 1: [2.0, 2.0, 2.0, 2.0, 2.0], 2: [1.0] * 5}
    other = {s: [v + 0.1 * (s + 1) for v in ref[s]] for s in ref}  # +0.1, +0.2, +0.3
    rows = {("ref", s): _row("ref", s, ref[s], index) for s in ref}
    rows |= {("b", s): _row("b", s, other[s], index) for s in ref}
    grid = Grid((Setting("ref"), Setting("b")), (0, 1, 2), "ref")
    table = summarise(grid, rows)
    nll = table["settings"]["ref"]["nll_per_step"]
    assert nll["per_seed"] == pytest.approx([1.8, 2.0, 1.0])
    assert nll["mean"] == pytest.approx(1.6)
    diff = table["differences"]["b"]["modified_hausdorff_m"]
    assert diff["per_seed"] == pytest.approx([0.1, 0.2, 0.3])
    half = T_975_2 * 0.1 / math.sqrt(3)
    assert diff["mean"] == pytest.approx(0.2)
    assert diff["seeds"]["low"] == pytest.approx(0.2 - half)
    pooled = paired_difference(
        np.concatenate([other[s] for s in ref]),
        np.concatenate([ref[s] for s in ref]),
        np.tile(index, 3),
    )
    assert (diff["demos"]["low"], diff["demos"]["high"]) == pytest.approx(pooled[1:])
    assert "ref" not in table["differences"]
    assert "+0.200 (" in sweep.table_text(table)


def test_rows_scored_on_other_samples_are_refused():
    rows = {("ref", 0): _row("ref", 0, [1.0, 2.0], [0, 1])}
    rows[("b", 0)] = _row("b", 0, [1.0, 2.0], [0, 2])
    with pytest.raises(ConfigurationError, match="other test samples"):
        summarise(Grid((Setting("ref"), Setting("b")), (0,), "ref"), rows)


def test_the_store_drops_a_torn_last_line_and_names_a_malformed_one(tmp_path):
    path = tmp_path / "sweep.jsonl"
    settings, definitions = {"rollouts": 2}, {"ref": "x"}
    store = sweep.SweepStore(path, settings, CODE, definitions)
    store.append(_row("ref", 0, [1.0, 2.0], [0, 1]))
    with open(path, "a") as f:
        f.write('{"type": "row", "setting": "ref", "se')  # killed mid-write
    again = sweep.SweepStore(path, settings, CODE, definitions)
    assert list(again.rows) == [("ref", 0)] and path.read_text().endswith("}\n")
    assert sweep.SweepStore(path, settings, CODE, {"ref": "changed"}).rows == {}
    with open(path, "a") as f:
        f.write(json.dumps(_row("ref", 1, [1.0, float("nan")], [0, 1])) + "\n")
    with pytest.raises(ConfigurationError, match=r"sweep.jsonl:3: malformed row .*finite"):
        sweep.SweepStore(path, settings, CODE, definitions)


# ------------------------------------------------------------------------------ running
class _StopAfter:
    """A local engine that is interrupted (as by Ctrl-C) after ``n`` results; records jobs."""

    def __init__(self, n: int | None) -> None:
        self.n, self.ran, self.workers = n, [], 1
        self._engine = LocalEngine(1)

    def run(self, fn, jobs, on_result):
        if self.n == 0:
            raise KeyboardInterrupt

        def take(index, result):
            self.ran.append((jobs[index].setting.name, jobs[index].seed))
            on_result(index, result)
            if self.n is not None and len(self.ran) >= self.n:
                raise KeyboardInterrupt

        with self._engine:
            self._engine.run(fn, jobs, take)


@pytest.mark.slow
def test_a_resumed_sweep_redoes_nothing_that_finished(tiny, tmp_path):
    grid = _grid()
    first = _StopAfter(2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(grid, tiny, tmp_path, first, CODE, rollouts=2)
    assert first.ran == [("two-stage", 0), ("two-stage", 1)]
    kept = (tmp_path / "models" / "two-stage-seed0.pt").stat().st_mtime_ns
    again = _StopAfter(None)
    result = run_sweep(grid, tiny, tmp_path, again, CODE, rollouts=2)
    assert again.ran == [("env-only", 0), ("env-only", 1)]
    assert (result.ran, result.resumed) == (2, 2)
    assert (tmp_path / "models" / "two-stage-seed0.pt").stat().st_mtime_ns == kept
    lines = (tmp_path / "sweep.jsonl").read_text().splitlines()
    assert len(lines) == 5  # the header and four rows, each written once
    table = result.summary
    assert set(table["settings"]) == {"two-stage", "env-only"}
    assert table["differences"]["env-only"]["nll_per_step"]["seeds"]["low"] is not None
    assert (tmp_path / "table.md").read_text() == sweep.table_text(table)
    # A third run has nothing to do; a changed setting reruns only its own rows.
    idle = _StopAfter(None)
    assert run_sweep(grid, tiny, tmp_path, idle, CODE, rollouts=2).ran == 0 and idle.ran == []
    changed = make_grid(
        [Setting("two-stage"), Setting("env-only", variant="env-only", drop_env_p=0.0)],
        (0, 1),
        epochs=1,
    )
    rerun = _StopAfter(None)
    run_sweep(changed, tiny, tmp_path, rerun, CODE, rollouts=2)
    assert rerun.ran == [("env-only", 0), ("env-only", 1)]
    # Other code: the rows are moved aside, not mixed with new ones.
    other = _StopAfter(0)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(grid, tiny, tmp_path, other, "other-code", rollouts=2)
    assert (tmp_path / f"sweep.{CODE}.jsonl").is_file()


def test_a_sweep_trains_as_asvdock_train_does(tiny, tmp_path, capsys):
    out = tmp_path / "sw"
    argv = ["sweep", "--data", str(tiny), "--out", str(out), "--variants", "two-stage"]
    argv += ["--seeds", "2", "--epochs", "1", "--rollouts", "2", "--no-progress"]
    assert main([*argv, "--json", str(tmp_path / "s.json")]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["run"]["ran"] == 2 and summary["table"]["differences"] == {}
    alone = tmp_path / "alone.pt"
    train = ["train", "--data", str(tiny), "--out", str(alone), "--seed", "1", "--epochs", "1"]
    assert main([*train, "--threads", "1", "--no-progress"]) == 0
    a = torch.load(out / "models" / "two-stage-seed1.pt", weights_only=True)["state_dict"]
    b = torch.load(alone, weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # The same command again: nothing runs; other evaluation settings are refused.
    assert main(argv) == 0
    assert "0 trainings run, 2 resumed" in capsys.readouterr().out
    assert main([*argv[:-3], "--rollouts", "3"]) == 2
    assert "holds sweep results of other settings (rollouts: 2 -> 3)" in capsys.readouterr().err


def test_a_results_file_that_is_not_a_sweeps_is_left_alone(tiny, tmp_path, capsys):
    (tmp_path / "sweep.jsonl").write_text('{"magic": "something-else"}\n')
    argv = ["sweep", "--data", str(tiny), "--out", str(tmp_path), "--seeds", "1"]
    assert main(argv) == 2
    assert "not a sweep results file" in capsys.readouterr().err
    assert (tmp_path / "sweep.jsonl").read_text() == '{"magic": "something-else"}\n'


@pytest.mark.slow
@pytest.mark.acceptance  # a minute of its own: CI runs it (make test-acceptance)
def test_on_local_ray_two_settings_by_three_seeds_give_the_table(tiny, tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    argv = ["sweep", "--data", str(tiny), "--out", str(out), "--engine", "ray", "--workers", "2"]
    argv += ["--seeds", "3", "--epochs", "1", "--rollouts", "2", "--no-progress"]
    assert main([*argv, "--json", str(tmp_path / "r.json")]) == 0
    printed = capsys.readouterr().out
    assert "Paired differences from two-stage" in printed and "6 trainings run" in printed
    table = json.loads((tmp_path / "r.json").read_text())["table"]
    for name in ("two-stage", "env-only"):
        cell = table["settings"][name]["modified_hausdorff_m"]
        assert len(cell["per_seed"]) == 3 and cell["low"] <= cell["mean"] <= cell["high"]
    # The same row as a job run in this process (same seed, same samples, one thread).
    rows = [json.loads(line) for line in (out / "sweep.jsonl").read_text().splitlines()[1:]]
    ray_row = next(r for r in rows if (r["setting"], r["seed"]) == ("env-only", 2))
    setting = Setting("env-only", "env-only", epochs=1)
    here = sweep.run_job(sweep.SweepJob(str(tiny), setting, 2, None, 2, 1))
    assert here["scores"] == ray_row["scores"]
