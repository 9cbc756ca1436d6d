"""Reading small torch checkpoints that a user may hand in (untrusted input).

:func:`read_checkpoint` bounds the file's size and loads it with ``weights_only`` (no pickled
objects, no code); :func:`load_checked_state` copies weights into a network of this project's
own architecture only when their names and shapes are exactly the network's, so a file cannot
ask for a layer width of its own. Used by the baselines' checkpoints (:mod:`irl.bc`,
:mod:`irl.ppo`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from asv.errors import AsvError, ConfigurationError

__all__ = ["checkpoint_option", "load_checked_state", "read_checkpoint", "run_command"]


def read_checkpoint(path: str | Path, what: str, version: int, max_bytes: int) -> dict[str, Any]:
    """The payload (a dict with ``version == version``) of the checkpoint at ``path``.

    Raises
    ------
    ConfigurationError
        One line naming the file: missing, larger than ``max_bytes``, unreadable with
        ``weights_only``, not a dict, or another version.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"{path}: no {what} checkpoint")
    if path.stat().st_size > max_bytes:
        raise ConfigurationError(
            f"{path}: {path.stat().st_size} bytes, larger than a {what} checkpoint can be "
            f"({max_bytes} bytes)"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same one line
        raise ConfigurationError(
            f"{path}: not a {what} checkpoint ({type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("version") != version:
        raise ConfigurationError(f"{path}: not a {what} checkpoint of version {version}")
    return payload


def load_checked_state(module: torch.nn.Module, state: Any, path: str | Path, what: str) -> None:
    """Copy ``state`` into ``module`` if its names and shapes are exactly the module's.

    Raises
    ------
    ConfigurationError
        One line naming the file and the first weight that does not fit.
    """
    expected = module.state_dict()
    if not isinstance(state, dict) or set(state) != set(expected):
        raise ConfigurationError(f"{path}: the weights are not those of a {what} network")
    for key, tensor in expected.items():
        value = state[key]
        if not isinstance(value, torch.Tensor) or value.shape != tensor.shape:
            raise ConfigurationError(f"{path}: weight {key!r} has the wrong shape")
    module.load_state_dict(state)


def checkpoint_option(name: str, options: Mapping[str, Any], default: Path) -> Path:
    """The checkpoint a baseline controller's registry factory was asked for: ``path=``, else
    ``default``; the benchmark's ``model=`` (a reward model) is ignored, anything else refused.
    """
    options = dict(options)
    options.pop("model", None)  # the benchmark's reward-model option means nothing here
    path = options.pop("path", None)
    if options:
        raise ConfigurationError(f"unknown {name} option(s) {sorted(options)}")
    return Path(path) if path is not None else default


def run_command(prog: str, body: Callable[[], int]) -> int:
    """Run a ``python -m`` training command: a bad setting, file or path is one line on stderr
    and exit status 2 (argparse's own errors already exit 2)."""
    try:
        return body()
    except (AsvError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
