"""The ``asvdock`` command line.

Every command exits with status 2 and one line ``asvdock: error: ...`` on stderr on bad input
(checked before any long work starts, output paths included) and on an output that cannot
take the data (a full disk, a quota, a read-only file system), with 130 and ``asvdock:
interrupted`` on Ctrl-C (wherever and however often it comes, see :class:`_CtrlC`), and every
command that produces results can write a JSON summary (``--json PATH``).

For command modules: declare numbers with the argument types below, each with its limit
(:func:`seed_arg`, :func:`positive_int`, :func:`int_range`, :func:`max_time_arg`,
:func:`fraction_arg`, :func:`cpus_arg` for workers and threads), check ``--model`` with
:func:`check_model_option`, and every output path with :func:`check_output_file`,
:func:`check_output_dir` or :func:`check_figure_file` first thing in the command.
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from asv.atomic import DISK_FULL_ERRNOS, atomic_write, check_output_dir, check_output_file
from asv.errors import AsvError, ConfigurationError

__all__ = [
    "MAX_COUNT",
    "MAX_DEMONSTRATIONS",
    "MAX_EPISODE_TIME_S",
    "MAX_SEED",
    "MIN_EPISODE_TIME_S",
    "add_family_options",
    "add_traffic_option",
    "available_cpus",
    "build_parser",
    "check_figure_file",
    "check_json_option",
    "check_model_option",
    "check_output_dir",
    "check_output_file",
    "cpus_arg",
    "fraction_arg",
    "harbour_option",
    "int_range",
    "main",
    "max_time_arg",
    "one_line",
    "positive_float",
    "positive_int",
    "seed_arg",
    "write_json",
]

# Modules that add subcommands: each has ``register(subparsers)``, which only declares its
# arguments (heavy imports such as torch happen when a command runs, not when parsing). They
# are announced as entry points of this group (pyproject.toml's [project.entry-points.
# "asv_docking.commands"], registered by entry name), so floor 1 names no module above it;
# reinstall (pip install -e ., or make) after adding one.
COMMAND_ENTRY_POINTS = "asv_docking.commands"
# Further command modules of floor 1, registered after the entry points' ones (a module named
# in both registers once). A module of a floor above belongs in pyproject.toml instead:
# tests/test_import_floors.py refuses its name here.
COMMAND_MODULES: tuple[str, ...] = (
    "asv.logs.cli",
    "asv.export_cli",
)


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def one_line(text: object) -> str:
    """``text`` as one line: ANSI escape codes removed, line breaks and runs of blanks joined."""
    return " ".join(_ANSI.sub("", str(text)).split())


# ---------------------------------------------------------------------------------- limits
# Every number on the command line has a limit, checked by its argparse type below (so before
# anything is allocated or started): outside it, exit 2 and one line. The README's "Bad
# input" paragraph lists them all.

MAX_SEED = 2**32 - 1
"""Largest seed, dataset seed or scenario index: numpy's 32-bit seed range, which is also the
range of the scenario seeds a dataset draws (:func:`asv.dataset.scenario_seed`)."""

MAX_COUNT = 1_000_000
"""Largest count (epochs, rollouts, ...) that has no tighter limit of its own: a million of
anything this toolkit counts is weeks of CPU time, and lists of that many jobs still fit in
memory."""

MAX_DEMONSTRATIONS = 100_000
"""Largest ``generate --n-train``/``--n-test`` (per split): about a week of RRT* planning on
one core, a few GB of dataset."""

MAX_EPISODE_TIME_S = 3600.0
"""Largest ``--max-time`` (and the Gymnasium env's ``max_time``), s: an hour of simulated
time, 36 000 control steps at 0.1 s (the families' own limits are 150 s and 300 s)."""

MIN_EPISODE_TIME_S = 0.1
"""Smallest ``--max-time`` (and env ``max_time``), s: one control period (a shorter limit
would give an episode of no step at all)."""

_SHOWN = 40  # characters of a refused value quoted in its message


def _shown(text: str) -> str:
    """``text`` quoted, cut to :data:`_SHOWN` characters (a refused value can be any length)."""
    return repr(text if len(text) <= _SHOWN else text[: _SHOWN - 3] + "...")


def _int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:  # also a string of more digits than Python converts (4300)
        raise argparse.ArgumentTypeError(f"not an integer: {_shown(text)}") from None


def _float_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {_shown(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {_shown(text)}")
    return value


def int_range(low: int, high: int) -> Callable[[str], int]:
    """argparse type of an integer in ``[low, high]``."""

    def parse(text: str) -> int:
        value = _int_arg(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"must be an integer from {low} to {high}, got {_shown(text)}"
            )
        return value

    return parse


def seed_arg(text: str) -> int:
    """argparse type of a seed or index: an integer in ``[0, MAX_SEED]`` (numpy's generators
    refuse negative seeds)."""
    return int_range(0, MAX_SEED)(text)


def positive_int(text: str) -> int:
    """argparse type of a count (epochs, rollouts): an integer in ``[1, MAX_COUNT]``."""
    return int_range(1, MAX_COUNT)(text)


def positive_float(text: str) -> float:
    """argparse type of a duration or length: a finite number > 0."""
    value = _float_arg(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {_shown(text)}")
    return value


def max_time_arg(text: str) -> float:
    """argparse type of ``--max-time``: s, a number in ``[MIN_EPISODE_TIME_S,
    MAX_EPISODE_TIME_S]``."""
    value = _float_arg(text)
    if not MIN_EPISODE_TIME_S <= value <= MAX_EPISODE_TIME_S:
        raise argparse.ArgumentTypeError(
            f"must be a time in s from {MIN_EPISODE_TIME_S:g} to {MAX_EPISODE_TIME_S:g}, got "
            f"{_shown(text)}"
        )
    return value


def fraction_arg(text: str) -> float:
    """argparse type of a fraction or probability: a number in ``[0, 1]``."""
    value = _float_arg(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction from 0 to 1, got {_shown(text)}")
    return value


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` without one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def cpus_arg(option: str) -> Callable[[str], int]:
    """argparse type of a number of worker processes or threads (``--workers``, ``--threads``).

    An integer >= 1; more than :func:`available_cpus` is lowered to that number with a
    one-line note on stderr (more processes or threads than CPUs only slow a CPU-bound run
    down, and each worker process costs its own imports' memory). The results never depend on
    it, so a command written on a larger machine still runs, the same, on a smaller one.
    """

    def parse(text: str) -> int:
        value = _int_arg(text)
        if value < 1:
            raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {_shown(text)}")
        cpus = available_cpus()
        if value > cpus:
            print(
                f"asvdock: note: {option} {value}: this process may use {cpus} CPUs; using {cpus}",
                file=sys.stderr,
            )
            return cpus
        return value

    return parse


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
    from asv.rules import load_rules
    from asv.sim import ForceNoise, PlantConfig

    if args.rules is not None and args.expert != "expert-rules":
        raise ConfigurationError("--rules needs --expert expert-rules (the expert that keeps them)")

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
        expert=args.expert,
        **({} if args.rules is None else {"rules": load_rules(args.rules)}),
        traffic=args.traffic,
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


def add_traffic_option(parser: argparse.ArgumentParser) -> None:
    """``--traffic N``: N moving vessels drawn into every scenario (asv.traffic_draw)."""
    from asv.traffic import MAX_DRAWN_TRAFFIC  # noqa: PLC0415

    parser.add_argument(
        "--traffic",
        type=int_range(0, MAX_DRAWN_TRAFFIC),
        default=0,
        metavar="N",
        help="moving vessels drawn into every scenario, seeded by it (0..3, default 0; "
        "docs/traffic.md)",
    )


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


#: ``--model`` values that name a model instead of a file
#: (:func:`mpc.reward_field.resolve_reward_model`).
def check_model_option(model: str | None) -> None:
    """Read and check ``--model`` now (a keyword or a checkpoint), whether or not a controller
    will read it (a bad file is then one line before any work, not a row error or a silently
    unused option). Made by irl's announced factory (:mod:`asv.reward_models`)."""
    if model is not None:
        from asv.reward_models import load_reward_model  # noqa: PLC0415 - torch, when given

        load_reward_model(model)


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


_count = int_range(0, MAX_DEMONSTRATIONS)  # demonstrations of one split


def _version() -> str:
    """The installed distribution's version (``asv-docking``), or ``unknown`` from a bare tree."""
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    try:
        return version("asv-docking")
    except PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="asvdock", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"asvdock {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="record RRT*+PD expert demonstrations")
    gen.add_argument("--out", required=True, help="dataset directory (new, empty or a dataset)")
    gen.add_argument("--n-train", type=_count, default=500)
    gen.add_argument("--n-test", type=_count, default=50)
    gen.add_argument("--seed", type=seed_arg, default=0)
    gen.add_argument("--workers", type=cpus_arg("--workers"), default=1)
    gen.add_argument(
        "--dart-noise",
        type=fraction_arg,
        default=0.0,
        metavar="FRACTION",
        help="DART-style force noise on the executed force, as a fraction of each thrust limit "
        "(0: off; see asv.sim.ForceNoise)",
    )
    gen.add_argument(
        "--expert",
        choices=("expert", "expert-rules"),
        default="expert",
        help="who flies the demonstrations: the paper's RRT*+PD expert (default) or the "
        "harbour-master expert that keeps the harbour rules (asv.expert_rules)",
    )
    gen.add_argument(
        "--rules",
        metavar="FILE",
        help="a TOML file whose [rules] table sets the harbour rules expert-rules keeps (each "
        "rule on or off, its thresholds; default: asv.rules.DEFAULT_RULES; docs/expert.md)",
    )
    gen.add_argument("--json", help="write the manifest here too")
    gen.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_family_options(gen, ("paper", "varied", "mixed"))
    add_traffic_option(gen)
    gen.add_argument(
        "--max-time",
        type=max_time_arg,
        help="episode time limit, s (default: 150 for the paper family, 300 otherwise; at "
        f"most {MAX_EPISODE_TIME_S:g})",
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
    for name in command_modules():
        importlib.import_module(name).register(sub)
    return parser


def command_modules() -> list[str]:
    """The modules that add subcommands: the entry points' (by entry name), then
    :data:`COMMAND_MODULES`, each once (see :func:`asv.entry_points.announced_modules`)."""
    from asv.entry_points import announced_modules  # noqa: PLC0415

    return announced_modules(COMMAND_ENTRY_POINTS, COMMAND_MODULES, "subcommands")


# ----------------------------------------------------------------------------- Ctrl-C
INTERRUPTED = "asvdock: interrupted"
_REARM_S = 0.25  # s between the watchdog's looks at a main thread that may have lost Ctrl-C
_REARM_LOOKS = 2  # looks in a row without the interrupt in flight before it is raised again
# The watchdog raises the interrupt again with a signal of its own: were it SIGINT, a user's
# second Ctrl-C arriving with it would be merged into it (one pending signal, one handler
# call) and taken for the watchdog's, and the process would not end (a CI flake).
_REARM_SIGNAL = signal.SIGUSR2


def _may_raise(frame: FrameType | None) -> bool:
    """Whether the interrupt may be raised in ``frame`` (where a signal handler interrupted
    the main thread): inside :func:`_run`, whose every exception :func:`main` catches, and
    not inside an import (a call of importlib's ``_find_and_load`` on its stack)."""
    inside_run = False
    while frame is not None:
        code = frame.f_code
        if code.co_name == "_find_and_load" and code.co_filename.startswith("<frozen importlib"):
            return False
        inside_run = inside_run or code is _run.__code__
        frame = frame.f_back
    return inside_run


class _CtrlC:
    """Ctrl-C in one :func:`main` call: status 130 and the one line, whatever it interrupts.

    * The first SIGINT sends stderr (file descriptor 2) to ``/dev/null`` and raises
      ``KeyboardInterrupt``: the run stops through its ordinary clean-up (workers terminated,
      temporary files removed), and what a library prints on the way out (CasADi's
      ``WARNING("KeyboardInterruptException")``, Ray's shutdown) never reaches the terminal;
      :func:`main` then restores stderr and prints the line.
    * An interrupt that a library swallows (CasADi catches it in some of its array conversions
      while a controller is built, IPOPT turns it into a failed solve) is raised again: a
      watchdog thread looks every :data:`_REARM_S` whether the main thread still carries the
      ``KeyboardInterrupt`` (it does while it propagates through ``except``/``finally``
      clean-up); after :data:`_REARM_LOOKS` looks without it, it sends the main thread
      :data:`_REARM_SIGNAL` (SIGUSR2, whose handler raises ``KeyboardInterrupt``), until
      :func:`main` has handled it. Every SIGINT is the user's.
    * The interrupt is raised only inside :func:`_run` (the signal handlers look at the stack:
      :func:`_may_raise`); elsewhere the watchdog raises it later, or :func:`main` is past the
      run and returns 130 anyway. Not in :func:`main`'s own frame: the watchdog's signal
      landed there once, between ``except KeyboardInterrupt`` and :meth:`finish`, and the
      exception escaped (Python ended with SIGINT, status -2, nothing printed). Not during an
      import, which it waits for: raised inside the initialisation of a native extension
      module (OMPL's nanobind, torch's pybind11, whose C++ calls back into Python), the
      ``KeyboardInterrupt`` becomes a C++ exception that nothing may catch there, and the
      process aborts (``std::terminate``, status -6, nothing printed); raised between its
      parts, it leaves a module half made, whose C++ teardown at exit can abort too. So
      Ctrl-C while the heavy modules load takes effect once they are loaded (about 2 s on
      the 2-core test machine); a second Ctrl-C ends the process at once.
    * A second SIGINT (the user pressing Ctrl-C again during the clean-up, or at exit) prints
      the line, when it has not been printed, and ends the process at once with 130.

    A SIGINT before :func:`main` starts (the first ~50 ms of the process, while Python starts
    and imports this module) still gets Python's own handling.
    """

    def __init__(self, keep: bool) -> None:
        self.keep = keep  # leave the handler in place after main (the asvdock process itself)
        self.count = 0  # SIGINTs from outside
        self.announced = False
        self._done = threading.Event()
        self._saved_fd: int | None = None
        self._saved_stderr = None
        self._previous = None
        self._installed = threading.current_thread() is threading.main_thread()
        if self._installed:
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._previous_rearm = signal.signal(_REARM_SIGNAL, self._rearm)

    @property
    def interrupted(self) -> bool:
        return self.count > 0

    def _rearm(self, signum: int, frame: FrameType | None) -> None:
        """The watchdog's signal: the first interrupt again (never counted as a Ctrl-C)."""
        if not self._done.is_set() and _may_raise(frame):
            raise KeyboardInterrupt

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count > 1 or self._done.is_set():
            self._announce_raw()
            os._exit(130)
        self._mute_stderr()
        threading.Thread(target=self._watch, name="asvdock-ctrl-c", daemon=True).start()
        if _may_raise(frame):  # else the watchdog raises it later (or main returns 130)
            raise KeyboardInterrupt

    def _watch(self) -> None:
        main_id = threading.main_thread().ident
        looks = 0
        while not self._done.wait(_REARM_S):
            current = sys._current_exceptions().get(main_id)
            if isinstance(current, tuple):  # Python 3.11: (type, value, traceback)
                current = current[1]
            looks = 0 if isinstance(current, KeyboardInterrupt) else looks + 1
            if looks >= _REARM_LOOKS:
                looks = 0
                signal.pthread_kill(main_id, _REARM_SIGNAL)

    def _mute_stderr(self) -> None:
        # Both levels: fd 2 for what C code writes (and sys.stderr's file, normally), and
        # sys.stderr itself where it is no longer fd 2's (a caller's capture).
        self._saved_stderr = sys.stderr
        try:
            sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - closed in _restore_stderr
            self._saved_fd = os.dup(2)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
        except OSError:  # no stderr to mute
            self._saved_fd = None

    def _restore_stderr(self) -> None:
        if self._saved_stderr is not None:
            null, sys.stderr, self._saved_stderr = sys.stderr, self._saved_stderr, None
            if null is not sys.stderr:
                null.close()
        if self._saved_fd is not None:
            try:
                sys.stderr.flush()  # what was buffered goes where it was written: /dev/null
            except (OSError, ValueError):
                pass
            os.dup2(self._saved_fd, 2)
            os.close(self._saved_fd)
            self._saved_fd = None

    def _announce_raw(self) -> None:
        if not self.announced:
            self.announced = True
            fd = 2 if self._saved_fd is None else self._saved_fd
            try:
                os.write(fd, (INTERRUPTED + "\n").encode())
            except OSError:
                pass

    def finish(self, status: int) -> int:
        """Stop the watchdog, restore stderr (and the handler); print the line for 130."""
        self._done.set()
        self._restore_stderr()
        if status == 130 and not self.announced:
            self.announced = True
            print(INTERRUPTED, file=sys.stderr, flush=True)
        if self._installed and not self.keep:
            signal.signal(signal.SIGINT, self._previous)
            signal.signal(_REARM_SIGNAL, self._previous_rearm)
        return status


def _run(argv: list[str] | None) -> int:
    parser = build_parser()  # imports the command modules: inside main's Ctrl-C handling
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, its line already printed)
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except AsvError as exc:
        print(f"asvdock: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno not in DISK_FULL_ERRNOS:
            raise
        where = exc.filename or _file_being_written(exc) or "the output"
        print(f"asvdock: error: {os.strerror(exc.errno).lower()} writing {where}", file=sys.stderr)
        return 2


def _file_being_written(exc: BaseException) -> str | None:
    """The name of the file a failed ``write``/``fsync`` was writing, when the OSError does
    not say (a write on an open file carries no file name): the innermost open file object
    in the failing frames' variables that was opened for writing."""
    frames = []
    tb = exc.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        for value in frame.f_locals.values():
            mode = getattr(value, "mode", "")
            name = getattr(value, "name", None)
            if isinstance(value, io.IOBase) and isinstance(name, str) and set("wax+") & set(mode):
                return name
    return None


def main(argv: list[str] | None = None) -> int:
    """Run ``asvdock`` with ``argv``; returns the exit status.

    0 success, 2 bad input or an output that cannot be written (disk full, quota, read-only
    file system: one line ``asvdock: error: ...``), 130 Ctrl-C (one line ``asvdock:
    interrupted``, however often and wherever it comes: see :class:`_CtrlC`).
    """
    ctrl_c = _CtrlC(keep=argv is None)  # first, before the heavy imports
    try:
        status = _run(argv)
    except KeyboardInterrupt:
        status = 130
    except BaseException:
        if not ctrl_c.interrupted:  # a bug: its traceback, as Python prints it
            ctrl_c.finish(1)
            raise
        status = 130  # whatever the interrupted run raised on its way out
    return ctrl_c.finish(130 if ctrl_c.interrupted else status)


if __name__ == "__main__":
    sys.exit(main())
