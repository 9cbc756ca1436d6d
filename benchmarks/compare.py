"""``asvdock compare``: several controllers' closed-loop trajectories on one scenario, side by side.

::

    asvdock compare --index I [--controllers expert,mpc-learned] [--family paper|varied |
                    --harbour FILE] [--split test] [--dataset-seed 0] [--disturbance calm]
                    [--model M] [--max-time S] [--out DIR] [--json PATH]

Scenario ``I`` and its plant are the benchmark's (:func:`benchmarks.config.scenario_of`,
:func:`~benchmarks.config.plant_of`: the same as ``asvdock bench --seed D`` row ``I`` and
``asvdock dock --index I --dataset-seed D``), and each controller's episode is measured by the
benchmark's own row builder, so the numbers are those of the benchmark's rows. The expert
always runs first (it is the reference of the similarity columns), whether named or not.

Writes ``DIR/compare_<family>_<split>_<II>.png`` (``_d<D>`` before the suffix for a dataset
seed other than 0): a zoomed xy overlay (:func:`asv.plotting.draw_comparison`) with, for each
controller, where it is farthest from the expert's path, and over time: distance to go, speed
over ground, heading against the direction of travel, and the commanded force against its
limits; and ``DIR/compare_....md``, the table (:data:`ROW_KEYS`). ``--json`` writes the
summary: ``scenario``, ``scenario_seed``, ``family``, ``split``, ``dataset_seed``, ``goal_bay``,
``disturbance``, ``max_time_s``, ``reference_docked``, ``warnings``, ``controllers``, ``rows``
(one object per controller with the keys :data:`ROW_KEYS`), ``figure``, ``table``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_CONTROLLERS = ("expert", "mpc-learned")
DEFAULT_OUT = "out/compare"

#: Keys of a row of the table and of the JSON summary's ``rows`` (SI units; None = empty).
ROW_KEYS = (
    "controller",
    "outcome",
    "time_to_dock_s",  # s, None unless docked
    "duration_s",  # s
    "path_length_m",  # m, executed xy trajectory
    "frechet_to_expert_m",  # m, closed loop; None where the expert did not dock
    "dtw_to_expert_m",  # m, closed loop; None where the expert did not dock
    "max_separation_m",  # m, farthest sample from the expert's executed path
    "max_separation_t_s",  # s, when that sample was
    "final_pos_err_m",  # m
    "min_clearance_m",  # m
    "max_force_ratio",  # max over steps and DOFs of |commanded tau| / its limit
    "step_ms_median",  # ms, act() wall time
)


def _names(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("--controllers needs at least one name")
    return names


def register(subparsers: Any) -> None:
    """Add the ``compare`` subcommand (argument declarations only; imports happen on run)."""
    from asv.cli import add_family_options, positive_float, seed_arg  # noqa: PLC0415
    from benchmarks.settings import DISTURBANCES  # noqa: PLC0415

    p = subparsers.add_parser(
        "compare",
        help="run controllers on one benchmark scenario and draw their trajectories together",
        description=(
            "Run each controller once on scenario --index of the benchmark (same scenario, "
            "plant and metrics as asvdock bench), then write one figure (xy overlay, distance "
            "to go, speed, heading against course, force against its limits) and one table."
        ),
    )
    p.add_argument("--index", type=seed_arg, required=True, help="scenario index in the split")
    p.add_argument(
        "--controllers",
        type=_names,
        default=",".join(DEFAULT_CONTROLLERS),
        help="comma-separated registered controllers or NMPC variant files (.toml, under the "
        "file's name) (default: %(default)s); the expert always runs first, as the reference",
    )
    from mpc.variants_cli import add_set_option  # noqa: PLC0415

    add_set_option(p)
    p.add_argument("--split", default="test", choices=("train", "test"))
    p.add_argument("--dataset-seed", type=seed_arg, default=0, help="dataset seed of the split")
    p.add_argument("--disturbance", default="calm", choices=DISTURBANCES, help="plant preset")
    p.add_argument("--model", help="reward model checkpoint (default: the shipped one)")
    p.add_argument(
        "--max-time",
        type=positive_float,
        help="episode time limit, s (default: 150 for the paper family, 300 otherwise)",
    )
    add_family_options(p, ("paper", "varied"))
    p.add_argument("--out", default=DEFAULT_OUT, help="directory of the figure and table")
    p.add_argument("--json", help="write the summary here")
    p.set_defaults(func=run_compare)


# ------------------------------------------------------------------------------ episodes
@dataclass(frozen=True, eq=False)
class Run:
    """One controller's episode on the scenario, with its benchmark row."""

    record: Any  # benchmarks.records.EpisodeRecord (similarity blanked without a reference)
    episode: Any  # asv.sim.Episode, full rate
    separation: Any  # benchmarks.metrics.Separation | None: farthest from the expert's path


def bench_config(
    args: argparse.Namespace, names: tuple[str, ...], harbour, specs: tuple = ()
) -> Any:
    """The :class:`~benchmarks.config.BenchConfig` whose row ``--index`` this comparison is
    (``specs``: the rows given as variant files or with ``--set``, :mod:`benchmarks.rows`)."""
    from asv.families import episode_time_limit  # noqa: PLC0415
    from benchmarks.config import BenchConfig  # noqa: PLC0415
    from benchmarks.records import EXPERT, ORACLE  # noqa: PLC0415

    family = args.family or "paper"
    max_time = episode_time_limit(family, harbour) if args.max_time is None else args.max_time
    return BenchConfig(
        scenarios=args.index + 1,
        seed=args.dataset_seed,
        split=args.split,
        controllers=tuple(n for n in names if n not in (EXPERT, ORACLE)),
        oracle=ORACLE in names,
        disturbance=args.disturbance,
        model=args.model,
        max_time=max_time,
        family=family,
        harbour=harbour,
        specs=specs,
        overrides=tuple(getattr(args, "overrides", ())),
    )


def build_controllers(config: Any, names: tuple[str, ...], current) -> dict[str, Any]:
    """Every controller, built before any episode runs (with the benchmark's options).

    Raises
    ------
    ConfigurationError
        An unknown name, or a factory that refuses its options (naming the controller).
    """
    from asv import controllers  # noqa: PLC0415
    from asv.errors import AsvError, ConfigurationError  # noqa: PLC0415
    from benchmarks.docking import build_row, controller_options  # noqa: PLC0415

    known = [*controllers.names(), *(spec.name for spec in config.specs)]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigurationError(
            f"unknown controller(s) {', '.join(unknown)}; known: {', '.join(known)}"
        )
    built = {}
    for name in names:
        try:
            built[name] = build_row(config, name, controller_options(config, name, current))
        except AsvError as exc:
            raise ConfigurationError(f"cannot build controller {name!r}: {exc}") from exc
    return built


def run_comparison(
    config: Any, index: int, names: tuple[str, ...], log=None
) -> tuple[Any, list[Run]]:
    """Run every controller of ``names`` (the expert first) on scenario ``index`` of ``config``.

    Episodes are run and measured as ``asvdock bench`` runs them (the same scenario, plant,
    controller options and row builder). Returns the scenario and one :class:`Run` per
    controller, in the order run; similarity is None where the expert did not dock.
    """
    from asv.sim import run_episode  # noqa: PLC0415
    from benchmarks import docking, report  # noqa: PLC0415
    from benchmarks.config import plant_of, scenario_of  # noqa: PLC0415
    from benchmarks.records import EXPERT  # noqa: PLC0415

    names = (EXPERT, *(n for n in dict.fromkeys(names) if n != EXPERT))
    scenario = scenario_of(config, index)
    plant = plant_of(config, scenario)
    built = build_controllers(config, names, plant.disturbance.current)
    records, episodes, expert_trace = [], [], None
    for name in names:
        start = time.perf_counter()
        docking._single_threaded_torch()  # as in a benchmark worker: results as the bench's
        episode = run_episode(scenario, built[name], plant)
        job = docking.EpisodeJob(config, index, name, expert_trace=expert_trace)
        record = docking._record(job, scenario, built[name], episode, time.perf_counter() - start)
        if name == EXPERT:
            expert_trace = record.trace
        records.append(record)
        episodes.append(episode)
        if log is not None:
            log(f"{name}: {episode.outcome} after {episode.duration:.1f} s ({record.wall_s:.1f} s)")
    records = report.against_docked_reference(records)
    apart = report.separations(records)
    return scenario, [Run(r, e, apart[r.key]) for r, e in zip(records, episodes, strict=True)]


# --------------------------------------------------------------------------------- table
def run_row(run: Run) -> dict:
    """The table's row of one run (keys :data:`ROW_KEYS`)."""
    from asv.vessel import CYBERSHIP_II  # noqa: PLC0415
    from benchmarks.records import EXPERT  # noqa: PLC0415

    r, sep = run.record, run.separation
    tau_cmd = np.asarray(run.episode.tau_cmd, dtype=float).reshape(-1, 3)
    ratio = np.abs(tau_cmd) / np.asarray(CYBERSHIP_II.tau_max, dtype=float)
    return {
        "controller": r.controller,
        "outcome": r.outcome,
        "time_to_dock_s": r.time_to_dock_s,
        "duration_s": r.duration_s,
        "path_length_m": r.path_length_m,
        "frechet_to_expert_m": r.frechet_to_expert_m,
        "dtw_to_expert_m": r.dtw_to_expert_m,
        "max_separation_m": None if sep is None else sep.distance_m,
        # The expert against itself is 0 everywhere: no place to name.
        "max_separation_t_s": None
        if sep is None or r.controller == EXPERT
        else float(r.trace[sep.index, 0]),
        "final_pos_err_m": r.final_pos_err_m,
        "min_clearance_m": r.min_clearance_m,
        "max_force_ratio": float(ratio.max()) if ratio.size else None,
        "step_ms_median": r.step_ms_median,
    }


def compare_table(rows: list[dict]) -> str:
    """The rows as a markdown table (``-`` for an empty cell)."""
    from benchmarks.report import DTW_HEADER, FRECHET_HEADER, SEPARATION_HEADER, fmt_cell

    head = (
        "| controller | outcome | time to dock (s) | duration (s) | path (m) "
        f"| {FRECHET_HEADER} | {DTW_HEADER} | {SEPARATION_HEADER} | at t (s) "
        "| final pos err (m) | min clearance (m) | max force / limit | step ms median |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for row in rows:
        cells = [
            row["controller"],
            row["outcome"],
            fmt_cell(row["time_to_dock_s"], 1),
            fmt_cell(row["duration_s"], 1),
            fmt_cell(row["path_length_m"], 2),
            fmt_cell(row["frechet_to_expert_m"], 2),
            fmt_cell(row["dtw_to_expert_m"], 2),
            fmt_cell(row["max_separation_m"], 2),
            fmt_cell(row["max_separation_t_s"], 1),
            fmt_cell(row["final_pos_err_m"], 3),
            fmt_cell(row["min_clearance_m"], 2),
            fmt_cell(row["max_force_ratio"], 2),
            fmt_cell(row["step_ms_median"], 2),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- figure
def _break_wraps(values: np.ndarray, jump: float = 180.0) -> np.ndarray:
    """``values`` (deg) with NaN inserted where consecutive samples jump by more than
    ``jump``, so a line does not cross the plot at the +-180 deg wrap."""
    out = np.asarray(values, dtype=float).copy()
    out[1:][np.abs(np.diff(out)) > jump] = np.nan
    return out


def plot_comparison(scenario: Any, runs: list[Run], out: str | Path, title: str) -> Path:
    """The comparison figure (see the module docstring); returns its path."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from asv.plotting import controller_colour, draw_comparison, save_figure  # noqa: PLC0415
    from asv.vessel import CYBERSHIP_II  # noqa: PLC0415
    from benchmarks import metrics  # noqa: PLC0415
    from benchmarks.report import episode_label  # noqa: PLC0415

    fig = plt.figure(figsize=(12, 14), constrained_layout=True)
    grid = fig.add_gridspec(4, 2, height_ratios=[3.2, 1, 1, 1])
    ax = fig.add_subplot(grid[0, :])
    expert = runs[0]
    draw_comparison(
        ax,
        scenario,
        [(r.record.controller, r.record.trace, _label(r, episode_label)) for r in runs],
        path=expert.record.path,
        separations={r.record.controller: r.separation for r in runs[1:]},
    )
    ax.set_title(title, fontsize=9)
    panels = [fig.add_subplot(grid[1 + i // 2, i % 2]) for i in range(6)]
    for p in panels[1:]:
        p.sharex(panels[0])
    tau_max = np.asarray(CYBERSHIP_II.tau_max, dtype=float)
    for run in runs:
        e, name = run.episode, run.record.controller
        c = controller_colour(name)
        t = np.asarray(e.t, dtype=float)
        togo = np.hypot(e.eta[:, 0] - scenario.target[0], e.eta[:, 1] - scenario.target[1])
        speed = np.hypot(*metrics.ground_velocity(t, e.eta).T)
        offset = np.degrees(metrics.heading_to_course(t, e.eta))
        force = np.asarray(e.tau_cmd, dtype=float).reshape(-1, 3) / tau_max
        panels[0].plot(t, togo, color=c, lw=1.3, label=name)
        panels[1].plot(t, speed, color=c, lw=1.1)
        panels[2].plot(t, _break_wraps(offset), color=c, lw=1.0)
        for k in range(3):
            panels[3 + k].plot(t[: len(force)], force[:, k], color=c, lw=0.9)
        if run.separation is not None and run is not expert:
            t_sep = float(run.record.trace[run.separation.index, 0])
            for p in panels:
                p.axvline(t_sep, color=c, ls=":", lw=1.0)
    titles = (
        "distance to go: hull centre to docking target (m)",
        "speed over ground (m/s)",
        "heading vs direction of travel (deg): 0 bow first, ±90 sideways, ±180 astern",
        "commanded surge force X / its limit",
        "commanded sway force Y / its limit",
        "commanded yaw moment N / its limit",
    )
    for p, text in zip(panels, titles, strict=True):
        p.set_title(text, fontsize=8.5)
        p.tick_params(labelsize=7)
        p.grid(alpha=0.3)
    for p in panels[-2:]:
        p.set_xlabel("time (s)", fontsize=8)
    panels[2].set_yticks([-180, -90, 0, 90, 180])
    panels[2].set_ylim(-190, 190)
    for p in panels[3:]:
        p.axhline(1.0, color="k", ls="--", lw=0.8)
        p.axhline(-1.0, color="k", ls="--", lw=0.8)
        p.set_ylim(-1.15, 1.15)
    panels[0].legend(fontsize=7, loc="upper right")
    fig.supxlabel(
        "dotted verticals: when each controller is farthest from the expert's path (the "
        "crosses above); heading blank while still; dashed: the thrust limits",
        fontsize=8,
        color="0.3",
    )
    return save_figure(fig, out, dpi=90)


def _label(run: Run, episode_label) -> str:
    r = run.record
    text = episode_label(r.controller, r.outcome, r.time_to_dock_s)
    if r.frechet_to_expert_m is not None and r.controller != "expert":
        text += f", Fréchet {r.frechet_to_expert_m:.2f} m"
    return text


# ----------------------------------------------------------------------------------- run
def _stem(family: str, split: str, dataset_seed: int, index: int) -> str:
    from mpc.cli import _safe  # noqa: PLC0415 - the file-name rule of dock's figures

    seed = f"_d{dataset_seed}" if dataset_seed else ""
    return f"compare_{_safe(family)}_{split}{seed}_{index:02d}"


def _warn(text: str) -> None:
    print(f"asvdock: warning: {text}", file=sys.stderr)


def run_compare(args: argparse.Namespace) -> int:
    """Check the options, run the episodes, write the figure, the table and the summary."""
    from asv.cli import check_json_option, check_output_dir, harbour_option, write_json  # noqa: PLC0415
    from benchmarks import report  # noqa: PLC0415
    from benchmarks.records import EXPERT, ORACLE  # noqa: PLC0415
    from benchmarks.rows import resolve_rows  # noqa: PLC0415

    check_output_dir(args.out, "--out")
    check_json_option(args.json)
    harbour = harbour_option(args)  # reads and checks the file before any work
    rows, specs = resolve_rows(tuple(dict.fromkeys(args.controllers)), args.overrides)
    names = (EXPERT, *(n for n in rows if n != EXPERT))
    if ORACLE in args.controllers:
        names = (EXPERT, ORACLE, *names[1:])
    config = bench_config(args, names, harbour, specs)
    early = report.max_time_warning(config.family, harbour, config.max_time)
    if early:
        _warn(early)
    scenario, runs = run_comparison(config, args.index, names, log=print)
    records = [r.record for r in runs]
    warnings = ([early] if early else []) + report.reference_warnings(records, config.max_time)
    for w in warnings[1 if early else 0 :]:
        _warn(w)
    rows = [run_row(r) for r in runs]
    stem = _stem(scenario.family, args.split, args.dataset_seed, args.index)
    out = Path(args.out)
    title = (
        f"{scenario.family} scenario {args.index} of the {args.split} split (seed "
        f"{scenario.seed}), goal bay {scenario.goal_bay}, {args.disturbance}, time limit "
        f"{config.max_time:g} s"
        + ("" if runs[0].record.status == "docked" else "\nthe expert did not dock: no similarity")
    )
    figure = plot_comparison(scenario, runs, out / f"{stem}.png", title)
    table = compare_table(rows)
    text = [f"# {title.splitlines()[0]}", ""]
    text += [f"**Warning:** {w}." for w in warnings] + ([""] if warnings else [])
    text += [table, "", f"![{stem}]({stem}.png)", ""]
    (out / f"{stem}.md").write_text("\n".join(text))
    print(table)
    print(f"figure {figure}; table {out / f'{stem}.md'}")
    summary = {
        "scenario": int(args.index),
        "scenario_seed": int(scenario.seed),
        "family": scenario.family,
        "split": args.split,
        "dataset_seed": int(args.dataset_seed),
        "goal_bay": int(scenario.goal_bay),
        "disturbance": args.disturbance,
        "max_time_s": float(config.max_time),
        "reference_docked": runs[0].record.status == "docked",
        "warnings": warnings,
        "controllers": [r.record.controller for r in runs],
        "rows": rows,
        "figure": str(figure),
        "table": str(out / f"{stem}.md"),
    }
    write_json(args.json, {k: _finite(v) for k, v in summary.items()})
    return 0


def _finite(value):
    """``value`` with non-finite floats (in lists and dicts too) as None, for JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value
