"""The rows a user asks for: controller names and variant files, with ``--set`` overrides.

``asvdock bench --controllers mpc-learned,my-variant.toml --set effort.weight=5`` runs
``mpc-learned`` and the file's variant (under its ``name``); an override ``KEY=VALUE``
applies to every NMPC row of the run, ``NAME:KEY=VALUE`` to row ``NAME`` alone. A row whose
spec differs from the shipped one (a file, or overrides) travels to the workers as its spec
(:attr:`benchmarks.config.BenchConfig.specs`), and that spec is part of the row's definition,
so an edited file reruns that row's episodes only (:mod:`benchmarks.definitions`).
"""

from __future__ import annotations

from collections.abc import Sequence

from asv.errors import ConfigurationError
from benchmarks.records import EXPERT, ORACLE

__all__ = ["resolve_rows", "split_override"]


def split_override(text: str) -> tuple[str | None, str]:
    """``NAME:KEY=VALUE`` -> ``(NAME, "KEY=VALUE")``; ``KEY=VALUE`` -> ``(None, text)``."""
    head = text.split("=", 1)[0]
    if ":" in head:
        name, rest = text.split(":", 1)
        return name.strip(), rest
    return None, text


def resolve_rows(
    controllers: Sequence[str], overrides: Sequence[str] = ()
) -> tuple[tuple[str, ...], tuple]:
    """Row names and the specs of the rows that are not plain shipped variants.

    Parameters
    ----------
    controllers : sequence of str
        Registered names or variant files (``.toml``/``.yaml``), in table order; ``expert``
        and ``oracle`` are dropped (the runner sets those rows).
    overrides : sequence of str
        ``[NAME:]KEY=VALUE`` assignments (:func:`mpc.config.apply_overrides`).

    Returns
    -------
    names : tuple of str
    specs : tuple of ControllerSpec

    Raises
    ------
    ConfigurationError
        A file that does not load, two rows of one name, an override for a row that is not
        in the run or not an NMPC variant, or one that does not apply to a row it targets.
    """
    from mpc.registry import VARIANTS  # noqa: PLC0415 - casadi-heavy
    from mpc.variants_cli import is_variant_file, resolve_spec  # noqa: PLC0415

    names: list[str] = []
    base: dict[str, object] = {}  # name -> spec of the rows given as files
    for item in controllers:
        if is_variant_file(item):
            spec = resolve_spec(item)
            name = spec.name
            base[name] = spec
        else:
            name = item
        if name in (EXPERT, ORACLE):
            continue
        if name in names:
            raise ConfigurationError(f"--controllers: two rows named {name!r}")
        names.append(name)
    targeted = [split_override(text) for text in overrides]
    nmpc = [n for n in names if n in base or n in VARIANTS]
    for target, text in targeted:
        if target is not None and target not in nmpc:
            raise ConfigurationError(
                f"--set {target}:{text}: {target!r} is not an NMPC row of this run "
                f"(NMPC rows: {', '.join(nmpc) or 'none'})"
            )
        if target is None and not nmpc:
            raise ConfigurationError(f"--set {text}: no NMPC row in this run to apply it to")
    specs = []
    for name in nmpc:
        mine = [text for target, text in targeted if target in (None, name)]
        spec = base.get(name, VARIANTS.get(name))
        if mine:
            from mpc.config import apply_overrides  # noqa: PLC0415

            try:
                spec = apply_overrides(spec, mine)
            except ConfigurationError as exc:
                hint = " (use NAME:KEY=VALUE for one row)" if len(nmpc) > 1 else ""
                raise ConfigurationError(f"row {name!r}: {exc}{hint}") from None
        if name in base or mine:
            specs.append(spec)
    return tuple(names), tuple(specs)
