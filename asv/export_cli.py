"""``asvdock export``: the demonstrations of a dataset in another format (Minari)."""

from __future__ import annotations

import argparse

from asv.cli import check_json_option, write_json

# Light to import (the parser reads it); asv.export imports numpy and, when run, Minari.
FORMATS = ("minari",)


def register(sub) -> None:
    ex = sub.add_parser(
        "export", help="the demonstrations as a dataset of another library (Minari)"
    )
    ex.add_argument("--format", required=True, choices=FORMATS, help="minari")
    ex.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    ex.add_argument(
        "--out",
        required=True,
        metavar="NAME",
        help="Minari dataset id, [NAMESPACE/]NAME-vVERSION (for example asv-docking/mixed-v0); "
        "must be new",
    )
    ex.add_argument(
        "--root",
        default=None,
        metavar="DIR",
        help="Minari datasets root to write under (default: $MINARI_DATASETS_PATH, else "
        "~/.minari/datasets)",
    )
    ex.add_argument("--split", default="train", choices=("train", "test"))
    ex.add_argument("--json", help="write a summary here")
    ex.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from asv.export import check_export_target, export_minari

    check_export_target(args.out, args.root)
    check_json_option(args.json)
    result = export_minari(args.data, args.out, root=args.root, split=args.split)
    print(
        f"wrote Minari dataset {result.dataset_id}: {result.episodes} episodes, "
        f"{result.steps} steps ({args.split} split of {args.data}) -> {result.path}"
    )
    write_json(
        args.json,
        {
            "format": args.format,
            "dataset_id": result.dataset_id,
            "path": str(result.path),
            "split": args.split,
            "episodes": result.episodes,
            "steps": result.steps,
            "env_id": "asv-docking/Dock-v0",
            "env_kwargs": result.env_kwargs,
            "replayable_episodes": result.replayable_episodes,
        },
    )
    return 0
