"""The robustness suite: a matrix of plant conditions x controllers on the same scenarios.

``asvdock bench --suite robustness`` runs every controller of the benchmark (the expert always)
under every condition of :data:`asv.conditions.ROBUSTNESS` (plus those of ``--conditions
FILE``), on the same scenarios of the split. Each condition is one ordinary benchmark
configuration (:class:`benchmarks.config.BenchConfig` with ``condition`` set), so its episodes
are exactly the rows ``asvdock bench`` would record for that plant.

Results: one results file per condition, ``OUT/<condition>/episodes.jsonl``, each with the
header, resume and stale-code rules of :class:`benchmarks.store.EpisodeStore` (the condition's
fields are part of each row's definition, so changing a condition's values reruns that
condition's episodes only, and adding a condition runs only the new one). One lock
(``OUT/.lock``) and one engine serve the whole matrix: first the expert of every (condition,
scenario), then every other row, so the workers stay busy across conditions. The report
(:func:`summarise_suite`, :func:`write_suite_outputs`) is one summary, one table of every
(condition, controller) cell, a heat map and every failure with its scenario and condition.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asv.atomic import check_output_dir
from asv.conditions import Condition, check_distinct
from asv.errors import ConfigurationError
from benchmarks.config import BenchConfig
from benchmarks.definitions import row_definitions
from benchmarks.docking import EpisodeJob, _row, check_controllers, run_job
from benchmarks.engines import make_engine
from benchmarks.records import EXPERT, SCHEMA_VERSION, EpisodeRecord
from benchmarks.report import (
    EPISODE_COLUMNS,
    controller_summary,
    fmt_cell,
    outcome_rate_cells,
    run_info,
    time_ratios,
)
from benchmarks.settings import QUICK_SCENARIOS, SUITE_SCENARIOS  # noqa: F401 (re-exported)
from benchmarks.store import EpisodeStore, code_fingerprint, results_lock


@dataclass(frozen=True)
class SuiteConfig:
    """A suite: its conditions and the benchmark settings every condition shares.

    ``bench`` gives the scenarios, seed, split, controllers, oracle, model and time limit; its
    ``disturbance`` and ``condition`` are not used (each condition replaces them).
    """

    conditions: tuple[Condition, ...]
    bench: BenchConfig
    name: str = "robustness"

    def __post_init__(self) -> None:
        if not self.conditions:
            raise ConfigurationError("a suite needs at least one condition")
        for c in self.conditions:
            if not isinstance(c, Condition):
                raise ConfigurationError(f"suite conditions must be Conditions, got {c!r}")
        check_distinct(self.conditions, f"suite {self.name!r}")

    def config_of(self, condition: Condition) -> BenchConfig:
        """The benchmark configuration of one condition."""
        return dataclasses.replace(self.bench, condition=condition)

    @property
    def rows(self) -> tuple[str, ...]:
        return self.bench.rows


@dataclass(frozen=True)
class SuiteResult:
    """Records per condition (in (scenario, row) order) and how this invocation went."""

    records: dict[str, tuple[EpisodeRecord, ...]]
    resumed: int
    ran: int
    rerun_stale: int  # of those run, episodes stored before under another definition
    wall_time_s: float
    code: str
    moved_stale_to: tuple[str, ...]
    engine: str
    workers: int


def _run_locked(config: SuiteConfig, out: Path, engine, progress: bool, fresh: bool):
    from tqdm import tqdm

    start = time.perf_counter()
    code = code_fingerprint()
    configs = {c.name: config.config_of(c) for c in config.conditions}
    definitions = {name: row_definitions(cfg) for name, cfg in configs.items()}
    stores = {
        name: EpisodeStore(
            out / name / "episodes.jsonl", cfg.result_settings(), code, fresh, definitions[name]
        )
        for name, cfg in configs.items()
    }
    n = config.bench.scenarios
    wanted = [(name, i, row) for name in configs for i in range(n) for row in config.rows]
    pending = [(c, i, row) for c, i, row in wanted if (i, row) not in stores[c].records]
    bar = tqdm(
        total=len(wanted),
        initial=len(wanted) - len(pending),
        desc="suite episodes",
        unit="ep",
        disable=not progress,
        file=sys.stderr,
    )

    def run(jobs: list[EpisodeJob]) -> None:
        def done(index: int, result) -> None:
            job = jobs[index]
            name = job.config.condition.name
            row = _row(job, result)
            definition = definitions[name][row.controller]
            stores[name].append(dataclasses.replace(row, definition=definition))
            bar.update()

        if jobs:
            engine.run(run_job, jobs, done)

    try:
        with contextlib.nullcontext() if not pending else engine:
            run([EpisodeJob(configs[c], i, row) for c, i, row in pending if row == EXPERT])
            others = []
            for c, i, row in pending:
                if row == EXPERT:
                    continue
                expert = stores[c].records.get((i, EXPERT))
                others.append(
                    EpisodeJob(
                        configs[c],
                        i,
                        row,
                        # A cut-off expert path is no reference: no similarity metrics.
                        expert_trace=None
                        if expert is None or expert.status != "docked"
                        else expert.trace,
                    )
                )
            run(others)
    finally:
        bar.close()
    records = {
        name: tuple(stores[name].records[(i, row)] for i in range(n) for row in config.rows)
        for name in configs
    }
    return SuiteResult(
        records=records,
        resumed=len(wanted) - len(pending),
        rerun_stale=sum(
            len(stores[c].stale & {(i, r) for c2, i, r in pending if c2 == c}) for c in stores
        ),
        ran=len(pending),
        wall_time_s=time.perf_counter() - start,
        code=code,
        moved_stale_to=tuple(str(s.moved_stale_to) for s in stores.values() if s.moved_stale_to),
        engine=engine.name,
        workers=engine.workers,
    )


def run_suite(
    config: SuiteConfig,
    out_dir: str | Path = "out/suite",
    workers: int = 1,
    progress: bool = True,
    fresh: bool = False,
    figures: bool = True,
    engine: str = "local",
    address: str | None = None,
) -> dict:
    """Run (or resume) the suite, then write its summary, CSV, report and heat map.

    Parameters as :func:`benchmarks.docking.run_benchmark`; returns the summary (also
    ``OUT/summary.json``, keys in docs/benchmark.md).

    Raises
    ------
    ConfigurationError
        As :func:`benchmarks.docking.run_episodes`, for any condition's results file.
    """
    runner = make_engine(engine, workers, address)
    check_output_dir(out_dir, "--out")
    check_controllers(config.bench)
    out = Path(out_dir)
    with results_lock(out):
        result = _run_locked(config, out, runner, progress, fresh)
        summary = summarise_suite(result.records, config)
        summary["run"] = run_info(result, list(result.moved_stale_to))
        write_suite_outputs(out, summary, figures=figures)
    return summary


# ------------------------------------------------------------------------------- summary
def _max_or_none(values) -> float | None:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return max(finite) if finite else None


def summarise_suite(records: dict[str, Sequence[EpisodeRecord]], config: SuiteConfig) -> dict:
    """The suite's summary: one block per (condition, controller) cell, every episode with its
    condition, every failure. Cells hold the benchmark's per-controller keys
    (:data:`benchmarks.report.CONTROLLER_KEYS`) and ``final_pos_err_m_max`` (over all its
    episodes, docked or not)."""
    rows = list(config.rows)
    cells, episodes, failures = {}, [], []
    for condition in config.conditions:
        recs = records[condition.name]
        ratios = time_ratios(recs)
        cells[condition.name] = {}
        for name in rows:
            mine = [r for r in recs if r.controller == name]
            block = controller_summary(mine, ratios)
            block["final_pos_err_m_max"] = _max_or_none(r.final_pos_err_m for r in mine)
            cells[condition.name][name] = block
        for r in recs:
            row = r.scalars()
            row["time_ratio_to_oracle"] = ratios.get(r.key)
            episodes.append(
                {"condition": condition.name, **{k: row.get(k) for k in EPISODE_COLUMNS}}
            )
            if r.status != "docked":
                failures.append(
                    {
                        "condition": condition.name,
                        "controller": r.controller,
                        "scenario": r.scenario,
                        "scenario_seed": r.scenario_seed,
                        "outcome": r.outcome,
                        "final_pos_err_m": r.final_pos_err_m,
                        "longest_stall_s": r.longest_stall_s,
                        "message": r.message,
                    }
                )
    b = config.bench
    return {
        "schema_version": SCHEMA_VERSION,
        "suite": config.name,
        "settings": {
            "scenarios": b.scenarios,
            "seed": b.seed,
            "split": b.split,
            "model": b.model,
            "max_time": b.max_time,
            "dt": b.dt,
            "sample_dt": b.sample_dt,
            "oracle": b.oracle,
        },
        "conditions": [
            {**dataclasses.asdict(c), "description": c.describe()} for c in config.conditions
        ],
        "rows": rows,
        "cells": cells,
        "episodes": episodes,
        "failures": failures,
    }


def suite_table(summary: dict) -> str:
    """The markdown table of every (condition, controller) cell."""
    head = (
        "| condition | controller | docked | success | collision | timeout | error "
        "| time to dock (s) | pos err median (m) | pos err max (m) | heading err (deg) "
        "| min clearance (m) | longest stall (s) | solve ms median |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for condition in summary["conditions"]:
        for name in summary["rows"]:
            s = summary["cells"][condition["name"]][name]
            cells = [
                condition["name"],
                name,
                f"{s['docked']}/{s['episodes']}",
                *outcome_rate_cells(s),
                fmt_cell(s["time_to_dock_s_median"], 1),
                fmt_cell(s["final_pos_err_m_median"], 3),
                fmt_cell(s["final_pos_err_m_max"], 3),
                fmt_cell(s["final_heading_err_deg_median"], 2),
                fmt_cell(s["min_clearance_m_min"], 2),
                fmt_cell(s["longest_stall_s_max"], 1),
                fmt_cell(s["solve_ms_median"], 2),
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------- outputs
def plot_heatmap(out: Path, summary: dict) -> Path:
    """heatmap.png: success rate per (condition, controller) cell, the cell's worst final
    position error and longest stall as text."""
    import matplotlib.pyplot as plt

    from asv.plotting import save_figure

    names = [c["name"] for c in summary["conditions"]]
    rows = summary["rows"]
    rate = np.array(
        [
            [
                np.nan
                if summary["cells"][c][r]["success_rate"] is None
                else summary["cells"][c][r]["success_rate"]
                for r in rows
            ]
            for c in names
        ]
    )
    fig, ax = plt.subplots(
        figsize=(2.2 + 2.0 * len(rows), 1.2 + 0.55 * len(names)), constrained_layout=True
    )
    image = ax.imshow(rate, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i, c in enumerate(names):
        for j, r in enumerate(rows):
            s = summary["cells"][c][r]
            err, stall = s["final_pos_err_m_max"], s["longest_stall_s_max"]
            text = (
                f"{s['docked']}/{s['episodes']}\nworst err {fmt_cell(err, 2)} m, "
                f"stall {fmt_cell(stall, 0)} s"
            )
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(rows)), rows)
    ax.set_yticks(range(len(names)), names)
    ax.set_title(
        f"{summary['suite']}: success rate over {summary['settings']['scenarios']} scenarios",
        fontsize=9,
    )
    fig.colorbar(image, ax=ax, label="success rate", shrink=0.8)
    path = out / "heatmap.png"
    save_figure(fig, path, dpi=110)
    return path


def write_suite_report(path: Path, summary: dict, figures: Sequence[Path]) -> None:
    """report.md: run details, the conditions, the table, the heat map, every failure."""
    s, run = summary["settings"], summary.get("run", {})
    lines = [
        f"# Robustness suite `{summary['suite']}`",
        "",
        f"{run.get('date', '')} on {run.get('cpu', '?')} ({run.get('cpus', '?')} CPUs), "
        f"{run.get('workers', '?')} worker(s); {s['scenarios']} scenarios of the {s['split']} "
        f"split (seed {s['seed']}) per condition, model {s['model'] or 'shipped default'}, "
        f"time limit {s['max_time']:g} s. {run.get('episodes_run', '?')} episodes run now, "
        f"{run.get('episodes_resumed', 0)} resumed; episodes took "
        f"{run.get('episodes_wall_time_s', float('nan')):.0f} s.",
        "",
        "## Conditions",
        "",
        *[f"- `{c['name']}`: {c['description']}" for c in summary["conditions"]],
        "",
        "## Results",
        "",
        "Rates over all episodes of a cell; medians over its docked episodes; pos err max, "
        "min clearance and longest stall over all its episodes.",
        "",
        suite_table(summary),
        "",
    ]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    lines += ["", "## Episodes that did not dock", ""]
    if summary["failures"]:
        for f in summary["failures"]:
            err = fmt_cell(f["final_pos_err_m"], 3)
            lines.append(
                f"- {f['condition']} / {f['controller']} / scenario {f['scenario']} (seed "
                f"{f['scenario_seed']}): {f['outcome']}, final pos err {err} m, longest stall "
                f"{fmt_cell(f['longest_stall_s'], 1)} s"
                + (f" ({f['message']})" if f["message"] else "")
            )
    else:
        lines.append("None.")
    path.write_text("\n".join(lines) + "\n")


def write_suite_outputs(out: Path, summary: dict, figures: bool = True) -> None:
    """Write summary.json, episodes.csv (with a condition column), report.md and heatmap.png."""
    import csv

    from asv.cli import write_json

    written: list[Path] = []
    if figures:
        import matplotlib

        matplotlib.use("Agg")
        written.append(plot_heatmap(out, summary))
    summary["files"] = {
        "episodes_jsonl": [str(out / c["name"] / "episodes.jsonl") for c in summary["conditions"]],
        "episodes_csv": str(out / "episodes.csv"),
        "summary_json": str(out / "summary.json"),
        "report_md": str(out / "report.md"),
        "figures": [str(p) for p in written],
    }
    columns = ("condition", *EPISODE_COLUMNS)
    with open(out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in summary["episodes"]:
            writer.writerow({k: "" if row[k] is None else row[k] for k in columns})
    write_suite_report(out / "report.md", summary, written)
    write_json(str(out / "summary.json"), summary)
