"""``asvdock controllers`` and ``asvdock show``: what can run, and what exactly a variant is.

::

    asvdock controllers                       # every registered controller, one line each
    asvdock show NAME|FILE [--set KEY=VALUE]  # a variant's resolved spec, as TOML

``show`` prints the spec that ``dock`` and ``bench`` would run, ``--set`` overrides applied
(:func:`mpc.config.apply_overrides`), in the form :func:`mpc.config.load_spec` reads: copy it
to a file, change a line, and pass the file to ``dock --controller`` or ``bench
--controllers``. Warnings about the spec (:func:`mpc.config.spec_warnings`) go to stderr.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["controller_lines", "controller_table", "register", "resolve_spec"]

VARIANT_SUFFIXES = (".toml", ".yaml", ".yml")


def register(subparsers: Any) -> None:
    """Add the ``controllers`` and ``show`` subcommands (declarations only)."""
    listing = subparsers.add_parser("controllers", help="list every registered controller")
    listing.add_argument("--json", help="write the list here too (name, kind, description)")
    listing.set_defaults(func=run_controllers)
    show = subparsers.add_parser("show", help="print a variant's resolved spec as TOML")
    show.add_argument("name", metavar="NAME|FILE", help="an NMPC variant name or variant file")
    add_set_option(show)
    show.set_defaults(func=run_show)


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): one value of a variant, e.g.
    ``terms.heading_alignment.weight=0`` (see :func:`mpc.config.apply_overrides`)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="[NAME:]KEY=VALUE",
        help="override one value of an NMPC variant, e.g. terms.effort.weight=5 (repeatable; "
        "NAME: limits it to one controller of the run); see 'asvdock show NAME'",
    )


def is_variant_file(name: str) -> bool:
    """Whether a controller argument names a variant file rather than a registered name."""
    return name.lower().endswith(VARIANT_SUFFIXES)


def resolve_spec(name: str, overrides: tuple[str, ...] | list[str] = ()):
    """The :class:`~mpc.config.ControllerSpec` of a variant name or file, overrides applied.

    Raises
    ------
    ConfigurationError
        Not a variant (a controller without a spec, such as ``expert``), a file that does not
        load, or an override that does not apply.
    """
    from asv.errors import ConfigurationError  # noqa: PLC0415
    from mpc.config import apply_overrides, load_spec  # noqa: PLC0415
    from mpc.registry import VARIANTS  # noqa: PLC0415

    if is_variant_file(name):
        spec = load_spec(name)
    elif name in VARIANTS:
        spec = VARIANTS[name]
    else:
        raise ConfigurationError(
            f"{name!r} is not an NMPC variant (its behaviour is code, not a spec); variants: "
            f"{', '.join(VARIANTS)}"
        )
    return apply_overrides(spec, list(overrides)) if overrides else spec


def controller_table() -> list[dict[str, str]]:
    """Every registered controller: ``name``, ``kind`` (``variant``: an NMPC spec that
    ``show`` prints; ``code``: a controller class) and a one-line ``description``."""
    from asv import controllers  # noqa: PLC0415
    from mpc.registry import VARIANTS  # noqa: PLC0415

    rows = []
    for name in controllers.names():
        if name in VARIANTS:
            kind, text = "variant", VARIANTS[name].description
        else:
            doc = (controllers.factory(name).__doc__ or "").strip()
            kind, text = "code", doc.splitlines()[0] if doc else ""
        rows.append({"name": name, "kind": kind, "description": text})
    return rows


def controller_lines() -> list[str]:
    """``NAME  description`` for every registered controller, names aligned."""
    rows = controller_table()
    width = max(len(row["name"]) for row in rows)
    return [f"{row['name']:<{width}}  {row['description']}".rstrip() for row in rows]


def run_controllers(args: argparse.Namespace) -> int:
    from asv.cli import check_json_option, write_json  # noqa: PLC0415

    check_json_option(args.json)
    print("\n".join(controller_lines()))
    write_json(args.json, {"controllers": controller_table()})
    return 0


def run_show(args: argparse.Namespace) -> int:
    from mpc.config import spec_to_toml, spec_warnings  # noqa: PLC0415

    spec = resolve_spec(args.name, args.overrides)
    for warning in spec_warnings(spec):
        print(f"asvdock: warning: {warning}", file=sys.stderr)
    sys.stdout.write(spec_to_toml(spec))
    return 0
