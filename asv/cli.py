"""The ``asvdock`` command line.

Every command exits non-zero with a one-line error on bad input, and every command that
produces results can write a JSON summary (``--json PATH``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from asv.errors import AsvError

# Modules that add subcommands: each has ``register(subparsers)``, which only declares its
# arguments (heavy imports such as torch happen when a command runs, not when parsing).
COMMAND_MODULES: tuple[str, ...] = ("irl.cli", "benchmarks.cli", "mpc.cli")


def write_json(path: str | None, data: dict) -> None:
    """Write a JSON summary (``--json PATH``) with sorted keys; no-op when ``path`` is None."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def _generate(args: argparse.Namespace) -> int:
    from asv.dataset import GenerationConfig, generate

    config = GenerationConfig(n_train=args.n_train, n_test=args.n_test, seed=args.seed)
    manifest = generate(args.out, config, workers=args.workers, progress=not args.no_progress)
    for split, info in manifest["splits"].items():
        print(
            f"{split}: {info['count']} demonstrations, outcomes {info['outcomes']}, "
            f"{info['planner_failures']} planner failures resampled"
        )
    print(f"wrote {args.out} in {manifest['wall_time_s']:.1f} s")
    write_json(args.json, manifest)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from asv.plotting import plot_episode

    if args.data:
        from asv.dataset import load

        demos = load(args.data, args.split)
        if not 0 <= args.index < len(demos):
            raise AsvError(f"--index {args.index} out of range: {args.split} has {len(demos)}")
        demo = demos[args.index]
        scenario, eta, path, outcome = demo.scenario, demo.eta, demo.path, demo.outcome
        duration = float(demo.t[-1])
    else:
        from asv.expert import RrtStarPdExpert
        from asv.harbour import make_scenario
        from asv.sim import run_episode

        scenario = make_scenario(args.seed)
        episode = run_episode(scenario, RrtStarPdExpert())
        eta, path, outcome = episode.eta, episode.path, episode.outcome
        duration = episode.duration
    title = (
        f"seed {scenario.seed}: bays {list(scenario.occupied)} occupied (red), goal bay "
        f"{scenario.goal_bay} (green); expert {outcome} after {duration:.1f} s"
    )
    out = plot_episode(scenario, eta, path, args.out, title=title)
    print(f"wrote {out}")
    write_json(
        args.json,
        {"figure": str(out), "outcome": outcome, "seed": scenario.seed, "duration_s": duration},
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="asvdock", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="record RRT*+PD expert demonstrations")
    gen.add_argument("--out", required=True, help="dataset directory")
    gen.add_argument("--n-train", type=int, default=500)
    gen.add_argument("--n-test", type=int, default=50)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--workers", type=int, default=1)
    gen.add_argument("--json", help="write the manifest here too")
    gen.add_argument("--no-progress", action="store_true", help="no progress bar")
    gen.set_defaults(func=_generate)

    plot = sub.add_parser("plot", help="draw a scenario with the expert's path and trajectory")
    src = plot.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="dataset directory to take a demonstration from")
    src.add_argument("--seed", type=int, help="draw a fresh scenario and fly the expert in it")
    plot.add_argument("--split", default="test", choices=("train", "test"))
    plot.add_argument("--index", type=int, default=0)
    plot.add_argument("--out", required=True, help="PNG file to write")
    plot.add_argument("--json", help="write a summary here")
    plot.set_defaults(func=_plot)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except AsvError as exc:
        print(f"asvdock: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
