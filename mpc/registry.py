"""The registered NMPC variants: the TOML files shipped in ``mpc/variants/``.

Each ``mpc/variants/<name>.toml`` is one :class:`~mpc.config.ControllerSpec`, read with
:func:`mpc.config.load_spec` (the files are package data, installed with the package); they
are the single source of the variants. :data:`VARIANTS` maps each name to its spec;
:mod:`mpc.providers` registers every variant by that name in the controller registry
(:mod:`asv.controllers`). A new variant is a new file here, most often an overlay of
``mpc-learned`` or ``mpc-handcrafted`` (``extends``); see docs/mpc.md for what each one shows.
It imports only :mod:`mpc.config`: :mod:`mpc.controller` imports it, never the other way round.
"""

from __future__ import annotations

from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from asv.errors import ConfigurationError
from mpc.config import ControllerSpec, load_spec

__all__ = ["VARIANTS", "load_variants"]


def load_variants(folder: Traversable | Path | None = None) -> dict[str, ControllerSpec]:
    """Every variant file of ``folder`` (default: the shipped ``mpc/variants``), by name,
    sorted by file name.

    Raises
    ------
    ConfigurationError
        A file that does not load, or whose ``name`` is not its file name.
    """
    out: dict[str, ControllerSpec] = {}
    folder = resources.files("mpc").joinpath("variants") if folder is None else folder
    entries = sorted(folder.iterdir(), key=lambda e: e.name) if folder.is_dir() else []
    for entry in entries:
        if not entry.name.endswith(".toml"):
            continue
        with resources.as_file(entry) as path:
            spec = load_spec(path)
        stem = entry.name.removesuffix(".toml")
        if spec.name != stem:
            raise ConfigurationError(
                f"{entry}: a variant's name must be its file name; got name = "
                f"{spec.name!r} in {entry.name!r}"
            )
        out[spec.name] = spec
    if not out:
        raise ConfigurationError(f"no variant files in {folder} (is the package installed whole?)")
    return out


#: The shipped variants, by name.
VARIANTS: dict[str, ControllerSpec] = load_variants()
