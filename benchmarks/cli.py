"""``asvdock bench``: the closed-loop docking benchmark (see docs/benchmark.md)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

DEFAULT_SCENARIOS = 10  # fits `make bench` in under 10 minutes on 2 cores; the full split is 50
DEFAULT_WORKERS = 2
MAX_SCENARIOS = 10_000
"""Largest ``--scenarios`` (per cell with a suite): 200 times the test split, days of CPU
time per controller; the jobs' list is built before any episode runs."""


def _controllers(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("--controllers needs at least one name")
    return names


def register(subparsers) -> None:
    """Declare ``asvdock bench`` (heavy imports happen when it runs).

    Length: one ``add_argument`` per option, in the order ``--help`` prints them; split up,
    the command's options would be read in several places.
    """
    from benchmarks.settings import (
        DEFAULT_CONTROLLERS,
        DISTURBANCES,
        ENGINES,
        GENERALISATION_SCENARIOS,
        QUICK_SCENARIOS,
        SUITE_SCENARIOS,
        SUITES,
    )

    p = subparsers.add_parser(
        "bench",
        help="closed-loop docking benchmark: learned-cost NMPC against the RRT*+PD expert",
        description=(
            "Run every controller on the same scenarios (the dataset split's, rebuilt from the "
            "seed), plant and disturbance; the expert always runs (it is the similarity "
            "reference), the oracle unless --no-oracle. Results are appended per episode to "
            "OUT/episodes.jsonl, so a rerun with the same settings resumes."
        ),
    )
    from asv.cli import cpus_arg, int_range, max_time_arg

    p.add_argument(
        "--scenarios",
        type=int_range(1, MAX_SCENARIOS),
        help=f"first N scenarios of the split (default: {DEFAULT_SCENARIOS}; with --suite "
        f"{SUITE_SCENARIOS} per condition, {GENERALISATION_SCENARIOS} per (family, condition) "
        f"with --suite generalisation, --quick {QUICK_SCENARIOS})",
    )
    # int, not seed_arg: BenchConfig refuses a negative seed in its own words, and any size of
    # integer is a valid dataset seed (numpy's SeedSequence takes it).
    p.add_argument("--seed", type=int, default=0, help="dataset seed the scenarios come from")
    p.add_argument("--split", default="test", choices=("train", "test"))
    p.add_argument(
        "--controllers",
        type=_controllers,
        default=",".join(DEFAULT_CONTROLLERS),
        help="comma-separated controller names or NMPC variant files (.toml, run under the "
        "file's name) besides the expert (default: %(default)s); 'expert' and 'oracle' are "
        "accepted and change nothing",
    )
    from mpc.variants_cli import add_set_option

    add_set_option(p)
    p.add_argument(
        "--disturbance", choices=DISTURBANCES, help="plant preset (default: calm; not with --suite)"
    )
    p.add_argument(
        "--suite",
        choices=SUITES,
        help="run a matrix of plant conditions x controllers instead; generalisation: on both "
        "harbour families (see docs/benchmark.md)",
    )
    p.add_argument(
        "--conditions",
        metavar="FILE",
        help="TOML file of [[condition]] tables: run them after --suite's, or alone",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"with --suite: {QUICK_SCENARIOS} scenarios per cell",
    )
    p.add_argument(
        "--oracle", action="store_true", help="with --suite: add the oracle row (off by default)"
    )
    p.add_argument("--model", help="reward model checkpoint (default: the shipped model)")
    from asv.cli import add_family_options, add_traffic_option

    add_family_options(p, ("paper", "varied"))
    add_traffic_option(p)
    p.add_argument(
        "--workers",
        type=cpus_arg("--workers"),
        default=DEFAULT_WORKERS,
        help="episodes run in parallel: worker processes, or Ray CPUs of a local Ray runtime "
        "(default: %(default)s; never more than there are episodes to run)",
    )
    p.add_argument(
        "--engine",
        default="local",
        choices=ENGINES,
        help="where episodes run: 'local' worker processes or 'ray' tasks (default: "
        "%(default)s); the rows are the same",
    )
    p.add_argument(
        "--address",
        help="with --engine ray: the Ray cluster to join (for example 'auto' or HOST:6379); "
        "default: start a local Ray runtime for the run",
    )
    p.add_argument(
        "--out",
        help="result directory (default: out/bench; with a suite out/suite, with --suite "
        "generalisation out/generalisation)",
    )
    p.add_argument("--json", help="write the summary here too")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle row")
    p.add_argument(
        "--max-time",
        type=max_time_arg,
        help="episode time limit, s (default: 150 for the paper family, 300 otherwise)",
    )
    p.add_argument(
        "--provider",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE (which registers controllers) in every process; repeatable",
    )
    p.add_argument("--fresh", action="store_true", help="discard earlier results in --out")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--no-gif", action="store_true", help="write no animation")
    p.add_argument(
        "--mcap-dir",
        metavar="DIR",
        help="also write each scenario's rows as MCAP for Foxglove (docs/logs.md)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from asv.atomic import check_output_file
    from asv.cli import check_model_option, harbour_option, write_json
    from benchmarks.docking import run_benchmark
    from benchmarks.report import max_time_warning, terminal_table

    suite = args.suite is not None or args.conditions is not None
    _check_suite_options(args, suite)
    harbour = harbour_option(args)
    check_model_option(args.model)  # now, even when no row reads it (expert, oracle...)
    if args.mcap_dir:
        from asv.atomic import check_output_dir
        from asv.errors import ConfigurationError

        if suite:
            raise ConfigurationError("--mcap-dir goes with one benchmark, not a suite")
        check_output_dir(args.mcap_dir, "--mcap-dir")
    config = _bench_config(args, suite, harbour)
    if args.json:
        check_output_file(args.json, "--json")
    if suite:
        return _suite(args, config)
    early = max_time_warning(config.family, harbour, config.max_time)
    if early:
        print(f"asvdock: warning: {early}", file=sys.stderr)
    summary = run_benchmark(
        config,
        args.out or "out/bench",
        workers=args.workers,
        progress=not args.no_progress,
        fresh=args.fresh,
        figures=not args.no_figures,
        gif=not args.no_gif,
        engine=args.engine,
        address=args.address,
    )
    if args.mcap_dir:  # the rows as stored: trace and force samples (benchmarks.mcap_out)
        from benchmarks.mcap_out import write_bench_mcap

        mcaps = write_bench_mcap(args.out or "out/bench", args.mcap_dir, config)
        summary["files"]["mcap"] = [str(p) for p in mcaps]
    run = summary["run"]
    if run["moved_stale_results_to"]:
        print(f"results of other code moved to {run['moved_stale_results_to']}; ran afresh")
    for warning in summary.get("warnings", [])[1 if early else 0 :]:  # early one said already
        print(f"asvdock: warning: {warning}", file=sys.stderr)
    print(terminal_table(summary))
    if config.traffic:
        from benchmarks.report import traffic_table

        print(traffic_table(summary))
    print(
        f"{run['episodes_run']} episodes run{_stale_note(run)}, {run['episodes_resumed']} "
        f"resumed, in {run['episodes_wall_time_s']:.0f} s; report {summary['files']['report_md']}"
    )
    write_json(args.json, summary)
    return 0


def _bench_config(args: argparse.Namespace, suite: bool, harbour) -> Any:
    """The :class:`~benchmarks.config.BenchConfig` of ``asvdock bench``'s options (the rows
    resolved, their specs' warnings printed)."""
    from asv.families import episode_time_limit
    from benchmarks.docking import BenchConfig
    from benchmarks.rows import resolve_rows
    from mpc.config import spec_warnings

    scenarios = args.scenarios
    if scenarios is None:
        from benchmarks.settings import QUICK_SCENARIOS, SUITE_DEFAULT_SCENARIOS, SUITE_SCENARIOS

        per_suite = SUITE_DEFAULT_SCENARIOS.get(args.suite, SUITE_SCENARIOS)
        scenarios = (QUICK_SCENARIOS if args.quick else per_suite) if suite else None
        scenarios = DEFAULT_SCENARIOS if scenarios is None else scenarios
    controllers, specs = resolve_rows(args.controllers, args.overrides)
    for spec in specs:
        for warning in spec_warnings(spec):
            print(f"asvdock: warning: {warning}", file=sys.stderr)
    return BenchConfig(
        scenarios=scenarios,
        seed=args.seed,
        split=args.split,
        controllers=controllers,
        specs=specs,
        overrides=tuple(args.overrides),
        oracle=args.oracle if suite else not args.no_oracle,
        disturbance=args.disturbance or "calm",
        model=args.model,
        max_time=episode_time_limit(args.family or "paper", harbour)
        if args.max_time is None
        else args.max_time,
        providers=tuple(args.provider),
        family=args.family or "paper",
        harbour=harbour,
        traffic=args.traffic,
    )


def _stale_note(run: dict) -> str:
    """`` (K of them again: ...)`` when stored rows were rerun because their definition changed."""
    stale = run.get("episodes_rerun_stale", 0)
    if not stale:
        return ""
    return f" ({stale} of them again: their variant, model, harbour or conditions changed)"


def _check_suite_options(args: argparse.Namespace, suite: bool) -> None:
    from asv.errors import ConfigurationError
    from benchmarks.settings import SUITE_FAMILIES

    families = SUITE_FAMILIES.get(args.suite)
    if families:
        for option, value in (("--family", args.family), ("--harbour", args.harbour)):
            if value is not None:
                raise ConfigurationError(
                    f"{option} picks the harbours: --suite {args.suite} runs the families "
                    f"{' and '.join(families)} itself"
                )
    if suite and args.disturbance is not None:
        raise ConfigurationError(
            "--disturbance is a plant preset: a suite sets the plant per condition"
        )
    if suite and args.no_oracle and args.oracle:
        raise ConfigurationError("--oracle and --no-oracle contradict each other")
    if not suite:
        given = [o for o, on in (("--quick", args.quick), ("--oracle", args.oracle)) if on]
        if given:
            raise ConfigurationError(f"{' and '.join(given)} only go with --suite or --conditions")
    if args.quick and args.scenarios is not None:
        raise ConfigurationError("--quick sets the scenarios per condition: drop --scenarios")


def _suite(args: argparse.Namespace, config) -> int:
    from asv.cli import write_json
    from asv.conditions import SUITES, load_conditions
    from benchmarks.settings import SUITE_FAMILIES, SUITE_OUT
    from benchmarks.suite import SuiteConfig, run_suite, suite_table

    conditions = SUITES[args.suite] if args.suite else ()
    if args.conditions:
        conditions = (*conditions, *load_conditions(args.conditions))
    name = "+".join(n for n in (args.suite, args.conditions and "file") if n)
    suite = SuiteConfig(
        conditions=tuple(conditions),
        bench=config,
        name=name,
        families=SUITE_FAMILIES.get(args.suite, ()),
        max_time=args.max_time,  # None: bench's, or each family's own limit
    )
    summary = run_suite(
        suite,
        args.out or SUITE_OUT.get(args.suite, "out/suite"),
        workers=args.workers,
        progress=not args.no_progress,
        fresh=args.fresh,
        figures=not args.no_figures,
        engine=args.engine,
        address=args.address,
    )
    run = summary["run"]
    for moved in run["moved_stale_results_to"]:
        print(f"results of other code moved to {moved}; ran afresh")
    print(suite_table(summary))
    if summary.get("families"):
        from benchmarks.suite import overall_table, worst_lines

        print(overall_table(summary))
        print("worst cells:", *worst_lines(summary), sep="\n")
    print(
        f"{run['episodes_run']} episodes run, {run['episodes_resumed']} resumed, in "
        f"{run['episodes_wall_time_s']:.0f} s; report {summary['files']['report_md']}"
    )
    write_json(args.json, summary)
    return 0
