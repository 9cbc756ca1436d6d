"""Summary, table, CSV, markdown report and figures of a docking benchmark run.

The summary's keys are the contract documented in ``docs/benchmark.md``. Rates are over all
episodes of a controller; medians over its docked episodes (``time_ratio_to_oracle_median``
over those whose scenario's oracle docked too); per-step compute is pooled over every step of
every episode.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from asv.metrics import RULE_METRIC_KEYS, rule_summary
from benchmarks import metrics
from benchmarks.config import BenchConfig, scenario_of
from benchmarks.records import EXPERT, ORACLE, SCHEMA_VERSION, EpisodeRecord

#: Per-controller summary keys, in the table's order (docs/benchmark.md explains each).
CONTROLLER_KEYS = (
    "episodes",
    "docked",
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "error_rate",
    "time_to_dock_s_median",
    "time_ratio_to_oracle_median",
    "time_ratio_to_oracle_p90",
    "time_ratio_to_oracle_max",
    "time_ratio_episodes",
    "path_length_m_median",
    "energy_median",
    "final_pos_err_m_median",
    "final_heading_err_deg_median",
    "min_clearance_m_median",
    "min_clearance_m_min",
    "longest_stall_s_max",
    "timeout_pos_err_m_max",
    "lane_share_median",
    "vessel_clearance_m_min",
    "slow_zone_speed_p95_mps_median",
    "slow_zone_share_median",
    "mouth_heading_err_deg_median",
    "traffic_collisions",
    "min_traffic_distance_m_median",
    "min_traffic_distance_m_min",
    "give_way_encounters",
    "give_way_share",
    "head_on_encounters",
    "head_on_share",
    "give_way_s_median",
    "solve_ms_median",
    "solve_ms_p95",
    "solve_ms_max",
    "step_ms_median",
    "step_ms_p95",
    "solver_failures",
    "frechet_to_expert_m_median",
    "dtw_to_expert_m_median",
    "reset_s_median",
)

#: Per-episode row keys of the summary and columns of episodes.csv, in order.
EPISODE_COLUMNS = (
    "scenario",
    "controller",
    "scenario_seed",
    "goal_bay",
    "outcome",
    "status",
    "time_to_dock_s",
    "time_ratio_to_oracle",
    "duration_s",
    "n_steps",
    "path_length_m",
    "energy",
    "final_pos_err_m",
    "final_heading_err_deg",
    "min_clearance_m",
    "longest_stall_s",
    "lane_share",
    "vessel_clearance_m",
    "slow_zone_speed_p95_mps",
    "slow_zone_share",
    "mouth_heading_err_deg",
    "min_traffic_distance_m",
    "give_way_encounters",
    "give_way_kept",
    "head_on_encounters",
    "head_on_kept",
    "give_way_s",
    "solver_failures",
    "frechet_to_expert_m",
    "dtw_to_expert_m",
    "max_separation_m",
    "step_ms_median",
    "step_ms_p95",
    "step_ms_max",
    "solve_ms_median",
    "solve_ms_p95",
    "solve_ms_max",
    "reset_s",
    "ocp_time_s",
    "ocp_solve_s",
    "ocp_iterations",
    "ocp_status",
    "wall_s",
    "message",
)

#: s, the expert's median time to dock on the 50 test scenarios of each family (calm water,
#: docs/benchmark.md's results): a --max-time below it cuts off most references.
EXPERT_MEDIAN_TIME_S = {"paper": 62.1, "varied": 122.7}


def run_info(result, moved_stale_to) -> dict:
    """The summary's ``run`` block: how this invocation went, and on which machine.

    ``result`` is a run result with ``engine``, ``workers``, ``ran``, ``resumed``,
    ``wall_time_s`` and ``code`` (one for ``asvdock bench``, one for the suite).
    """
    return {
        "engine": result.engine,
        "workers": result.workers,
        "episodes_run": result.ran,
        "episodes_resumed": result.resumed,
        # Of the episodes run, those stored before under another definition (an edited
        # variant, model, harbour or conditions file): benchmarks.definitions.
        "episodes_rerun_stale": getattr(result, "rerun_stale", 0),
        "episodes_wall_time_s": round(result.wall_time_s, 3),
        "code": result.code,
        "moved_stale_results_to": moved_stale_to,
        **machine_info(),
    }


def machine_info() -> dict:
    """Date and machine of this run (for the report and the README's table)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def _rate(records: Sequence[EpisodeRecord], status: str) -> float | None:
    return sum(r.status == status for r in records) / len(records) if records else None


def _oracle_times(records: Sequence[EpisodeRecord]) -> dict[int, float]:
    return {
        r.scenario: r.time_to_dock_s
        for r in records
        if r.controller == ORACLE and r.time_to_dock_s is not None
    }


def time_ratios(records: Sequence[EpisodeRecord]) -> dict[tuple[int, str], float | None]:
    """time_to_dock / the oracle's time_to_dock on the same scenario (None when either failed)."""
    oracle = _oracle_times(records)
    out = {}
    for r in records:
        t_o = oracle.get(r.scenario)
        ok = r.time_to_dock_s is not None and t_o is not None and t_o > 0
        out[r.key] = r.time_to_dock_s / t_o if ok else None
    return out


def _docked_references(records: Sequence[EpisodeRecord]) -> dict[int, EpisodeRecord]:
    """The expert's row of every scenario where it docked, by scenario."""
    return {r.scenario: r for r in records if r.controller == EXPERT and r.status == "docked"}


def against_docked_reference(records: Sequence[EpisodeRecord]) -> list[EpisodeRecord]:
    """``records`` with the similarity to the expert left empty where the expert did not dock.

    An expert that timed out (a ``--max-time`` below its time) or failed leaves a cut-off
    path: a distance to it says how far a controller got, not how alike the two are. Those
    rows' ``frechet_to_expert_m`` and ``dtw_to_expert_m`` become None (empty cells, left
    out of the medians), the expert's own row included.
    """
    docked = _docked_references(records)
    return [
        r
        if r.scenario in docked or (r.frechet_to_expert_m is None and r.dtw_to_expert_m is None)
        else dataclasses.replace(r, frechet_to_expert_m=None, dtw_to_expert_m=None)
        for r in records
    ]


def separations(
    records: Sequence[EpisodeRecord],
) -> dict[tuple[int, str], metrics.Separation | None]:
    """Where each row's trajectory is farthest from the expert's on its scenario
    (:func:`benchmarks.metrics.max_separation` on the sampled traces); None where the expert
    did not dock (as :func:`against_docked_reference`) or a row has no trajectory."""
    docked = _docked_references(records)
    out: dict[tuple[int, str], metrics.Separation | None] = {}
    for r in records:
        ref = docked.get(r.scenario)
        usable = ref is not None and ref.trace is not None and r.trace is not None
        out[r.key] = metrics.max_separation(r.trace[:, 1:3], ref.trace[:, 1:3]) if usable else None
    return out


def max_time_warning(family: str, harbour, max_time: float) -> str | None:
    """A warning when ``max_time`` (s) is below the expert's median time to dock in ``family``
    (:data:`EXPERT_MEDIAN_TIME_S`; None for a user's ``harbour``, whose times are unknown)."""
    typical = None if harbour is not None else EXPERT_MEDIAN_TIME_S.get(family)
    if typical is None or max_time >= typical:
        return None
    return (
        f"--max-time {max_time:g} s is below the expert's median time to dock in the {family} "
        f"family ({typical:g} s): expect its reference to time out, and the similarity to it "
        "(Frechet, DTW, max separation) to be left empty there"
    )


def reference_warnings(records: Sequence[EpisodeRecord], max_time: float) -> list[str]:
    """One warning naming the scenarios where the expert's reference did not dock."""
    failed = sorted(
        (r.scenario, r.outcome) for r in records if r.controller == EXPERT and r.status != "docked"
    )
    if not failed:
        return []
    scenarios = sum(r.controller == EXPERT for r in records)
    where = ", ".join(f"{i} ({outcome})" for i, outcome in failed)
    return [
        f"the expert did not dock in {len(failed)} of {scenarios} scenario(s) within --max-time "
        f"{max_time:g} s: {where}; the similarity to it (Frechet, DTW, max separation) is left "
        "empty there"
    ]


def run_warnings(records: Sequence[EpisodeRecord], config: BenchConfig) -> list[str]:
    """The summary's ``warnings``: a --max-time below the expert's typical time, and every
    scenario whose reference did not dock."""
    early = max_time_warning(config.family, config.harbour, config.max_time)
    return ([early] if early else []) + reference_warnings(records, config.max_time)


def _pooled(records: Sequence[EpisodeRecord], attr: str, fallback: str | None = None):
    parts = []
    for r in records:
        values = getattr(r, attr)
        if values is None and fallback:
            values = getattr(r, fallback)
        if values is not None and len(values):
            parts.append(np.asarray(values, dtype=float))
    return metrics.percentiles(np.concatenate(parts) if parts else np.zeros(0))


def controller_summary(records: Sequence[EpisodeRecord], ratios: dict) -> dict:
    """The per-controller block of the summary (keys :data:`CONTROLLER_KEYS`)."""
    docked = [r for r in records if r.status == "docked"]
    med = lambda attr: metrics.median_or_none(getattr(r, attr) for r in docked)  # noqa: E731
    ratio_values = [ratios[r.key] for r in docked if ratios.get(r.key) is not None]
    solve = _pooled(records, "solve_ms", fallback="step_ms")
    step = _pooled(records, "step_ms")
    clearances = [r.min_clearance_m for r in records if r.min_clearance_m is not None]
    stalls = [r.longest_stall_s for r in records if r.longest_stall_s is not None]
    # How far from the target a timed-out episode ended: a vessel stuck behind clutter, or
    # one still creeping in the last metre.
    timeout_errs = [
        r.final_pos_err_m
        for r in records
        if r.status == "timeout" and r.final_pos_err_m is not None
    ]
    # p90 by linear interpolation (numpy's default), as docs/benchmark.md quotes it.
    ratio_tail = (
        (float(np.percentile(ratio_values, 90)), float(np.max(ratio_values)))
        if ratio_values
        else (None, None)
    )
    out = {
        "episodes": len(records),
        "docked": len(docked),
        "success_rate": _rate(records, "docked"),
        "collision_rate": _rate(records, "collision"),
        "timeout_rate": _rate(records, "timeout"),
        "error_rate": _rate(records, "error"),
        "time_to_dock_s_median": med("time_to_dock_s"),
        "time_ratio_to_oracle_median": metrics.median_or_none(ratio_values),
        "time_ratio_to_oracle_p90": ratio_tail[0],
        "time_ratio_to_oracle_max": ratio_tail[1],
        "time_ratio_episodes": len(ratio_values),
        "path_length_m_median": med("path_length_m"),
        "energy_median": med("energy"),
        "final_pos_err_m_median": med("final_pos_err_m"),
        "final_heading_err_deg_median": med("final_heading_err_deg"),
        "min_clearance_m_median": med("min_clearance_m"),
        "min_clearance_m_min": min(clearances) if clearances else None,
        "longest_stall_s_max": max(stalls) if stalls else None,
        "timeout_pos_err_m_max": max(timeout_errs) if timeout_errs else None,
        # The harbour rules over every episode that measured them, docked or not: a rule
        # broken on the way to a collision is broken all the same.
        **rule_summary({k: getattr(r, k) for k in RULE_METRIC_KEYS} for r in records),
        **_traffic_summary(records),
        "solve_ms_median": solve[0],
        "solve_ms_p95": solve[1],
        "solve_ms_max": solve[2],
        "step_ms_median": step[0],
        "step_ms_p95": step[1],
        "solver_failures": int(sum(r.solver_failures for r in records)),
        "frechet_to_expert_m_median": med("frechet_to_expert_m"),
        "dtw_to_expert_m_median": med("dtw_to_expert_m"),
        "reset_s_median": metrics.median_or_none(r.reset_s for r in records),
    }
    return out


def _traffic_summary(records: Sequence[EpisodeRecord]) -> dict:
    """Collisions with traffic (every episode) and the least distance to it: the median over
    the episodes with traffic, docked or not, and the least of all."""
    distances = [r.min_traffic_distance_m for r in records if r.min_traffic_distance_m is not None]
    out = {
        "traffic_collisions": sum(r.outcome == "traffic_collision" for r in records),
        "min_traffic_distance_m_median": metrics.median_or_none(distances),
        "min_traffic_distance_m_min": min(distances) if distances else None,
    }
    # Pooled over the episodes: kept / encounters of that kind.
    for kind in ("give_way", "head_on"):
        met = sum(getattr(r, f"{kind}_encounters") or 0 for r in records)
        kept = sum(getattr(r, f"{kind}_kept") or 0 for r in records)
        out[f"{kind}_encounters"] = met
        out[f"{kind}_share"] = kept / met if met else None
    out["give_way_s_median"] = metrics.median_or_none(r.give_way_s for r in records)
    return out


def traffic_table(summary: dict) -> str:
    """Markdown: per controller, collisions with traffic and the least distance to it (median
    and least over the episodes)."""
    head = (
        "| controller | collisions with traffic | least distance to traffic, median / min (m) "
        "| gave way to crossing vessels | passed head-on port to port "
        "| stopped near traffic, median (s) |"
    )
    lines = [head, "|---|---|---|---|---|---|"]
    for name in summary["rows"]:
        s = summary["controllers"][name]
        shares = [_share(s, kind) for kind in ("give_way", "head_on")]
        lines.append(
            f"| {name} | {s['traffic_collisions']}/{s['episodes']} | "
            f"{fmt_cell(s['min_traffic_distance_m_median'], 2)} / "
            f"{fmt_cell(s['min_traffic_distance_m_min'], 2)} | {shares[0]} | {shares[1]} | "
            f"{fmt_cell(s['give_way_s_median'], 1)} |"
        )
    return "\n".join(lines)


def _share(summary: dict, kind: str) -> str:
    """``"87 % of 15"`` for the ``kind`` (give_way, head_on) encounters, or ``-``."""
    share = summary[f"{kind}_share"]
    return "-" if share is None else f"{100 * share:.0f} % of {summary[f'{kind}_encounters']}"


def summarise(records: Sequence[EpisodeRecord], config: BenchConfig) -> dict:
    """The benchmark summary (``summary.json``, ``--json``): see docs/benchmark.md."""
    records = against_docked_reference(records)
    ratios = time_ratios(records)
    apart = separations(records)
    rows = list(config.rows)
    controllers = {
        name: controller_summary([r for r in records if r.controller == name], ratios)
        for name in rows
    }
    oracle_rows = [r for r in records if r.controller == ORACLE]
    oracle = {
        "enabled": config.oracle,
        "docked": sum(r.status == "docked" for r in oracle_rows),
        "failed": sum(r.status != "docked" for r in oracle_rows),
        "ocp_time_s_median": metrics.median_or_none(r.ocp_time_s for r in oracle_rows),
        "ocp_solve_s_median": metrics.median_or_none(r.ocp_solve_s for r in oracle_rows),
        "ocp_solve_s_max": max(
            (r.ocp_solve_s for r in oracle_rows if r.ocp_solve_s is not None), default=None
        ),
        "failures": [
            {"scenario": r.scenario, "outcome": r.outcome, "message": r.message}
            for r in oracle_rows
            if r.status != "docked"
        ],
    }
    episodes = []
    for r in records:
        row = r.scalars()
        row["time_ratio_to_oracle"] = ratios.get(r.key)
        row["max_separation_m"] = None if apart[r.key] is None else apart[r.key].distance_m
        episodes.append({k: row.get(k) for k in EPISODE_COLUMNS})
    failures = [
        {
            "controller": r.controller,
            "scenario": r.scenario,
            "outcome": r.outcome,
            "message": r.message,
        }
        for r in records
        if r.status != "docked"
    ]
    return {
        "schema_version": SCHEMA_VERSION,
        "settings": {
            "scenarios": config.scenarios,
            "seed": config.seed,
            "split": config.split,
            "disturbance": config.disturbance,
            "model": config.model,
            "max_time": config.max_time,
            "dt": config.dt,
            "sample_dt": config.sample_dt,
            "oracle": config.oracle,
            "traffic": config.traffic,
        },
        "rows": rows,
        "controllers": controllers,
        "oracle": oracle,
        "episodes": episodes,
        "failures": failures,
        "warnings": run_warnings(records, config),
    }


# ------------------------------------------------------------------------------- table
OUTCOME_RATES = ("success_rate", "collision_rate", "timeout_rate", "error_rate")


def outcome_rate_cells(summary: dict) -> list[str]:
    """The success, collision, timeout and error rates of a row summary as percent cells, in
    that order (the bench table and the suite table both show them)."""
    return [fmt_cell(summary[key], percent=True) for key in OUTCOME_RATES]


def fmt_cell(value, digits: int = 2, percent: bool = False) -> str:
    """A table cell: ``-`` for a missing or non-finite value, else fixed digits or a percent."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if percent:
        return f"{100 * value:.0f} %"
    return f"{value:.{digits}f}"


#: Column headers of the similarity to the expert: closed-loop trajectories of two controllers,
#: not the IRL evaluation's Hausdorff distances between rollouts and demonstrations.
FRECHET_HEADER = "Fréchet to expert, closed loop (m)"
DTW_HEADER = "DTW to expert, closed loop (m)"
SEPARATION_HEADER = "max separation from expert (m)"


def markdown_table(summary: dict) -> str:
    """The per-controller table in markdown (what ``asvdock bench`` prints)."""
    head = (
        "| controller | episodes | success | collision | timeout | error | time to dock (s) "
        "| ratio to oracle | path (m) | energy (N^2 s) | pos err (m) | heading err (deg) "
        "| min clearance (m) | longest stall (s) | solve ms median | solve ms p95 "
        "| step ms median | step ms p95 | solver failures "
        f"| {FRECHET_HEADER} | {DTW_HEADER} |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name in summary["rows"]:
        s = summary["controllers"][name]
        lines.append(
            "| "
            + " | ".join(
                [
                    name,
                    str(s["episodes"]),
                    *outcome_rate_cells(s),
                    fmt_cell(s["time_to_dock_s_median"], 1),
                    fmt_cell(s["time_ratio_to_oracle_median"], 2),
                    fmt_cell(s["path_length_m_median"], 2),
                    fmt_cell(s["energy_median"], 1),
                    fmt_cell(s["final_pos_err_m_median"], 3),
                    fmt_cell(s["final_heading_err_deg_median"], 2),
                    fmt_cell(s["min_clearance_m_median"], 2),
                    fmt_cell(s["longest_stall_s_max"], 1),
                    fmt_cell(s["solve_ms_median"], 2),
                    fmt_cell(s["solve_ms_p95"], 2),
                    fmt_cell(s["step_ms_median"], 2),
                    fmt_cell(s["step_ms_p95"], 2),
                    str(s["solver_failures"]),
                    fmt_cell(s["frechet_to_expert_m_median"], 2),
                    fmt_cell(s["dtw_to_expert_m_median"], 2),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def _aligned(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A markdown table with every column padded to its widest cell (readable in a terminal)."""
    widths = [max([len(h), *(len(r[i]) for r in rows)]) for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), rule, *map(line, rows)])


#: The harbour rules' columns of :func:`rules_table`: (header, summary key, digits, percent).
RULE_COLUMNS = (
    ("lane share", "lane_share_median", 0, True),
    ("least clearance to vessels (m)", "vessel_clearance_m_min", 2, False),
    ("slow-zone speed p95 (m/s)", "slow_zone_speed_p95_mps_median", 3, False),
    ("slow-zone share within limit", "slow_zone_share_median", 0, True),
    ("heading error at the mouth (deg)", "mouth_heading_err_deg_median", 1, False),
)


def rules_table(summary: dict) -> str:
    """Per controller, how it keeps the harbour rules (asv.rules; medians over its episodes
    of each episode's measure, asv.metrics.rule_metrics; the clearance is the least)."""
    head = "| controller | " + " | ".join(h for h, *_ in RULE_COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(RULE_COLUMNS) + 1)]
    for name in summary["rows"]:
        s = summary["controllers"][name]
        cells = [fmt_cell(s.get(key), digits, percent) for _, key, digits, percent in RULE_COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def terminal_table(summary: dict) -> str:
    """The compact per-controller table ``asvdock bench`` prints: success, time to dock, ratio
    to the oracle, Frechet to the expert and step time (the full table is in report.md)."""
    header = ("controller", "success", "time (s)", "ratio", "Frechet (m)", "step ms")
    rows = [
        (
            name,
            fmt_cell(c["success_rate"], percent=True),
            fmt_cell(c["time_to_dock_s_median"], 1),
            fmt_cell(c["time_ratio_to_oracle_median"], 2),
            fmt_cell(c["frechet_to_expert_m_median"], 2),
            fmt_cell(c["step_ms_median"], 2),
        )
        for name, c in ((n, summary["controllers"][n]) for n in summary["rows"])
    ]
    return _aligned(header, rows)


def scenario_table(episodes: Sequence[dict]) -> str:
    """Per scenario and controller: outcome, time to dock, path length, Frechet to the expert
    (closed loop) and max separation from the expert's path (summary ``episodes`` rows)."""
    head = (
        "| scenario | controller | outcome | time to dock (s) | path (m) "
        f"| {FRECHET_HEADER} | {SEPARATION_HEADER} |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for e in sorted(episodes, key=lambda e: e["scenario"]):
        cells = [
            str(e["scenario"]),
            e["controller"],
            e["outcome"],
            fmt_cell(e["time_to_dock_s"], 1),
            fmt_cell(e["path_length_m"], 2),
            fmt_cell(e["frechet_to_expert_m"], 2),
            fmt_cell(e.get("max_separation_m"), 2),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_csv(path: Path, summary: dict) -> None:
    """episodes.csv: one row per episode, columns :data:`EPISODE_COLUMNS` (empty = None)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=EPISODE_COLUMNS)
        writer.writeheader()
        for row in summary["episodes"]:
            writer.writerow({k: "" if row[k] is None else row[k] for k in EPISODE_COLUMNS})


def write_report(path: Path, summary: dict, figures: Sequence[str]) -> None:
    """report.md: settings, the table, the oracle, every failure with its reason, figures."""
    s, run = summary["settings"], summary.get("run", {})
    oracle = summary["oracle"]
    lines = [
        "# Docking benchmark",
        "",
        f"{run.get('date', '')} on {run.get('cpu', '?')} ({run.get('cpus', '?')} CPUs), "
        f"{run.get('workers', '?')} worker(s); {s['scenarios']} scenarios of the {s['split']} "
        f"split (seed {s['seed']}), disturbance {s['disturbance']}, model "
        f"{s['model'] or 'shipped default'}, time limit {s['max_time']:g} s. "
        f"{run.get('episodes_run', '?')} episodes run now, {run.get('episodes_resumed', 0)} "
        f"resumed; episodes took {run.get('episodes_wall_time_s', float('nan')):.0f} s.",
        "",
        "Rates over all episodes; medians over docked episodes; time ratio against the oracle "
        "on the same scenario; solve ms pooled over all steps (the controller's reported solve "
        "time, else its act() time).",
        "",
        *[f"**Warning:** {w}." for w in summary.get("warnings", [])],
        *([""] if summary.get("warnings") else []),
        markdown_table(summary),
        "",
        "## Harbour rules",
        "",
        "How each controller keeps the harbour's rules (docs/benchmark.md, asv.rules): the "
        "median over its episodes of each episode's measure; the clearance is the least.",
        "",
        rules_table(summary),
        "",
    ]
    if s.get("traffic"):
        lines += [
            "## Traffic",
            "",
            f"{s['traffic']} moving vessel(s) drawn into every scenario (docs/traffic.md). A "
            "collision with one ends the episode as `traffic_collision`, counted among the "
            "collisions above and here on its own.",
            "",
            traffic_table(summary),
            "",
        ]
    if oracle["enabled"]:
        lines += [
            "## Oracle",
            "",
            "Minimum-time OCP from the spawn to the docking pose (IPOPT, multiple shooting on "
            "the vessel model, in a corridor of convex regions along the exact shortest path, "
            "warm-started from that path), "
            "tracked by the expert's PD tracker in the same simulator (see docs/benchmark.md). "
            f"OCP duration median {fmt_cell(oracle['ocp_time_s_median'], 1)} s; solve time median "
            f"{fmt_cell(oracle['ocp_solve_s_median'], 2)} s, max "
            f"{fmt_cell(oracle['ocp_solve_s_max'], 2)}"
            f" s; {oracle['failed']} scenario(s) without an oracle time (excluded from ratios).",
            "",
        ]
    lines += ["## Episodes that did not dock", ""]
    if summary["failures"]:
        lines += [
            f"- {f['controller']} on scenario {f['scenario']}: {f['outcome']}"
            + (f" ({f['message']})" if f["message"] else "")
            for f in summary["failures"]
        ]
    else:
        lines.append("None.")
    lines += [
        "",
        "## Per scenario",
        "",
        "Fréchet to expert: discrete Fréchet distance between the two executed trajectories "
        "(0.5 s samples); max separation: the largest distance from a sample of the trajectory "
        "to the expert's executed path, marked with a cross in the trajectory figures. Both are "
        "empty where the expert did not dock.",
        "",
        scenario_table(summary["episodes"]),
    ]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in figures]
    path.write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ figures
def _colours(rows: Sequence[str]) -> dict[str, str]:
    from asv.plotting import controller_colour

    return {name: controller_colour(name) for name in rows}


def episode_label(name: str, outcome: str, time_to_dock_s: float | None) -> str:
    """A trajectory's legend label: controller, outcome and time to dock."""
    return f"{name}: {outcome}" + (f" {time_to_dock_s:.1f} s" if time_to_dock_s is not None else "")


def plot_trajectories(out: Path, records: Sequence[EpisodeRecord], config: BenchConfig) -> list:
    """trajectories_<scenario>.png: every controller's trajectory on the scenario, zoomed to
    them, hull outlines every 2 s, the expert's RRT* path, and where each controller is
    farthest from the expert's path (:func:`asv.plotting.draw_comparison`)."""
    import matplotlib.pyplot as plt

    from asv.plotting import draw_comparison, save_figure

    apart = separations(records)
    written = []
    for index in range(config.scenarios):
        rows = [r for r in records if r.scenario == index and r.trace is not None]
        if not rows:
            continue
        rows.sort(key=lambda r: r.controller != EXPERT)  # the reference first, with its path
        scenario = scenario_of(config, index)
        fig, ax = plt.subplots(figsize=(10, 6), constrained_layout=True)
        expert = next((r for r in rows if r.controller == EXPERT), None)
        draw_comparison(
            ax,
            scenario,
            [
                (r.controller, r.trace, episode_label(r.controller, r.outcome, r.time_to_dock_s))
                for r in rows
            ],
            path=None if expert is None else expert.path,
            separations={r.controller: apart[r.key] for r in rows if r.controller != EXPERT},
        )
        ax.set_title(
            f"scenario {index} (seed {scenario.seed}), goal bay {scenario.goal_bay}, "
            f"disturbance {config.disturbance}",
            fontsize=9,
        )
        path = out / f"trajectories_{index:02d}.png"
        save_figure(fig, path, dpi=110)
        written.append(path)
    return written


def plot_success_and_ratio(out: Path, summary: dict, ratios_by_row: dict) -> Path:
    """success_and_time_ratio.png: outcome rates (stacked) and time ratio to the oracle."""
    import matplotlib.pyplot as plt

    from asv.plotting import save_figure

    rows = summary["rows"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    x = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    for status, colour in (
        ("success_rate", "#2ca02c"),
        ("collision_rate", "#d62728"),
        ("timeout_rate", "#ff7f0e"),
        ("error_rate", "#7f7f7f"),
    ):
        values = np.array([summary["controllers"][n][status] or 0.0 for n in rows])
        a1.bar(x, values, bottom=bottom, color=colour, label=status.replace("_rate", ""))
        bottom += values
    a1.set_xticks(x, rows, rotation=20, ha="right")
    a1.set_ylim(0, 1.05)
    a1.set_ylabel("fraction of episodes")
    a1.legend(fontsize=8, loc="lower right")
    a1.set_title("outcomes", fontsize=9)
    medians = [summary["controllers"][n]["time_ratio_to_oracle_median"] for n in rows]
    a2.bar(x, [m or 0.0 for m in medians], color="#1f77b4", alpha=0.6, label="median")
    for i, name in enumerate(rows):
        values = ratios_by_row.get(name, [])
        if values:
            jitter = np.linspace(-0.15, 0.15, len(values)) if len(values) > 1 else [0.0]
            a2.plot(i + np.asarray(jitter), values, "k.", ms=3)
    a2.axhline(1.0, color="k", lw=0.8, ls="--")
    a2.set_xticks(x, rows, rotation=20, ha="right")
    a2.set_ylabel("time to dock / oracle's")
    a2.set_title("time ratio to the oracle (docked episodes; dots: episodes)", fontsize=9)
    path = out / "success_and_time_ratio.png"
    save_figure(fig, path, dpi=110)
    return path


def plot_compute_hist(out: Path, records: Sequence[EpisodeRecord], rows: Sequence[str]) -> Path:
    """compute_hist.png: per-step compute (act() wall time) of every controller, log axis."""
    import matplotlib.pyplot as plt

    from asv.plotting import save_figure

    colours = _colours(rows)
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    samples = {}
    for name in rows:
        parts = [r.step_ms for r in records if r.controller == name and r.step_ms is not None]
        values = np.concatenate(parts) if parts else np.zeros(0)
        values = values[np.isfinite(values) & (values > 0)]
        if values.size:
            samples[name] = values
    if samples:
        lo = min(v.min() for v in samples.values())
        hi = max(v.max() for v in samples.values())
        bins = np.geomspace(lo, max(hi, lo * 1.01), 60)
        for name, values in samples.items():
            # Fractions, not counts: episodes of different lengths would weigh differently.
            weights = np.full(values.size, 1.0 / values.size)
            ax.hist(
                values,
                bins=bins,
                weights=weights,
                histtype="step",
                lw=1.4,
                color=colours[name],
                label=name,
            )
        ax.set_xscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("compute per control step (ms, act() wall time)")
    ax.set_ylabel("fraction of steps")
    path = out / "compute_hist.png"
    save_figure(fig, path, dpi=110)
    return path


def animate_episode(
    out: Path, records: Sequence[EpisodeRecord], config: BenchConfig, max_frames: int = 100
) -> Path | None:
    """episode.gif: the first scenario with every controller's hull moving at once.

    The harbour is rendered once and each frame redraws only the hulls and trails on top
    (matplotlib's blitting), then Pillow writes the GIF: a full redraw per frame through
    matplotlib.animation costs ~50x more.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as PolygonPatch
    from PIL import Image

    from asv.plotting import draw_scenario

    index = min((r.scenario for r in records), default=None)
    rows = [r for r in records if r.scenario == index and r.trace is not None and len(r.trace)]
    if not rows:
        return None
    scenario = scenario_of(config, index)
    colours = _colours(config.rows)
    end = max(float(r.trace[-1, 0]) for r in rows)
    times = np.linspace(0.0, end, max(2, min(max_frames, int(end / config.sample_dt) + 1)))
    fig, ax = plt.subplots(figsize=(7, 5), dpi=80)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.1, top=0.93)
    draw_scenario(ax, scenario, label_bays=False)
    hulls, trails = {}, {}
    for r in rows:
        c = colours[r.controller]
        hulls[r.controller] = ax.add_patch(
            PolygonPatch(np.zeros((5, 2)), closed=True, fc=c, ec="k", lw=0.5, zorder=6)
        )
        (trails[r.controller],) = ax.plot([], [], "-", color=c, lw=1.2, label=r.controller)
    ax.legend(loc="upper right", fontsize=7)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, fontsize=9, va="top")
    ax.set_title(f"scenario {index} (seed {scenario.seed}), {config.disturbance}", fontsize=9)
    animated = [*hulls.values(), *trails.values(), clock]
    for artist in animated:
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for t in times:
        canvas.restore_region(background)
        for r in rows:
            k = int(np.searchsorted(r.trace[:, 0], t, side="right")) - 1
            k = max(0, min(k, len(r.trace) - 1))
            hulls[r.controller].set_xy(
                np.asarray(scenario.footprint(r.trace[k, 1:4]).exterior.coords)
            )
            trails[r.controller].set_data(r.trace[: k + 1, 1], r.trace[: k + 1, 2])
        clock.set_text(f"t = {t:5.1f} s")
        for artist in animated:
            ax.draw_artist(artist)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb.copy()).quantize(colors=64))
    plt.close(fig)
    path = out / "episode.gif"
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=100, loop=0)
    return path


def write_outputs(
    out: Path,
    summary: dict,
    records: Sequence[EpisodeRecord],
    config: BenchConfig,
    figures: bool = True,
    gif: bool = True,
) -> list[Path]:
    """Write summary.json, episodes.csv, report.md, report.html (the replay page,
    :mod:`benchmarks.html_report`) and (optionally) the figures into ``out``."""
    from asv.cli import write_json

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if figures:
        import matplotlib

        matplotlib.use("Agg")
        ratios = time_ratios(records)
        by_row: dict[str, list[float]] = {}
        for r in records:
            if ratios.get(r.key) is not None:
                by_row.setdefault(r.controller, []).append(ratios[r.key])
        written += plot_trajectories(out, records, config)
        written.append(plot_success_and_ratio(out, summary, by_row))
        written.append(plot_compute_hist(out, records, config.rows))
        if gif:
            animated = animate_episode(out, records, config)
            if animated is not None:
                written.append(animated)
    summary["files"] = {
        "episodes_jsonl": str(out / "episodes.jsonl"),
        "episodes_csv": str(out / "episodes.csv"),
        "summary_json": str(out / "summary.json"),
        "report_md": str(out / "report.md"),
        "report_html": str(out / "report.html"),
        "figures": [str(p) for p in written],
    }
    write_csv(out / "episodes.csv", summary)
    # Figures first in the report: the summary table, then the overview figures, then scenarios.
    order = sorted(written, key=lambda p: (p.name.startswith("trajectories_"), p.name))
    write_report(out / "report.md", summary, [str(p) for p in order])
    from benchmarks.html_report import write_html  # noqa: PLC0415 - it imports this module

    write_html(out / "report.html", summary, records, config)
    write_json(str(out / "summary.json"), summary)
    return written
