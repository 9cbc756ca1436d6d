"""``asvdock import`` (demonstrations from rosbag2 logs) and ``asvdock sample-log``.

::

    asvdock import BAG [BAG ...] --harbour FILE --out DIR [--goal-bay N|auto]
                   [--odom-topic /odom] [--wrench-topic /cmd_wrench] [--stamps header|log]
                   [--frame enu|ned] [--origin X,Y,YAW] [--max-gap 1.0] [--max-speed 2.0]
                   [--on-problem refuse|cut] [--n-test N] [--json PATH] [--no-progress]
    asvdock sample-log --out DIR [--n-train 200] [--n-test 20] [--seed 0] [--harbour FILE]
                   [--data DIR] [--storage mcap|sqlite3] [--clean] [--workers 1]
                   [--json PATH] [--no-progress]

``import`` writes a dataset (``DIR/train.npz``, ``DIR/test.npz``, ``DIR/manifest.json``, as
``asvdock generate`` does; the manifest's ``import`` section has every bag's report); it prints
one line per bag that had a cut or was left out, then a summary. Its JSON summary has the keys
``out``, ``train``, ``test`` (demonstrations), ``left_out`` (bags), ``cuts`` (problems cut, by
kind) and ``bags`` (the reports). ``sample-log`` writes the sample log (:mod:`asv.logs.sample`);
its JSON summary is ``sample.json``. See docs/logs.md.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from typing import Any

MAX_GOAL_BAY = 1000


def register(subparsers: Any) -> None:
    """Declare ``import`` and ``sample-log`` (imports happen when they run)."""
    from asv.cli import cpus_arg, fraction_arg, int_range, positive_float, seed_arg  # noqa: PLC0415

    p = subparsers.add_parser(
        "import",
        help="demonstrations from rosbag2/MCAP logs (odometry + commanded wrench)",
        description="Read rosbag2 logs (sqlite3 or MCAP) of a vessel's odometry and commanded "
        "wrench and write them as a dataset of demonstrations (docs/logs.md).",
    )
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories, .mcap or .db3")
    p.add_argument("--harbour", required=True, metavar="FILE", help="the harbour (TOML)")
    p.add_argument("--out", required=True, help="dataset directory (new, empty or a dataset)")
    p.add_argument(
        "--goal-bay",
        type=_goal_bay,
        default=None,
        metavar="N|auto",
        help="the bay every log docks in (default: auto, the free bay each log docks in first)",
    )
    p.add_argument("--odom-topic", default="/odom", help="nav_msgs/Odometry topic")
    p.add_argument("--wrench-topic", default="/cmd_wrench", help="Wrench(Stamped) topic")
    p.add_argument(
        "--stamps",
        choices=("header", "log"),
        default="header",
        help="message time: header.stamp (default) or the bag's receive time",
    )
    p.add_argument(
        "--frame",
        choices=("enu", "ned"),
        default="enu",
        help="the log's conventions: enu (ROS, REP 103: ENU world, FLU body) or ned (NED, FRD)",
    )
    p.add_argument(
        "--origin",
        type=_origin,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,YAW",
        help="pose of the log's world frame in the harbour's: m, m, rad (default 0,0,0)",
    )
    p.add_argument("--max-gap", type=positive_float, default=1.0, help="longest silence, s")
    p.add_argument(
        "--max-speed", type=positive_float, default=2.0, help="faster odometry is an outlier, m/s"
    )
    p.add_argument(
        "--on-problem",
        choices=("refuse", "cut"),
        default="refuse",
        help="refuse a log with a problem (default) or cut it as documented",
    )
    p.add_argument(
        "--n-test", type=int_range(0, 10_000), default=0, help="the last N bags: test split"
    )
    p.add_argument("--json", help="write a summary here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_import)

    s = subparsers.add_parser(
        "sample-log",
        help="write expert demonstrations as rosbag2 logs with a real logger's imperfections",
        description="Record expert demonstrations and write each as a rosbag2 (odometry at "
        "20 Hz with noise, dropped messages, stamp jitter; the commanded wrench): the sample "
        "log of docs/logs.md.",
    )
    s.add_argument("--out", required=True, help="directory of the sample log (new or empty)")
    s.add_argument("--n-train", type=int_range(0, 100_000), default=200)
    s.add_argument("--n-test", type=int_range(0, 100_000), default=20)
    s.add_argument("--seed", type=seed_arg, default=0)
    s.add_argument("--harbour", metavar="FILE", help="harbour file (default: the sample's)")
    s.add_argument("--data", help="write this dataset's demonstrations instead of recording")
    s.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    s.add_argument("--drop", type=fraction_arg, default=0.05, help="message loss probability")
    s.add_argument("--jitter", type=_jitter, default=0.02, help="stamp jitter, s (at most 0.05)")
    s.add_argument("--clean", action="store_true", help="no noise, loss, jitter or tail")
    s.add_argument("--workers", type=cpus_arg("--workers"), default=1)
    s.add_argument("--json", help="write sample.json here too")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=run_sample_log)


def _goal_bay(text: str) -> int | None:
    if text == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a bay number or auto, got {text[:40]!r}") from None
    if not 0 <= value <= MAX_GOAL_BAY:
        raise argparse.ArgumentTypeError(f"a bay number 0-{MAX_GOAL_BAY} or auto, got {value}")
    return value


def _origin(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"wants X,Y,YAW (m, m, rad), got {text[:60]!r}")
    if max(abs(values[0]), abs(values[1])) > 1000 or abs(values[2]) > 4 * math.pi:
        raise argparse.ArgumentTypeError("|X|, |Y| must be <= 1000 m and |YAW| <= 4 pi rad")
    return values  # type: ignore[return-value]


def _jitter(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text[:40]!r}") from None
    # Beyond half the odometry's 50 ms period, jittered stamps would swap their order.
    if not 0 <= value <= 0.05:
        raise argparse.ArgumentTypeError(f"must be 0 to 0.05 s, got {text[:40]!r}")
    return value


def run_import(args: argparse.Namespace) -> int:
    """Import the bags; 0 when a dataset was written."""
    from pathlib import Path  # noqa: PLC0415

    from asv.cli import check_json_option, write_json  # noqa: PLC0415
    from asv.dataset import check_dataset_dir  # noqa: PLC0415
    from asv.errors import ConfigurationError, DatasetError  # noqa: PLC0415
    from asv.harbour_file import load_harbour  # noqa: PLC0415
    from asv.logs.frames import LogFrame  # noqa: PLC0415
    from asv.logs.importer import MAX_BAGS, ImportConfig, check_harbour, import_bags  # noqa: PLC0415

    check_dataset_dir(args.out)
    check_json_option(args.json)
    if len(args.bags) > MAX_BAGS:
        raise ConfigurationError(f"{len(args.bags)} bags, at most {MAX_BAGS} in one import")
    if args.n_test > len(args.bags):
        raise ConfigurationError(f"--n-test {args.n_test}: only {len(args.bags)} bags given")
    missing = [b for b in args.bags if not Path(b).exists()]
    if missing:
        raise DatasetError(
            f"{missing[0]}: no such bag ({len(missing)} of {len(args.bags)} missing)"
        )
    spec = load_harbour(args.harbour)
    if args.max_gap > 60:
        raise ConfigurationError(f"--max-gap {args.max_gap:g} s: at most 60 s")
    config = ImportConfig(
        odometry_topic=args.odom_topic,
        wrench_topic=args.wrench_topic,
        frame=LogFrame(args.frame, args.origin),
        stamps=args.stamps,
        max_gap_s=args.max_gap,
        max_speed_mps=args.max_speed,
        on_problem=args.on_problem,
        goal_bay=args.goal_bay,
    )
    check_harbour(spec, config)
    manifest, reports = import_bags(
        args.bags, args.out, spec, config, args.n_test, progress=not args.no_progress
    )
    cuts: Counter = Counter()
    for report in reports:
        for problem in report.problems:
            cuts[problem.kind] += 1
            what = "left out" if problem.kind == "no_dock" else "cut"
            print(f"{report.path}: {what}: {problem.line()}")
    train, test = (manifest["splits"][s]["count"] for s in ("train", "test"))
    left_out = manifest["import"]["left_out"]
    print(
        f"wrote {args.out}: {train} train and {test} test demonstrations from {len(reports)} "
        f"bags ({len(left_out)} left out; cuts {dict(sorted(cuts.items())) or 'none'})"
    )
    write_json(
        args.json,
        {
            "out": str(args.out),
            "train": train,
            "test": test,
            "left_out": left_out,
            "cuts": dict(sorted(cuts.items())),
            "bags": [r.to_dict() for r in reports],
        },
    )
    return 0


def run_sample_log(args: argparse.Namespace) -> int:
    """Write the sample log."""
    from asv.cli import check_json_option, write_json  # noqa: PLC0415
    from asv.dataset import load_manifest  # noqa: PLC0415
    from asv.harbour_file import load_harbour  # noqa: PLC0415
    from asv.logs.sample import (  # noqa: PLC0415
        SAMPLE_HARBOUR,
        LoggerModel,
        check_sample_dir,
        write_sample_log,  # noqa: PLC0415
    )
    from asv.untrusted import read_text  # noqa: PLC0415

    check_sample_dir(args.out)
    check_json_option(args.json)
    text = SAMPLE_HARBOUR
    if args.harbour:
        load_harbour(args.harbour)  # checks it, with its one-line errors
        text = read_text(args.harbour, "harbour file")
    if args.data:
        load_manifest(args.data)
    storage = {"storage": args.storage}
    if args.clean:
        logger = LoggerModel.clean(**storage)
    else:
        logger = LoggerModel(drop=args.drop, jitter_s=args.jitter, **storage)
    sample = write_sample_log(
        args.out,
        n_train=args.n_train,
        n_test=args.n_test,
        seed=args.seed,
        harbour_text=text,
        logger=logger,
        workers=args.workers,
        progress=not args.no_progress,
        data=args.data,
    )
    print(
        f"wrote {args.out}: {len(sample['bags'])} bags ({sample['n_train']} train, "
        f"{sample['n_test']} test), harbour {args.out}/harbour.toml"
    )
    write_json(args.json, sample)
    return 0
