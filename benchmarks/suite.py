"""Suites: a matrix of plant conditions (and harbour families) x controllers.

``asvdock bench --suite robustness`` runs every controller of the benchmark (the expert always)
under every condition of :data:`asv.conditions.ROBUSTNESS` (plus those of ``--conditions
FILE``), on the same scenarios of the split of one family (``--family``). ``asvdock bench
--suite generalisation`` runs them under every condition of
:data:`asv.conditions.GENERALISATION` on the scenarios of each harbour family of
:data:`benchmarks.settings.SUITE_FAMILIES`. Each cell of the matrix (:class:`Cell`: a condition,
and a family or None for the benchmark's own) is one ordinary benchmark configuration
(:class:`benchmarks.config.BenchConfig` with ``condition`` and ``family`` set), so its episodes
are exactly the rows ``asvdock bench`` would record for that harbour family and plant.

Results: one results file per cell, ``OUT/<condition>/episodes.jsonl`` (a suite without
families) or ``OUT/<family>/<condition>/episodes.jsonl``, each with the header, resume and
stale-code rules of :class:`benchmarks.store.EpisodeStore` (the condition's fields are part of
each row's definition and the family of the header's settings, so changing a condition's values
reruns that condition's episodes only, and adding a condition runs only the new one). One lock
(``OUT/.lock``) and one engine serve the whole matrix: first the expert of every (cell,
scenario), then every other row, so the workers stay busy across cells. The report
(:func:`summarise_suite`, :func:`write_suite_outputs`) is one summary, one table of every
(cell, controller), the success rates with 95 % Wilson intervals per cell and per controller,
the worst cells (:mod:`benchmarks.suite_stats`), a heat map and every failure with its scenario
and cell.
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
from benchmarks.suite_stats import overall_by_controller, success_stats, worst_cells


@dataclass(frozen=True)
class Cell:
    """One cell of a suite's matrix: a plant condition, on the scenarios of a harbour family.

    ``family`` None: the suite's benchmark family (``SuiteConfig.bench.family``), and the
    cell is named after its condition alone, as in the robustness suite.
    """

    condition: Condition
    family: str | None = None

    @property
    def name(self) -> str:
        """``<condition>`` or ``<family>/<condition>``: the key of the cell in the summary and
        its results directory under ``OUT``."""
        if self.family is None:
            return self.condition.name
        return f"{self.family}/{self.condition.name}"


@dataclass(frozen=True)
class SuiteConfig:
    """A suite: its conditions, its families and the benchmark settings every cell shares.

    ``bench`` gives the scenarios, seed, split, controllers, oracle, model and time limit; its
    ``disturbance`` and ``condition`` are not used (each cell replaces them). ``families``
    empty: one cell per condition, on ``bench.family``'s scenarios (results
    ``OUT/<condition>/``); else one cell per (family, condition), family first (results
    ``OUT/<family>/<condition>/``), and each cell's family replaces ``bench.family`` (a
    ``bench.harbour`` is refused). ``max_time``: every cell's episode time limit (s); None:
    ``bench.max_time`` without families, each family's own default
    (:func:`asv.families.episode_time_limit`: 150 s paper, 300 s varied) with them.

    Raises
    ------
    ConfigurationError
        No condition, two of one name, an unknown or repeated family, families with a
        ``bench.harbour``, or a cell whose benchmark configuration is refused.
    """

    conditions: tuple[Condition, ...]
    bench: BenchConfig
    name: str = "robustness"
    families: tuple[str, ...] = ()
    max_time: float | None = None

    def __post_init__(self) -> None:
        if not self.conditions:
            raise ConfigurationError("a suite needs at least one condition")
        for c in self.conditions:
            if not isinstance(c, Condition):
                raise ConfigurationError(f"suite conditions must be Conditions, got {c!r}")
        check_distinct(self.conditions, f"suite {self.name!r}")
        self._check_families()
        for cell in self.cells:
            self.config_of(cell)  # BenchConfig checks the family and the time limit

    def _check_families(self) -> None:
        from asv.families import FAMILIES

        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown or len(set(self.families)) != len(self.families):
            raise ConfigurationError(
                f"suite {self.name!r}: families {list(self.families)} must be distinct names "
                f"of {', '.join(FAMILIES)}"
            )
        if self.families and self.bench.harbour is not None:
            raise ConfigurationError(
                f"suite {self.name!r} sets the harbour family per cell: no --harbour"
            )

    @property
    def cells(self) -> tuple[Cell, ...]:
        """Every cell in table order: each condition, or each family x each condition."""
        if not self.families:
            return tuple(Cell(c) for c in self.conditions)
        return tuple(Cell(c, f) for f in self.families for c in self.conditions)

    def config_of(self, cell: Cell | Condition) -> BenchConfig:
        """The benchmark configuration of one cell (a condition: the cell without a family)."""
        if isinstance(cell, Condition):
            cell = Cell(cell)
        changes: dict = {"condition": cell.condition}
        if cell.condition.traffic:  # a harbour condition: the vessels drawn into each scenario
            changes["traffic"] = cell.condition.traffic
        if cell.family is not None:
            from asv.families import episode_time_limit

            changes["family"] = cell.family
            changes["max_time"] = episode_time_limit(cell.family)
        if self.max_time is not None:
            changes["max_time"] = self.max_time
        return dataclasses.replace(self.bench, **changes)

    @property
    def rows(self) -> tuple[str, ...]:
        return self.bench.rows


@dataclass(frozen=True)
class SuiteResult:
    """Records per cell name (in (scenario, row) order) and how this invocation went."""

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
    configs = {cell.name: config.config_of(cell) for cell in config.cells}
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

    def run(named: list[tuple[str, EpisodeJob]]) -> None:
        def done(index: int, result) -> None:
            name, job = named[index]
            row = _row(job, result)
            definition = definitions[name][row.controller]
            stores[name].append(dataclasses.replace(row, definition=definition))
            bar.update()

        if named:
            engine.run(run_job, [job for _, job in named], done)

    try:
        with contextlib.nullcontext() if not pending else engine:
            run([(c, EpisodeJob(configs[c], i, row)) for c, i, row in pending if row == EXPERT])
            others = []
            for c, i, row in pending:
                if row == EXPERT:
                    continue
                expert = stores[c].records.get((i, EXPERT))
                # A cut-off expert path is no reference: no similarity metrics.
                trace = None if expert is None or expert.status != "docked" else expert.trace
                others.append((c, EpisodeJob(configs[c], i, row, expert_trace=trace)))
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
        As :func:`benchmarks.docking.run_episodes`, for any cell's results file.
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


def _where(config: SuiteConfig, cell: Cell) -> dict:
    """The keys that place a row of ``episodes`` or ``failures``: its family (a suite with
    families only) and its condition."""
    family = {"family": cell.family} if config.families else {}
    return {**family, "condition": cell.condition.name}


def _failure(where: dict, r: EpisodeRecord) -> dict:
    return {
        **where,
        "controller": r.controller,
        "scenario": r.scenario,
        "scenario_seed": r.scenario_seed,
        "outcome": r.outcome,
        "final_pos_err_m": r.final_pos_err_m,
        "longest_stall_s": r.longest_stall_s,
        "message": r.message,
    }


def _settings(config: SuiteConfig) -> dict:
    """The summary's ``settings``; with families, ``max_time`` is one number when every
    family's time limit is the same, else ``{family: limit}``."""
    b = config.bench
    max_time: float | dict = b.max_time
    if config.families:
        limits = {
            f: config.config_of(Cell(config.conditions[0], f)).max_time for f in config.families
        }
        max_time = limits if len(set(limits.values())) > 1 else next(iter(limits.values()))
    return {
        "scenarios": b.scenarios,
        "seed": b.seed,
        "split": b.split,
        "model": b.model,
        "max_time": max_time,
        "dt": b.dt,
        "sample_dt": b.sample_dt,
        "oracle": b.oracle,
    }


def _grid_where(summary: dict, entry: dict) -> dict:
    """:func:`_where` of a ``summary['grid']`` entry."""
    family = {"family": entry["family"]} if summary["families"] else {}
    return {**family, "condition": entry["condition"]}


def _worst(summary: dict) -> list[dict]:
    """The summary's ``worst_cells``: :func:`benchmarks.suite_stats.worst_cells` of every
    (cell, controller) of ``summary['grid']``, each with the cell's name, family (with
    families), condition, controller and success statistics."""
    keys = ("episodes", "docked", "success_rate", "success_ci95", "collisions")
    entries = []
    for entry in summary["grid"]:
        for name in summary["rows"]:
            s = summary["cells"][entry["name"]][name]
            entries.append(
                {
                    "cell": entry["name"],
                    **_grid_where(summary, entry),
                    "controller": name,
                    **{k: s[k] for k in keys},
                }
            )
    return worst_cells(entries)


def summarise_suite(records: dict[str, Sequence[EpisodeRecord]], config: SuiteConfig) -> dict:
    """The suite's summary: one block per (cell, controller), every episode with its cell,
    every failure, per-controller success over all cells and the worst cells.

    Cells hold the benchmark's per-controller keys (:data:`benchmarks.report.CONTROLLER_KEYS`),
    ``final_pos_err_m_max`` (over all its episodes, docked or not), ``success_ci95`` (the 95 %
    Wilson interval of ``success_rate``) and ``collisions`` (a count)."""
    rows = list(config.rows)
    cells, episodes, failures = {}, [], []
    for cell in config.cells:
        recs, where = records[cell.name], _where(config, cell)
        ratios = time_ratios(recs)
        cells[cell.name] = {}
        for name in rows:
            mine = [r for r in recs if r.controller == name]
            block = controller_summary(mine, ratios)
            block["final_pos_err_m_max"] = _max_or_none(r.final_pos_err_m for r in mine)
            stats = success_stats(mine)
            block.update(success_ci95=stats["success_ci95"], collisions=stats["collisions"])
            cells[cell.name][name] = block
        for r in recs:
            row = r.scalars()
            row["time_ratio_to_oracle"] = ratios.get(r.key)
            episodes.append({**where, **{k: row.get(k) for k in EPISODE_COLUMNS}})
            if r.status != "docked":
                failures.append(_failure(where, r))
    summary = {
        "schema_version": SCHEMA_VERSION,
        "suite": config.name,
        "settings": _settings(config),
        "conditions": [
            {**dataclasses.asdict(c), "description": c.describe()} for c in config.conditions
        ],
        "families": list(config.families),
        "grid": [
            {
                "name": cell.name,
                "family": config.config_of(cell).family,
                "condition": cell.condition.name,
            }
            for cell in config.cells
        ],
        "rows": rows,
        "cells": cells,
        "overall": overall_by_controller((records[c.name] for c in config.cells), rows),
        "episodes": episodes,
        "failures": failures,
    }
    summary["worst_cells"] = _worst(summary)
    return summary


def _lead(summary: dict) -> tuple[str, ...]:
    """The columns that name a cell: family and condition (with families) or condition."""
    return ("family", "condition") if summary["families"] else ("condition",)


def suite_table(summary: dict) -> str:
    """The markdown table of every (cell, controller): its condition (and family first, in a
    suite with families) and controller, then the cell's outcomes and metrics."""
    lead = _lead(summary)
    head = (
        f"| {' | '.join(lead)} | controller | docked | success | collision | timeout | error "
        "| time to dock (s) | pos err median (m) | pos err max (m) | heading err (deg) "
        "| min clearance (m) | longest stall (s) | solve ms median |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for entry in summary["grid"]:
        for name in summary["rows"]:
            s = summary["cells"][entry["name"]][name]
            cells = [
                *(entry[k] for k in lead),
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


def _interval(stats: dict) -> str:
    """``[lo, hi] %`` of a block's ``success_ci95`` (``-`` for none)."""
    ci = stats["success_ci95"]
    return "-" if ci is None else f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}] %"


def _success_cells(stats: dict) -> list[str]:
    """Docked, success, its 95 % interval and collisions of a block, as table cells."""
    return [
        f"{stats['docked']}/{stats['episodes']}",
        fmt_cell(stats["success_rate"], percent=True),
        _interval(stats),
        str(stats["collisions"]),
    ]


def success_table(summary: dict) -> str:
    """The markdown table of every (cell, controller)'s success with its 95 % Wilson
    interval and collisions."""
    lead = _lead(summary)
    head = f"| {' | '.join(lead)} | controller | docked | success | 95 % interval | collisions |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for entry in summary["grid"]:
        for name in summary["rows"]:
            stats = summary["cells"][entry["name"]][name]
            lead_cells = [entry[k] for k in lead]
            lines.append("| " + " | ".join([*lead_cells, name, *_success_cells(stats)]) + " |")
    return "\n".join(lines)


def overall_table(summary: dict) -> str:
    """The markdown table of every controller's success over all its episodes."""
    head = "| controller | docked | success | 95 % interval | collisions |"
    lines = [head, "|---|---|---|---|---|"]
    for name in summary["rows"]:
        lines.append("| " + " | ".join([name, *_success_cells(summary["overall"][name])]) + " |")
    return "\n".join(lines)


def worst_lines(summary: dict) -> list[str]:
    """One markdown line per entry of ``summary['worst_cells']``, worst first."""
    return [
        f"{k}. {w['cell']} / {w['controller']}: {w['docked']}/{w['episodes']} docked "
        f"({fmt_cell(w['success_rate'], percent=True)}, 95 % interval {_interval(w)}), "
        f"{w['collisions']} collision(s)"
        for k, w in enumerate(summary["worst_cells"], start=1)
    ]


# ------------------------------------------------------------------------------- outputs
def plot_heatmap(out: Path, summary: dict) -> Path:
    """heatmap.png: success rate per (cell, controller), the cell's worst final position
    error and longest stall as text; one row per cell."""
    import matplotlib.pyplot as plt

    from asv.plotting import save_figure

    names = [g["name"] for g in summary["grid"]]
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


def _time_limit(max_time: float | dict) -> str:
    """``150 s``, or ``150 s (paper), 300 s (varied)`` for per-family limits."""
    if isinstance(max_time, dict):
        return ", ".join(f"{t:g} s ({family})" for family, t in max_time.items())
    return f"{max_time:g} s"


def _report_head(summary: dict) -> list[str]:
    """report.md's title, run details and conditions (and families)."""
    s, run = summary["settings"], summary.get("run", {})
    families = summary["families"]
    kind = "Generalisation" if families else "Robustness"
    where = f"per (family, condition) cell, families {', '.join(families)}" if families else ""
    return [
        f"# {kind} suite `{summary['suite']}`",
        "",
        f"{run.get('date', '')} on {run.get('cpu', '?')} ({run.get('cpus', '?')} CPUs), "
        f"{run.get('workers', '?')} worker(s); {s['scenarios']} scenarios of the {s['split']} "
        f"split (seed {s['seed']}) {where or 'per condition'}, model "
        f"{s['model'] or 'shipped default'}, time limit {_time_limit(s['max_time'])}. "
        f"{run.get('episodes_run', '?')} episodes run now, "
        f"{run.get('episodes_resumed', 0)} resumed; episodes took "
        f"{run.get('episodes_wall_time_s', float('nan')):.0f} s.",
        "",
        "## Conditions",
        "",
        *[f"- `{c['name']}`: {c['description']}" for c in summary["conditions"]],
        "",
    ]


def _failure_lines(summary: dict) -> list[str]:
    """report.md's list of every episode that did not dock (``None.`` if none)."""
    lines = []
    for f in summary["failures"]:
        err = fmt_cell(f["final_pos_err_m"], 3)
        cell = f"{f['family']}/{f['condition']}" if "family" in f else f["condition"]
        lines.append(
            f"- {cell} / {f['controller']} / scenario {f['scenario']} (seed "
            f"{f['scenario_seed']}): {f['outcome']}, final pos err {err} m, longest stall "
            f"{fmt_cell(f['longest_stall_s'], 1)} s"
            + (f" ({f['message']})" if f["message"] else "")
        )
    return lines or ["None."]


def write_suite_report(path: Path, summary: dict, figures: Sequence[Path]) -> None:
    """report.md: run details, the conditions, the table, the heat map, the success rates
    with their 95 % intervals (per cell, per controller), the worst cells, every failure."""
    lines = [
        *_report_head(summary),
        "## Results",
        "",
        "Rates over all episodes of a cell; medians over its docked episodes; pos err max, "
        "min clearance and longest stall over all its episodes.",
        "",
        suite_table(summary),
        "",
    ]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    lines += [
        "",
        "## Success with 95 % intervals",
        "",
        "Wilson score intervals of the success rate (benchmarks.suite_stats.wilson_interval); "
        "collisions are counted episodes.",
        "",
        success_table(summary),
        "",
        "Per controller, over all its episodes in every cell:",
        "",
        overall_table(summary),
        "",
        "## Worst cells",
        "",
        "The cells with the lowest lower bound of the 95 % interval, worst first:",
        "",
        *worst_lines(summary),
        "",
        "## Episodes that did not dock",
        "",
        *_failure_lines(summary),
    ]
    path.write_text("\n".join(lines) + "\n")


def write_suite_outputs(out: Path, summary: dict, figures: bool = True) -> None:
    """Write summary.json, episodes.csv (with a condition column, after a family column in a
    suite with families), report.md and heatmap.png."""
    import csv

    from asv.cli import write_json

    written: list[Path] = []
    if figures:
        import matplotlib

        matplotlib.use("Agg")
        written.append(plot_heatmap(out, summary))
    summary["files"] = {
        "episodes_jsonl": [str(out / g["name"] / "episodes.jsonl") for g in summary["grid"]],
        "episodes_csv": str(out / "episodes.csv"),
        "summary_json": str(out / "summary.json"),
        "report_md": str(out / "report.md"),
        "figures": [str(p) for p in written],
    }
    columns = (*_lead(summary), *EPISODE_COLUMNS)
    with open(out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in summary["episodes"]:
            writer.writerow({k: "" if row[k] is None else row[k] for k in columns})
    write_suite_report(out / "report.md", summary, written)
    write_json(str(out / "summary.json"), summary)
