"""A resumable results file: a JSON header line, then one JSON row per finished unit of work.

The benchmark's ``episodes.jsonl`` (:class:`benchmarks.store.EpisodeStore`) and a training
sweep's ``sweep.jsonl`` (:class:`irl.sweep.SweepStore`) share these rules, written once here:

- a file that is not ours (no header with our ``magic``) is refused and left as it is, even
  with ``fresh``;
- a header of another schema version, or whose types are wrong (settings not a table, code
  not a fingerprint: the code names the file stale rows move to, so no path may hide in it),
  is refused;
- other settings are refused, with the differences in the message (the user asked for
  something else: another ``--out`` or ``--fresh``);
- other code means the rows are stale: the file is moved aside to ``NAME.<old code>.jsonl``
  (``NAME.<old code>.2.jsonl`` and so on: no earlier copy is overwritten) and a new one starts;
- a torn last line (a run killed mid-write) is dropped; a malformed line elsewhere is an
  error naming its line;
- every row is flushed and fsynced before the next unit of work is taken.

A results file is untrusted input (a user may pass in any directory): its size is bounded
before it is read, and every value quoted in a message is cut short.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

from asv.errors import ConfigurationError

__all__ = ["ResultsFile", "short"]

#: A code fingerprint as a header may hold it.
CODE_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: Characters of a file's value quoted in a message.
SHORT_CHARS = 60


def short(value: object) -> str:
    """``repr(value)`` cut to :data:`SHORT_CHARS` characters (a file's values can be any size)."""
    text = repr(value)
    return text if len(text) <= SHORT_CHARS else text[: SHORT_CHARS - 3] + "..."


def free_name(path: Path, code: str) -> Path:
    """``NAME.<code>.jsonl``, or ``NAME.<code>.<n>.jsonl`` with the first free n >= 2."""
    candidate = path.with_name(f"{path.stem}.{code}{path.suffix}")
    n = 2
    while candidate.exists():
        candidate = path.with_name(f"{path.stem}.{code}.{n}{path.suffix}")
        n += 1
    return candidate


class ResultsFile:
    """Open (check, resume or start) a results file; :attr:`rows` holds the stored rows.

    Parameters
    ----------
    path : path
        The file (its folder is made when missing).
    magic : str
        The header's ``magic``: what kind of results file this is.
    what : str
        Its name in messages (``"benchmark results"``, ``"sweep results"``).
    schema_version : int
    settings : dict
        What the rows depend on, compared with the header's (JSON types).
    code : str
        Fingerprint of the code that produces the rows.
    fresh : bool
        Discard the stored rows (a foreign file is still refused).
    max_bytes : int
        Largest file read.
    header_extra : dict, optional
        More header keys for a new file (versions, say); never compared.

    Attributes
    ----------
    rows : list of (int, dict)
        Line number and row of every stored row, in file order (empty after a move or
        ``fresh``).
    moved_stale_to : Path or None
        Where rows of other code went.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        magic: str,
        what: str,
        schema_version: int,
        settings: dict,
        code: str,
        fresh: bool = False,
        max_bytes: int,
        header_extra: dict | None = None,
    ) -> None:
        self.path = Path(path)
        self.magic, self.what, self.schema_version = magic, what, schema_version
        self.max_bytes = max_bytes
        self.rows: list[tuple[int, dict]] = []
        self.moved_stale_to: Path | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and self.path.stat().st_size > 0:
            raw = self._read()
            header = self._header(raw)  # a foreign file is refused, with fresh too
            if not fresh:
                old_code = self._load(raw, header, settings)
                if old_code == code:
                    return
                self.moved_stale_to = free_name(self.path, old_code)
                os.replace(self.path, self.moved_stale_to)
                self.rows = []
        header = {
            "type": "header",
            "magic": magic,
            "schema_version": schema_version,
            "settings": settings,
            "code": code,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **(header_extra or {}),
        }
        with open(self.path, "w") as f:
            f.write(json.dumps(header, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def _read(self) -> bytes:
        size = self.path.stat().st_size
        if size > self.max_bytes:
            raise ConfigurationError(
                f"{self.path}: {size} bytes, larger than a {self.what} file can be "
                f"({self.max_bytes}); use another --out"
            )
        return self.path.read_bytes()

    def _header(self, raw: bytes) -> dict:
        """The header of the file's bytes; refuses (and leaves alone) any other file."""
        first = raw.find(b"\n")
        try:
            header = json.loads(raw[:first]) if first > 0 else None
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
            header = None
        if not isinstance(header, dict) or header.get("magic") != self.magic:
            raise ConfigurationError(
                f"{self.path}: not a {self.what} file (left as it is); use another --out or "
                "move the file away"
            )
        return header

    def _check_header(self, header: dict) -> None:
        if header.get("schema_version") != self.schema_version:
            raise ConfigurationError(
                f"{self.path}: schema version {short(header.get('schema_version'))} is not "
                f"{self.schema_version}; use another --out or --fresh"
            )
        if not isinstance(header.get("settings"), dict):
            got = type(header.get("settings")).__name__
            raise ConfigurationError(
                f"{self.path}: malformed header (settings is a {got}, not a table); use another "
                "--out or --fresh"
            )
        code = header.get("code")
        if not isinstance(code, str) or not CODE_PATTERN.fullmatch(code):
            raise ConfigurationError(
                f"{self.path}: malformed header (code {short(code)} is not a fingerprint); use "
                "another --out or --fresh"
            )

    def _load(self, raw: bytes, header: dict, settings: dict) -> str:
        """Check the header against ``settings``, read the rows; returns the header's code."""
        self._check_header(header)
        old = header["settings"]
        differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        if differ:
            detail = ", ".join(
                f"{k}: {short(old.get(k))} -> {short(settings.get(k))}" for k in differ[:5]
            )
            raise ConfigurationError(
                f"{self.path} holds {self.what} of other settings ({detail}); use another "
                "--out or --fresh to start over"
            )
        end = raw.rfind(b"\n") + 1
        if end < len(raw):  # torn last line: the run stopped while writing it
            with open(self.path, "r+b") as f:
                f.truncate(end)
            raw = raw[:end]
        try:
            lines = raw.decode().splitlines()
        except UnicodeDecodeError as exc:
            raise ConfigurationError(f"{self.path}: not text ({exc})") from None
        for number, line in enumerate(lines[1:], start=2):
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError) as exc:
                raise self.malformed(number, exc) from None
            if not isinstance(row, dict):
                raise self.malformed(number, "not a JSON object")
            self.rows.append((number, row))
        return header["code"]

    def malformed(self, number: int, problem: Any) -> ConfigurationError:
        """The error for a malformed row at line ``number``."""
        return ConfigurationError(f"{self.path}:{number}: malformed row ({problem})")

    def append(self, row_type: str, row: dict[str, Any]) -> None:
        """Write one row (``{"type": row_type, **row}``) and make it durable."""
        with open(self.path, "a") as f:
            f.write(json.dumps({"type": row_type, **row}, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
