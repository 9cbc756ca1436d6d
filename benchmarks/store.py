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
import os
import platform
from collections.abc import Iterator
from pathlib import Path

from asv.errors import ConfigurationError
from asv.results_file import ResultsFile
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


def code_fingerprint(model: str | None = None, packages: tuple[str, ...] = CODE_PACKAGES) -> str:
    """A short hash of the code and models that produce results.

    Covers every ``.py`` file of :data:`CODE_PACKAGES`, the files under ``irl/models`` (the
    shipped reward models), the variant files ``mpc/variants/*.toml`` and, when given, the
    ``model`` checkpoint file. Results of other code are never mixed with new ones (see
    :class:`EpisodeStore`). The benchmark passes no ``model``: a user's checkpoint is part of
    the definition of the rows that read it (:mod:`benchmarks.definitions`), so a new one
    reruns those rows only. ``packages`` narrows the code to what produces the results: a
    training sweep's rows depend on ``asv`` and ``irl`` alone, so an edit of the NMPC does not
    retrain them.
    """
    digest = hashlib.sha256()
    for name in packages:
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


#: Largest ``episodes.jsonl`` read (bytes): a row with its arrays is 10-40 kB, so 4 GiB is
#: about 100,000 episodes, ten times the largest bench (10,000 scenarios x the default rows).
MAX_RESULTS_BYTES = 4 << 30


class EpisodeStore:
    """``episodes.jsonl``: a header line, then one line per finished episode (append-only).

    Opening an existing file follows :class:`asv.results_file.ResultsFile`'s rules: a file
    that is not a results file is refused untouched (with ``fresh`` too), other result
    settings are refused, other code (:func:`code_fingerprint`) moves the file aside to
    ``episodes.<old code>.jsonl`` and the run starts afresh, a torn last line is dropped and a
    malformed line elsewhere is an error. With ``definitions`` (row name ->
    :func:`benchmarks.definitions.row_definitions`), a row whose definition differs from its
    row's today is stale: it stays in the file but is not resumed (:attr:`stale` holds its
    key), so exactly the rows an edited variant, model, harbour or conditions file affects
    run again.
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
        # Row name -> what defines its episodes now; a stored row of another definition is
        # stale: left in the file (append-only) but not resumed, so it runs again.
        self.definitions = definitions
        self.records: dict[tuple[int, str], EpisodeRecord] = {}
        self.stale: set[tuple[int, str]] = set()
        self.file = ResultsFile(
            path,
            magic=MAGIC,
            what="benchmark results",
            schema_version=SCHEMA_VERSION,
            settings=settings,
            code=code,
            fresh=fresh,
            max_bytes=MAX_RESULTS_BYTES,
            header_extra={"versions": _versions()},
        )
        self.moved_stale_to = self.file.moved_stale_to
        for number, row in self.file.rows:
            try:
                record = EpisodeRecord.from_dict(row)
            except (TypeError, ValueError, ConfigurationError) as exc:
                raise self.file.malformed(number, exc) from None
            if self._current(record):
                self.records.setdefault(record.key, record)
            else:
                self.stale.add(record.key)
        self.stale -= set(self.records)  # superseded by a later row of today's definition

    def _current(self, record: EpisodeRecord) -> bool:
        """Whether a stored row was produced by what defines its row today."""
        if self.definitions is None or record.controller not in self.definitions:
            return True
        return record.definition == self.definitions[record.controller]

    def append(self, record: EpisodeRecord) -> None:
        """Write one row and make it durable before the next episode is taken."""
        self.file.append("episode", record.to_dict())
        self.records.setdefault(record.key, record)
