"""The ``asvdock`` command line.

Every command exits with status 2 and one line ``asvdock: error: ...`` on stderr on bad input
(checked before any long work starts, output paths included), with 130 and
``asvdock: interrupted`` on Ctrl-C, and every command that produces results can write a JSON
summary (``--json PATH``).

For command modules: declare numbers with the argument types below (:func:`seed_arg`,
:func:`positive_int`) and check every output path with :func:`check_output_file`,
:func:`check_output_dir` or :func:`check_figure_file` first thing in the command.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import re
import sys
from pathlib import Path

from asv.atomic import atomic_write, check_output_dir, check_output_file
from asv.errors import AsvError, ConfigurationError

__all__ = [
    "add_family_options",
    "build_parser",
    "check_figure_file",
    "check_json_option",
    "check_output_dir",
    "check_output_file",
    "harbour_option",
    "main",
    "one_line",
    "positive_float",
    "positive_int",
    "seed_arg",
    "write_json",
]

# Modules that add subcommands: each has ``register(subparsers)``, which only declares its
# arguments (heavy imports such as torch happen when a command runs, not when parsing).
COMMAND_MODULES: tuple[str, ...] = ("irl.cli", "benchmarks.cli", "mpc.cli")


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def one_line(text: object) -> str:
    """``text`` as one line: ANSI escape codes removed, line breaks and runs of blanks joined."""
    return " ".join(_ANSI.sub("", str(text)).split())


def seed_arg(text: str) -> int:
    """argparse type of a seed: an integer >= 0 (numpy's generators refuse negative seeds)."""
    value = _int_arg(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type of a count (threads, epochs, workers): an integer >= 1."""
    value = _int_arg(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """argparse type of a duration or length: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def _int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def figure_formats() -> tuple[str, ...]:
    """File extensions matplotlib can write (``png``, ``pdf``, ``svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase  # noqa: PLC0415

    return tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


def check_figure_file(path: str | Path, what: str = "--out") -> Path:
    """:func:`check_output_file` plus an extension matplotlib can write."""
    path = check_output_file(path, what)
    formats = figure_formats()
    if path.suffix.lower().lstrip(".") not in formats:
        kind = path.suffix or "a name without an extension"
        raise ConfigurationError(
            f"{what} {path}: matplotlib cannot write a figure as {kind}; use one of ."
            + ", .".join(formats)
        )
    return path


def check_json_option(path: str | None) -> None:
    """Check ``--json PATH`` (when given) before the work starts."""
    if path:
        check_output_file(path, "--json")


def write_json(path: str | None, data: dict) -> None:
    """Write a JSON summary (``--json PATH``) atomically, with sorted keys; no-op for None."""
    if path:
        text = json.dumps(data, indent=2, sort_keys=True) + "\n"
        atomic_write(path, lambda f: f.write(text.encode()))


def _generate(args: argparse.Namespace) -> int:
    from asv.dataset import GenerationConfig, check_dataset_dir, generate

    check_dataset_dir(args.out)
    check_json_option(args.json)
    from asv.families import episode_time_limit
    from asv.sim import ForceNoise, PlantConfig

    spec = harbour_option(args)
    family = args.family or "paper"
    max_time = episode_time_limit(family, spec) if args.max_time is None else args.max_time
    config = GenerationConfig(
        n_train=args.n_train,
        n_test=args.n_test,
        seed=args.seed,
        plant=PlantConfig(max_time=max_time, force_noise=ForceNoise(fraction=args.dart_noise)),
        family=family,
        harbour_spec=spec,
    )
    manifest = generate(args.out, config, workers=args.workers, progress=not args.no_progress)
    for split, info in manifest["splits"].items():
        print(
            f"{split}: {info['count']} demonstrations, outcomes {info['outcomes']}, "
            f"{info['planner_failures']} planner failures resampled"
        )
    print(f"wrote {args.out} in {manifest['wall_time_s']:.1f} s")
    write_json(args.json, manifest)
    return 0


def add_family_options(parser: argparse.ArgumentParser, families: tuple[str, ...]) -> None:
    """``--family NAME`` and ``--harbour FILE`` (one or the other; default: the paper family)."""
    parser.add_argument(
        "--family",
        choices=families,
        help="harbour family of the scenarios (default: paper; docs/harbours.md)",
    )
    parser.add_argument(
        "--harbour", metavar="FILE", help="a TOML harbour of your own instead of a family"
    )


def harbour_option(args: argparse.Namespace):
    """The :class:`~asv.families.HarbourSpec` of ``--harbour FILE`` (None without it); refuses
    ``--family`` beside it. Reads and checks the file, so call it before long work starts."""
    if args.harbour is None:
        return None
    if args.family is not None:
        raise ConfigurationError(
            f"--family {args.family} and --harbour {args.harbour}: give one of them"
        )
    from asv.harbour_file import load_harbour  # noqa: PLC0415

    return load_harbour(args.harbour)


def _plot(args: argparse.Namespace) -> int:
    check_figure_file(args.out)
    check_json_option(args.json)
    from asv.plotting import plot_episode

    if args.data and (args.family or args.harbour):
        raise ConfigurationError(
            "--family and --harbour draw a fresh scenario: give them with --seed, not --data"
        )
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
        from asv.families import scenario_for
        from asv.sim import run_episode

        spec = harbour_option(args)
        scenario = scenario_for(args.family or "paper", args.seed, harbour=spec)
        episode = run_episode(scenario, RrtStarPdExpert())
        eta, path, outcome = episode.eta, episode.path, episode.outcome
        duration = episode.duration
    title = (
        f"{scenario.family} seed {scenario.seed}: bays {list(scenario.occupied)} occupied "
        f"(red), goal bay "
        f"{scenario.goal_bay} (green); expert {outcome} after {duration:.1f} s"
    )
    out = plot_episode(scenario, eta, path, args.out, title=title)
    print(f"wrote {out}")
    write_json(
        args.json,
        {
            "figure": str(out),
            "outcome": outcome,
            "seed": scenario.seed,
            "family": scenario.family,
            "duration_s": duration,
        },
    )
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (``--help`` shows usage)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"asvdock: error: {self.prog}: {one_line(message)} (see --help)\n")


def _count(text: str) -> int:
    value = _int_arg(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="asvdock", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="record RRT*+PD expert demonstrations")
    gen.add_argument("--out", required=True, help="dataset directory (new, empty or a dataset)")
    gen.add_argument("--n-train", type=_count, default=500)
    gen.add_argument("--n-test", type=_count, default=50)
    gen.add_argument("--seed", type=seed_arg, default=0)
    gen.add_argument("--workers", type=positive_int, default=1)
    gen.add_argument(
        "--dart-noise",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="DART-style force noise on the executed force, as a fraction of each thrust limit "
        "(0: off; see asv.sim.ForceNoise)",
    )
    gen.add_argument("--json", help="write the manifest here too")
    gen.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_family_options(gen, ("paper", "varied", "mixed"))
    gen.add_argument(
        "--max-time",
        type=positive_float,
        help="episode time limit, s (default: 150 for the paper family, 300 otherwise)",
    )
    gen.set_defaults(func=_generate)

    plot = sub.add_parser("plot", help="draw a scenario with the expert's path and trajectory")
    src = plot.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="dataset directory to take a demonstration from")
    src.add_argument("--seed", type=seed_arg, help="draw a fresh scenario and fly the expert in it")
    plot.add_argument("--split", default="test", choices=("train", "test"))
    plot.add_argument("--index", type=int, default=0)
    plot.add_argument("--out", required=True, help="figure file to write (.png, .pdf, .svg ...)")
    plot.add_argument("--json", help="write a summary here")
    add_family_options(plot, ("paper", "varied"))
    plot.set_defaults(func=_plot)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``asvdock`` with ``argv``; returns the exit status (0, 2 bad input, 130 Ctrl-C)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, its line already printed)
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except AsvError as exc:
        print(f"asvdock: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("asvdock: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
