"""Modules that other floors announce through package metadata (entry points).

Floor 1 (``asv``) names no module of a floor above it: the controller providers and the
subcommand modules of ``irl``, ``mpc`` and ``benchmarks`` are listed in ``pyproject.toml``'s
entry-point tables and found here (:func:`asv.controllers.provider_modules`,
:func:`asv.cli.command_modules`).
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import metadata

from asv.errors import ConfigurationError

__all__ = ["announced_modules"]


def announced_modules(group: str, extra: Sequence[str], what: str) -> list[str]:
    """The modules of the entry points in ``group`` (by entry name), then ``extra``, each once.

    Raises
    ------
    ConfigurationError
        No entry point at all: the package's metadata is missing or older than its
        pyproject.toml (reinstall it). ``what`` names what is missing ("controllers").
    """
    points = sorted(metadata.entry_points(group=group), key=lambda p: p.name)
    if not points:
        raise ConfigurationError(
            f"no {what} are announced (entry points {group!r}); reinstall the package: "
            "pip install -e . (or make)"
        )
    return list(dict.fromkeys([*(p.module for p in points), *extra]))
