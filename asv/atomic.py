"""Atomic file writes, and the checks of output paths made before any long work.

Writes go to a temporary file in the same directory, then a rename over the target: a reader
never sees a half-written file, and an interrupted write leaves the old file (or no file) in
place, never a truncated one. :func:`check_output_file` and :func:`check_output_dir` tell a
user at once that an output cannot be written, instead of after hours of generation or
training.

Temporaries carry the writer's process id (``.NAME.PID.XXXXXXXX.tmp``, :func:`temp_prefix`):
a run killed before it could remove its own leaves them behind, and the next write of the
same name removes those of processes that are gone (:func:`remove_stale_temporaries`), never
one of a process still running. A write that fails for lack of space (``ENOSPC``, ``EDQUOT``,
``EROFS``) raises that ``OSError`` with the target's path as its ``filename``, which the
command line reports in one line.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from asv.errors import ConfigurationError

#: errno values of an output that cannot take the data (full disk, quota, read-only file system).
DISK_FULL_ERRNOS = frozenset(
    getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EROFS") if hasattr(errno, name)
)


def temp_prefix(name: str) -> str:
    """Prefix of this process's temporaries for the file or directory ``name``:
    ``.NAME.PID.`` (``tempfile`` adds a random part and the suffix)."""
    return f".{name}.{os.getpid()}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # another user's process (or no such pid here)
        return True
    return True


def remove_stale_temporaries(parent: str | Path, name: str) -> list[Path]:
    """Remove the temporaries of ``name`` in ``parent`` left by processes that are gone.

    Only names this module makes (``.NAME.PID.XXXXXXXX.tmp`` or ``.old``, see
    :func:`temp_prefix`) whose ``PID`` is not a running process; a temporary of a live run, of
    this process, or of another name is never touched. Returns the removed paths.
    """
    parent = Path(parent)
    pattern = re.compile(re.escape(f".{name}.") + r"(\d{1,10})\.[A-Za-z0-9_]+(\.tmp|\.old)")
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or _pid_alive(int(match.group(1))):
            continue
        path = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
        except OSError:  # gone meanwhile, or not ours to remove: leave it
            continue
        removed.append(path)
    return removed


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Call ``write(f)`` on a temporary binary file, then rename it to ``path``.

    Parameters
    ----------
    path : path
        Target file; its directory is created when missing.
    write : callable
        Writes the whole content to the open file it is given.

    Raises
    ------
    OSError
        As the write raised it; for a full disk, a quota or a read-only file system
        (``ENOSPC``, ``EDQUOT``, ``EROFS``) with ``filename`` set to ``path``. ``path`` is then
        as it was before (the old file, or none).
    """
    path = Path(path)
    try:
        _atomic_write(path, write)
    except OSError as exc:
        if exc.errno in DISK_FULL_ERRNOS and exc.filename is None:
            raise OSError(exc.errno, os.strerror(exc.errno), str(path)) from exc
        raise


def _atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, path.name)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path.name), suffix=".tmp")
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
