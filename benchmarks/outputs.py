"""Output paths checked before any work starts: a benchmark must not run for ten minutes and
then fail to write its results."""

from __future__ import annotations

import tempfile
from pathlib import Path

from asv.errors import ConfigurationError


def _existing_ancestor(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path("/")


def _check_writable(directory: Path, option: str, target: Path) -> None:
    # Try it (an unnamed temporary file): permission bits do not tell about read-only file
    # systems, nor about what root may do.
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        raise ConfigurationError(
            f"{option} {target}: cannot write in {directory} ({exc.strerror or exc})"
        ) from None


def check_output_dir(path: str | Path, option: str = "--out") -> None:
    """Refuse a directory that cannot be created or written; creates nothing.

    Raises
    ------
    ConfigurationError
        ``path`` (or a parent of it) is a file, or no file can be written there.
    """
    target = Path(path).absolute()
    base = _existing_ancestor(target)
    if not base.is_dir():
        where = "is a file" if base == target else f"is under {base}, a file"
        raise ConfigurationError(f"{option} {path} {where}, not a directory")
    _check_writable(base, option, Path(path))


def check_output_file(path: str | Path, option: str = "--json") -> None:
    """Refuse a file path that is a directory or cannot be written; creates nothing.

    Raises
    ------
    ConfigurationError
        ``path`` is a directory, a parent of it is a file, or it cannot be written.
    """
    target = Path(path).absolute()
    if target.is_dir():
        raise ConfigurationError(f"{option} {path} is a directory, not a file")
    if target.exists():
        try:
            with open(target, "ab"):
                pass
        except OSError as exc:
            raise ConfigurationError(
                f"{option} {path}: cannot write it ({exc.strerror or exc})"
            ) from None
        return
    base = _existing_ancestor(target.parent)
    if not base.is_dir():
        raise ConfigurationError(f"{option} {path} is under {base}, a file, not a directory")
    _check_writable(base, option, Path(path))
