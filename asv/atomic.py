"""Atomic file writes, and the checks of output paths made before any long work.

Writes go to a temporary file in the same directory, then a rename over the target: a reader
never sees a half-written file, and an interrupted write leaves the old file (or no file) in
place, never a truncated one. :func:`check_output_file` and :func:`check_output_dir` tell a
user at once that an output cannot be written, instead of after hours of generation or
training.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from asv.errors import ConfigurationError


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Call ``write(f)`` on a temporary binary file, then rename it to ``path``.

    Parameters
    ----------
    path : path
        Target file; its directory is created when missing.
    write : callable
        Writes the whole content to the open file it is given.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file private (0600); give it the usual mode for new files.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _nearest_existing(path: Path) -> Path:
    """``path`` itself or its nearest ancestor that exists (the directory a write would use)."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def _check_can_create_in(directory: Path, path: Path, what: str) -> None:
    """Raise unless a new file can be made in ``directory`` (``path``: the target, for the text).

    A real probe file instead of ``os.access``: it also sees read-only mounts and works for root,
    for whom permission bits do not apply.
    """
    if not directory.is_dir():
        raise ConfigurationError(
            f"{what} {path}: {directory} is a file where a directory is needed"
        )
    try:
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".asvdock-probe-")
    except OSError as exc:
        raise ConfigurationError(
            f"{what} {path}: cannot write in {directory} ({exc.strerror or exc})"
        ) from exc
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | Path, what: str = "output") -> Path:
    """Check, before any work, that a file can be written (atomically) at ``path``.

    Nothing is created. Missing parent directories are fine (writers create them) as long as
    the nearest existing ancestor is a writable directory.

    Parameters
    ----------
    path : path
        The file to be written.
    what : str
        How the path was given (``"--json"``), for the message.

    Raises
    ------
    ConfigurationError
        ``path`` is a directory, a file stands where a directory is needed, or the directory
        cannot be written.
    """
    path = Path(path)
    if str(path) in ("", "."):
        raise ConfigurationError(f"{what}: an empty path is not a file name")
    if path.is_dir():
        raise ConfigurationError(f"{what} {path}: is a directory; give a file name")
    _check_can_create_in(_nearest_existing(path.parent), path, what)
    return path


def check_output_dir(path: str | Path, what: str = "output directory") -> Path:
    """Check, before any work, that ``path`` is (or can be made) a writable directory.

    Nothing is created.

    Raises
    ------
    ConfigurationError
        ``path`` or one of its ancestors is a file, or the directory cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigurationError(f"{what} {path}: is a file; give a directory")
    _check_can_create_in(_nearest_existing(path), path, what)
    return path
