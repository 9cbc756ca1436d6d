"""Reading files a user passes in (variants, harbours, conditions): bounded, never trusted.

A file a user downloads is untrusted input. Reading one must not allocate without a bound nor
fail with a traceback: :func:`read_toml` refuses a file over :data:`MAX_FILE_BYTES` before it
reads it, a nesting deeper than :data:`MAX_DEPTH` (``tomllib`` recurses once per level, so a
table nested 3,000 deep is a ``RecursionError``) and a string longer than
:data:`MAX_STRING_CHARS`, each with one line that names the file.

What a value may be is each loader's own business; this module bounds the shape, and gives
them one test of a number (:func:`bounded_number`).
"""

from __future__ import annotations

import numbers
import tomllib
from pathlib import Path
from typing import Any

from asv.errors import ConfigurationError

#: Largest file read (bytes). Every shipped variant, harbour and conditions file is under 8 KiB.
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of tables and arrays. The shipped files use at most 4 levels.
MAX_DEPTH = 16
#: Longest string value or key (characters). A loader bounds names further (a harbour name
#: becomes part of file names); this bound is for shape: descriptions run to a few hundred.
MAX_STRING_CHARS = 1000


def bounded_number(value: object, limit: float) -> bool:
    """A real number (not a bool) in [-limit, limit]: finite (nan and inf fail the comparison)
    and compared exactly, so an integer beyond a float's range never overflows."""
    return (
        isinstance(value, numbers.Real) and not isinstance(value, bool) and -limit <= value <= limit
    )


def check_shape(data: Any, where: str) -> None:
    """Refuse nesting deeper than :data:`MAX_DEPTH` and strings over :data:`MAX_STRING_CHARS`.

    Walks iteratively, so the check itself cannot overflow the stack.

    Raises
    ------
    ConfigurationError
        One line: ``where``, and what is too deep or too long.
    """
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ConfigurationError(f"{where}: nested deeper than {MAX_DEPTH} levels")
        if isinstance(value, str):
            if len(value) > MAX_STRING_CHARS:
                raise ConfigurationError(
                    f"{where}: a string of {len(value)} characters (at most {MAX_STRING_CHARS})"
                )
        elif isinstance(value, dict):
            for key, item in value.items():
                stack.append((key, depth + 1))
                stack.append((item, depth + 1))
        elif isinstance(value, list | tuple):
            stack.extend((item, depth + 1) for item in value)


def read_text(path: str | Path, what: str, max_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of a user's file, refused over ``max_bytes`` before it is read.

    Parameters
    ----------
    path : path
        The file.
    what : str
        What the file is, for the message (``"harbour file"``, ``"controller config"``).
    max_bytes : int
        Largest size read.

    Raises
    ------
    ConfigurationError
        One line naming the file: missing, not a regular file, too large, unreadable or not
        UTF-8 text.
    """
    path = Path(path)
    try:
        if not path.is_file():
            raise ConfigurationError(f"{path}: no such {what}")
        size = path.stat().st_size
        if size > max_bytes:
            raise ConfigurationError(
                f"{path}: {size} bytes is too large for a {what} (at most {max_bytes})"
            )
        with path.open("rb") as fh:
            raw = fh.read(max_bytes + 1)  # the file may grow between stat and read
    except OSError as exc:
        raise ConfigurationError(
            f"{path}: cannot read the {what} ({exc.strerror or exc})"
        ) from None
    if len(raw) > max_bytes:
        raise ConfigurationError(f"{path}: too large for a {what} (at most {max_bytes} bytes)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigurationError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); a {what} is UTF-8 text"
        ) from None


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """Parse TOML text with its shape bounded (:func:`check_shape`).

    Raises
    ------
    ConfigurationError
        One line: ``where``, and the parser's message, or what is too deep or too long.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{where}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigurationError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    check_shape(data, where)
    return data


def read_toml(path: str | Path, what: str, max_bytes: int = MAX_FILE_BYTES) -> dict[str, Any]:
    """Read and parse a user's TOML file within the bounds of this module.

    Examples
    --------
    >>> data = read_toml("mpc/variants/mpc-learned.toml", "controller config")  # doctest: +SKIP
    """
    return parse_toml(read_text(path, what, max_bytes), str(path))
