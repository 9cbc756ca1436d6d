"""The benchmark's result file, ``OUT/episodes.jsonl``, and the lock that keeps it to one writer.

See :class:`EpisodeStore` for the file (append-only, resumable, never mixed with rows of other
settings or other code) and :func:`results_lock` for the lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import importlib
import json
import os
import platform
import re
import time
from collections.abc import Iterator
from pathlib import Path

from asv.errors import ConfigurationError
from benchmarks.records import SCHEMA_VERSION, EpisodeRecord

MAGIC = "asv-docking-benchmark"
LOCK_NAME = ".lock"


@contextlib.contextmanager
def results_lock(out_dir: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out_dir`` (``OUT/.lock``, ``flock``) for the block.

    Two runs into one directory would both run every episode and write every row twice; the
    second is refused at once instead of waiting. The lock file holds the owner's pid (for the
    message); the kernel drops the lock when its holder exits, however it exits.

    Raises
    ------
    ConfigurationError
        Another process holds the lock.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise ConfigurationError(f"another benchmark is writing {out} (pid {owner})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("asv-docking", "casadi", "numpy", "torch", "similaritymeasures", "ompl"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


#: Packages whose code determines results; their sources and shipped models are fingerprinted.
CODE_PACKAGES = ("asv", "irl", "mpc", "benchmarks")


def code_fingerprint(model: str | None = None) -> str:
    """A short hash of the code and models that produce results.

    Covers every ``.py`` file of :data:`CODE_PACKAGES`, the files under ``irl/models`` (the
    shipped reward models), the variant files ``mpc/variants/*.toml`` and, when given, the
    ``model`` checkpoint file. Results of other code are never mixed with new ones (see
    :class:`EpisodeStore`). The benchmark passes no ``model``: a user's checkpoint is part of
    the definition of the rows that read it (:mod:`benchmarks.definitions`), so a new one
    reruns those rows only.
    """
    digest = hashlib.sha256()
    for name in CODE_PACKAGES:
        try:
            package = importlib.import_module(name)
        except ImportError:
            continue
        root = Path(package.__file__).parent
        files = sorted(root.rglob("*.py"))
        if name == "irl":
            files += sorted(f for f in (root / "models").glob("*") if f.is_file())
        if name == "mpc":  # the controllers' terms, weights and solver settings
            files += sorted((root / "variants").glob("*.toml"))
        for file in files:
            if "__pycache__" in file.parts:
                continue
            digest.update(f"{name}/{file.relative_to(root).as_posix()}\0".encode())
            digest.update(file.read_bytes())
    if model and Path(model).is_file():
        digest.update(Path(model).read_bytes())
    return digest.hexdigest()[:16]


class EpisodeStore:
    """``episodes.jsonl``: a header line, then one line per finished episode (append-only).

    Opening an existing file checks its header: other result settings are refused (the user
    asked for something else); other code (:func:`code_fingerprint`) means the rows are stale,
    so the file is moved aside to ``episodes.<old code>.jsonl`` (``episodes.<old code>.2.jsonl``
    and so on when that name is taken) and the run starts afresh. A torn last line (a run killed
    mid-write) is dropped, but only once the header shows that the file is ours: a file that is
    not a results file is refused untouched, with ``fresh`` too. A malformed line elsewhere is
    an error. With ``definitions`` (row name -> :func:`benchmarks.definitions.row_definitions`),
    a row whose definition differs from its row's today is stale: it stays in the file but is
    not resumed (:attr:`stale` holds its key), so exactly the rows an edited variant, model,
    harbour or conditions file affects run again.
    """

    def __init__(
        self,
        path: Path,
        settings: dict,
        code: str,
        fresh: bool = False,
        definitions: dict[str, str] | None = None,
    ) -> None:
        self.path = path
        self.records: dict[tuple[int, str], EpisodeRecord] = {}
        # Row name -> what defines its episodes now; a stored row of another definition is
        # stale: left in the file (append-only) but not resumed, so it runs again.
        self.definitions = definitions
        self.stale: set[tuple[int, str]] = set()
        self.moved_stale_to: Path | None = None
        path.parent.mkdir(parents=True, exist_ok=True)
        if fresh and path.exists() and path.stat().st_size > 0:
            self._header(path.read_bytes())  # --fresh discards results, nothing else
        elif path.exists() and path.stat().st_size > 0:
            old_code = self._load(settings)
            if old_code == code:
                return
            self.moved_stale_to = _free_name(path, old_code)
            os.replace(path, self.moved_stale_to)
            self.records, self.stale = {}, set()  # other code: nothing is resumed or "again"
        header = {
            "type": "header",
            "magic": MAGIC,
            "schema_version": SCHEMA_VERSION,
            "settings": settings,
            "code": code,
            "versions": _versions(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        with open(path, "w") as f:
            f.write(json.dumps(header, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def _header(self, raw: bytes) -> dict:
        """The header of a results file's bytes; refuses (and leaves alone) any other file."""
        first = raw.find(b"\n")
        try:
            header = json.loads(raw[:first]) if first > 0 else None
        except (json.JSONDecodeError, UnicodeDecodeError):
            header = None
        if not isinstance(header, dict) or header.get("magic") != MAGIC:
            raise ConfigurationError(
                f"{self.path}: not a benchmark results file (left as it is); use another "
                "--out or move the file away"
            )
        return header

    def _load(self, settings: dict) -> str:
        """Read the rows of an existing file; returns the code fingerprint of its header."""
        raw = self.path.read_bytes()
        header = self._header(raw)
        if header.get("schema_version") != SCHEMA_VERSION:
            raise ConfigurationError(
                f"{self.path}: schema version {_short(header.get('schema_version'))} is not "
                f"{SCHEMA_VERSION}; use another --out or --fresh"
            )
        self._check_header_types(header)
        old = header["settings"]
        differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        if differ:
            detail = ", ".join(
                f"{k}: {_short(old.get(k))} -> {_short(settings.get(k))}" for k in differ[:5]
            )
            raise ConfigurationError(
                f"{self.path} holds results of other settings ({detail}); use another --out "
                "or --fresh to start over"
            )
        end = raw.rfind(b"\n") + 1
        if end < len(raw):  # torn last line: the run stopped while writing it
            with open(self.path, "r+b") as f:
                f.truncate(end)
            raw = raw[:end]
        try:
            lines = raw.decode().splitlines()
        except UnicodeDecodeError as exc:
            raise ConfigurationError(f"{self.path}: not text ({exc})") from exc
        for number, line in enumerate(lines[1:], start=2):
            try:
                record = EpisodeRecord.from_dict(json.loads(line))
            except (json.JSONDecodeError, TypeError, ConfigurationError) as exc:
                raise ConfigurationError(f"{self.path}:{number}: malformed row ({exc})") from exc
            if self._current(record):
                self.records.setdefault(record.key, record)
            else:
                self.stale.add(record.key)
        self.stale -= set(self.records)  # superseded by a later row of today's definition
        return header["code"]

    def _check_header_types(self, header: dict) -> None:
        """Refuse a header whose settings are not a table or whose code is not a fingerprint
        (the code names the file the stale rows are moved to: no path may hide in it)."""
        if not isinstance(header.get("settings"), dict):
            got = type(header.get("settings")).__name__
            raise ConfigurationError(
                f"{self.path}: malformed header (settings is a {got}, not a table); use another "
                "--out or --fresh"
            )
        code = header.get("code")
        if not isinstance(code, str) or not _CODE.fullmatch(code):
            raise ConfigurationError(
                f"{self.path}: malformed header (code {_short(code)} is not a fingerprint); use "
                "another --out or --fresh"
            )

    def _current(self, record: EpisodeRecord) -> bool:
        """Whether a stored row was produced by what defines its row today."""
        if self.definitions is None or record.controller not in self.definitions:
            return True
        return record.definition == self.definitions[record.controller]

    def append(self, record: EpisodeRecord) -> None:
        """Write one row and make it durable before the next episode is taken."""
        with open(self.path, "a") as f:
            f.write(json.dumps({"type": "episode", **record.to_dict()}, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records.setdefault(record.key, record)


_CODE = re.compile(r"[A-Za-z0-9_-]{1,64}")  # a code fingerprint as a header may hold it
_SHORT = 60  # characters of a header value quoted in a message


def _short(value: object) -> str:
    """``repr(value)`` cut to :data:`_SHORT` characters (a header's values can be any size)."""
    text = repr(value)
    return text if len(text) <= _SHORT else text[: _SHORT - 3] + "..."


def _free_name(path: Path, code: str) -> Path:
    """``episodes.<code>.jsonl``, or ``episodes.<code>.<n>.jsonl`` with the first free n >= 2."""
    candidate = path.with_name(f"{path.stem}.{code}{path.suffix}")
    n = 2
    while candidate.exists():
        candidate = path.with_name(f"{path.stem}.{code}.{n}{path.suffix}")
        n += 1
    return candidate
