"""``asvdock sweep``: training settings x seeds, each trained and scored, then the table.

The sweep itself is :mod:`irl.sweep`; this module chooses where its jobs run (the benchmark's
engines, :mod:`benchmarks.engines`: a local process pool or Ray tasks), holds the results
directory's lock (:func:`benchmarks.store.results_lock`) and fingerprints the code
(:func:`benchmarks.store.code_fingerprint`), so the ``irl`` package names nothing above it.
"""

from __future__ import annotations

import argparse
import sys

from asv.cli import (
    check_json_option,
    check_output_dir,
    cpus_arg,
    int_range,
    positive_int,
    write_json,
)
from asv.errors import ConfigurationError
from benchmarks.settings import ENGINES

# Light copies of irl.sweep's limits (parsing must not import torch); a test checks they agree.
MAX_SETTINGS = 32
MAX_SEEDS = 100
MAX_ROLLOUTS = 1000  # irl.cli.MAX_ROLLOUTS
#: The code a sweep row depends on (trainings and IRL scores): an edit elsewhere (mpc,
#: benchmarks) does not retrain a resumed sweep.
SWEEP_PACKAGES = ("asv", "irl")


def register(sub) -> None:
    sw = sub.add_parser(
        "sweep", help="train and score a grid of training settings x seeds; means and intervals"
    )
    sw.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    sw.add_argument("--out", required=True, help="sweep directory: sweep.jsonl, models/, table.md")
    grid = sw.add_mutually_exclusive_group()
    grid.add_argument(
        "--grid", metavar="FILE", help="TOML grid file of named settings (docs/irl.md)"
    )
    grid.add_argument(
        "--variants",
        default=None,
        help="comma-separated network variants, one setting each, named by the variant "
        "(default: two-stage,env-only)",
    )
    sw.add_argument(
        "--seeds",
        type=int_range(1, MAX_SEEDS),
        default=None,
        help=f"train seeds 0..N-1 of every setting (default 3, or the grid file's; at most "
        f"{MAX_SEEDS})",
    )
    sw.add_argument(
        "--reference", default=None, help="setting the others are compared with (default: first)"
    )
    sw.add_argument(
        "--epochs", type=positive_int, default=None, help="epochs of every setting (a reduced run)"
    )
    sw.add_argument(
        "--demos",
        type=positive_int,
        default=None,
        help="train every setting on the first N training demonstrations",
    )
    sw.add_argument(
        "--family",
        default=None,
        choices=("paper", "varied"),
        help="score only the test demonstrations of this harbour family (default: all)",
    )
    sw.add_argument(
        "--rollouts",
        type=int_range(1, MAX_ROLLOUTS),
        default=20,
        help=f"policy rollouts per test sample (at most {MAX_ROLLOUTS})",
    )
    sw.add_argument(
        "--workers", type=cpus_arg("--workers"), default=1, help="trainings at a time (local)"
    )
    sw.add_argument(
        "--threads", type=cpus_arg("--threads"), default=1, help="torch threads per training"
    )
    sw.add_argument("--engine", default="local", choices=ENGINES, help="local or ray")
    sw.add_argument(
        "--address", default=None, help="Ray cluster to join (with --engine ray; auto, HOST:PORT)"
    )
    sw.add_argument("--fresh", action="store_true", help="discard the stored rows first")
    sw.add_argument("--json", help="write the summary here")
    sw.add_argument("--no-progress", action="store_true", help="no line per finished training")
    sw.set_defaults(func=_sweep)


def _grid(args: argparse.Namespace):
    """The :class:`irl.sweep.Grid` of the options (the grid file read and checked first)."""
    from irl.sweep import Setting, make_grid, read_grid

    seeds = None
    reference = None
    if args.grid is not None:
        settings, seeds, reference = read_grid(args.grid)
    else:
        text = args.variants if args.variants is not None else "two-stage,env-only"
        names = [v.strip() for v in text.split(",") if v.strip()]
        if not names:
            raise ConfigurationError("--variants: give at least one network variant")
        if len(names) > MAX_SETTINGS:
            raise ConfigurationError(f"--variants: {len(names)} settings, at most {MAX_SETTINGS}")
        settings = [Setting(name=name, variant=name) for name in names]
    if args.seeds is not None:
        seeds = list(range(args.seeds))
    elif seeds is None:
        seeds = [0, 1, 2]
    reference = args.reference if args.reference is not None else reference
    return make_grid(settings, seeds, reference, epochs=args.epochs, demos=args.demos)


def _sweep(args: argparse.Namespace) -> int:
    check_output_dir(args.out, "--out")
    check_json_option(args.json)
    if args.engine == "local" and args.address is not None:
        raise ConfigurationError("--address joins a Ray cluster: use it with --engine ray")
    grid = _grid(args)
    grid.check()
    from asv.dataset import load_manifest
    from benchmarks.engines import make_engine
    from benchmarks.store import code_fingerprint, results_lock
    from irl.sweep import run_sweep

    load_manifest(args.data)  # a bad directory is one line before any engine starts
    engine = make_engine(args.engine, args.workers, args.address)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    with results_lock(args.out), engine:
        result = run_sweep(
            grid,
            args.data,
            args.out,
            engine,
            code_fingerprint(packages=SWEEP_PACKAGES),
            family=args.family,
            rollouts=args.rollouts,
            threads=args.threads,
            fresh=args.fresh,
            progress=None if args.no_progress else progress,
        )
    from irl.sweep import table_text

    print(table_text(result.summary), end="")
    print(
        f"{result.ran} trainings run, {result.resumed} resumed, in {result.wall_seconds:.0f} s "
        f"({args.engine} engine) -> {args.out}"
    )
    if result.moved_stale_to is not None:
        print(f"rows of other code moved to {result.moved_stale_to}")
    write_json(
        args.json,
        {
            "table": result.summary,
            "run": {
                "engine": args.engine,
                "workers": engine.workers,
                "threads": args.threads,
                "ran": result.ran,
                "resumed": result.resumed,
                "wall_seconds": result.wall_seconds,
                "data": str(args.data),
                "family": args.family,
                "rollouts": args.rollouts,
            },
            "commands": {
                f"{name}/seed{seed}": row["command"] for (name, seed), row in result.rows.items()
            },
        },
    )
    return 0
