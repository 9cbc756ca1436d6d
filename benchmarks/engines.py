"""Where the benchmark's episodes run: one small interface, two engines.

An engine runs a module-level function over a list of picklable jobs and hands each result to
a callback as it finishes (:meth:`Engine.run`); a job whose worker process died (after one
retry) comes back as :class:`asv.parallel.WorkerDied`. Engines are context managers: what they
start (processes, a Ray runtime) is stopped on exit.

* ``local``: :class:`asv.parallel.ProcessPool`, 'spawn' worker processes on this machine.
* ``ray``: Ray tasks, on a local Ray runtime started for the run or on an existing cluster
  (``address``); see :mod:`benchmarks.ray_engine`. Ray is imported only by this engine.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from asv.errors import ConfigurationError
from asv.parallel import ProcessPool
from benchmarks.settings import ENGINES


class Engine(Protocol):
    name: str
    workers: int

    def __enter__(self) -> Engine: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(
        self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: Callable[[int, Any], None]
    ) -> None:
        """Call ``fn(job)`` for every job; ``on_result(index, result)`` as each finishes."""
        ...


class LocalEngine:
    """Worker processes on this machine (``workers`` 1: in this process), kept for the whole
    run: the benchmark's expert phase and the phase after it share them."""

    name = "local"

    def __init__(self, workers: int, retries: int = 1) -> None:
        self.workers = workers
        self.retries = retries
        self._pool: ProcessPool | None = None

    def __enter__(self) -> LocalEngine:
        self._pool = ProcessPool(self.workers, self.retries)
        return self

    def __exit__(self, exc_type, *rest) -> None:
        if self._pool is not None:
            self._pool.close(force=exc_type is not None)
            self._pool = None

    def run(self, fn, jobs, on_result) -> None:
        if self._pool is None:
            raise RuntimeError("LocalEngine.run outside its with block")
        self._pool.run(fn, jobs, on_result)


def make_engine(name: str, workers: int, address: str | None = None) -> Engine:
    """The engine called ``name`` (:data:`ENGINES`) with ``workers`` parallel episodes.

    Raises
    ------
    ConfigurationError
        Unknown engine, ``workers`` below 1, or ``address`` given to the local engine.
    """
    if workers < 1:
        raise ConfigurationError(f"--workers must be >= 1, got {workers}")
    if name == "local":
        if address is not None:
            raise ConfigurationError("--address joins a Ray cluster: use it with --engine ray")
        return LocalEngine(workers)
    if name == "ray":
        from benchmarks.ray_engine import RayEngine

        return RayEngine(workers, address)
    raise ConfigurationError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}")
