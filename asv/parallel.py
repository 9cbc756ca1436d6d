"""Run independent jobs in worker processes that may die, without hanging and without losing
the other jobs' results.

:class:`ProcessPool` (and :func:`run_jobs`, one run of it) is the one process pool of the
project (``asvdock generate`` and ``asvdock
bench`` use it). Each worker is a 'spawn' process (no state inherited from the parent) that
takes one job at a time over its own pipe, so when a worker dies (SIGKILL, a segfault in
native code, ``os._exit``) the parent knows exactly which job it was running and how it died.
That job is retried ``retries`` times in a fresh worker (an episode is a pure function of its
job, so a retry gives the same result), then reported as a :class:`WorkerDied`; the other
workers carry on. ``concurrent.futures.ProcessPoolExecutor`` cannot do this: when one of its
workers dies it fails every job in flight with ``BrokenProcessPool`` (no exit status, no way to
tell which job killed it), and it has no way to stop running workers on Ctrl-C.

``KeyboardInterrupt`` stops everything: raised in the parent (Ctrl-C) or inside a job in a
worker, it terminates every worker and propagates; no result arrives after it. Workers start
with SIGINT blocked, so a Ctrl-C at the terminal (which signals the whole process group)
reaches the parent alone: it stops the workers itself, and no worker prints a traceback of an
interrupted import or job.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection, wait
from typing import Any

_STOP_TIMEOUT_S = 5.0  # s a worker gets to exit after the stop message, then it is killed


@dataclass(frozen=True)
class WorkerDied:
    """The result of a job whose worker process died (after the retries)."""

    exitcode: int | None  # the process's exit status; negative: killed by that signal
    detail: str | None = None  # how it died, when there is no exit status (a Ray worker)

    @property
    def message(self) -> str:
        """``worker process died (signal SIGKILL)`` or ``worker process died (exit code 3)``."""
        if self.exitcode is None:
            how = self.detail or "unknown cause"
        elif self.exitcode < 0:
            try:
                how = f"signal {signal.Signals(-self.exitcode).name}"
            except ValueError:
                how = f"signal {-self.exitcode}"
        else:
            how = f"exit code {self.exitcode}"
        return f"worker process died ({how})"


def _serve(conn: Connection) -> None:
    """A worker's loop: (index, fn, job) in, (kind, index, payload) out, until ``None``."""
    try:
        while True:
            message = conn.recv()
            if message is None:
                return
            index, fn, job = message
            try:
                reply = ("ok", index, fn(job))
            except KeyboardInterrupt:
                conn.send(("interrupt", index, None))
                return
            except Exception as exc:  # noqa: BLE001 - handed to the parent, which re-raises it
                reply = ("error", index, exc)
            try:
                conn.send(reply)
            except Exception as exc:  # noqa: BLE001 - an unpicklable result or exception
                conn.send(("error", index, RuntimeError(f"cannot send the result back: {exc!r}")))
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        # Ctrl-C reaches every process of the terminal's group: the parent stops the run, and
        # an idle worker leaves quietly instead of printing a traceback.
        return


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread for the block: a process started in it inherits the mask
    (through fork and exec; Python leaves a blocked signal blocked), and a SIGINT that comes
    meanwhile is delivered here when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals go to the main thread anyway
        return
    # The first 'spawn' start also starts multiprocessing's resource tracker, which unblocks
    # SIGINT behind it (SIG_UNBLOCK, not the previous mask): have it running before.
    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child,), daemon=True)
        with _sigint_blocked():  # Ctrl-C is the parent's to handle (see the module docstring)
            self.process.start()
        child.close()
        self.job: tuple[int, Any] | None = None  # (index, job) it is running

    def stop(self, force: bool) -> None:
        if not force and self.process.is_alive():
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                force = True
        if force and self.process.is_alive():
            self.process.terminate()
        self.process.join(_STOP_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class ProcessPool:
    """Worker processes that run jobs and are kept from one :meth:`run` to the next.

    A context manager: on exit the workers are stopped (terminated when the block raised).

    Parameters
    ----------
    workers : int
        Most worker processes; a run of fewer jobs starts no more than it has jobs, and a run
        of one job (or ``workers`` 1) runs it in this process (a dying job then ends the run).
    retries : int
        How often a job whose worker died is run again in a fresh worker.
    """

    def __init__(self, workers: int, retries: int = 1) -> None:
        self.workers = workers
        self.retries = retries
        self._ctx = mp.get_context("spawn")
        self._pool: list[_Worker] = []

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, exc_type, *rest) -> None:
        self.close(force=exc_type is not None)

    def close(self, force: bool = False) -> None:
        """Stop every worker (``force``: terminate them at once)."""
        pool, self._pool = self._pool, []
        for worker in pool:
            worker.stop(force)

    def run(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        on_result: Callable[[int, Any], None],
    ) -> None:
        """Call ``fn(job)`` for every job and hand each result over.

        Parameters
        ----------
        fn : callable
            A module-level function (it is imported by name in the workers).
        jobs : sequence
            Picklable jobs.
        on_result : callable
            ``on_result(index, result)`` in this process, as each job finishes (in completion
            order, not job order); ``result`` is a :class:`WorkerDied` when the job's worker
            died ``retries + 1`` times.

        Raises
        ------
        KeyboardInterrupt
            Ctrl-C, or raised by a job: every worker is terminated first.
        Exception
            Whatever ``fn`` raised in a worker (every worker is terminated first).
        """
        if self.workers <= 1 or len(jobs) <= 1:
            for index, job in enumerate(jobs):
                on_result(index, fn(job))
            return
        try:
            self._run(fn, jobs, on_result)
        except BaseException:
            self.close(force=True)
            raise

    def _run(self, fn, jobs, on_result) -> None:
        pending = deque(enumerate(jobs))
        deaths: dict[int, int] = {}
        pool = self._pool
        while len(pool) < min(self.workers, len(jobs)):
            pool.append(_Worker(self._ctx))
        while True:
            for worker in pool:
                if worker.job is None and pending:
                    worker.job = pending.popleft()
                    worker.conn.send((worker.job[0], fn, worker.job[1]))
            busy = [w for w in pool if w.job is not None]
            if not busy:
                return
            ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
            for worker in busy:
                if worker.conn not in ready and worker.process.sentinel not in ready:
                    continue
                index, job = worker.job
                try:
                    kind, _, payload = worker.conn.recv() if worker.conn.poll() else (None,) * 3
                except (EOFError, OSError):
                    kind = payload = None
                if kind is None:  # the process is gone without an answer
                    worker.process.join()
                    code = worker.process.exitcode
                    worker.stop(force=True)
                    pool.remove(worker)
                    deaths[index] = deaths.get(index, 0) + 1
                    if deaths[index] <= self.retries:
                        pending.appendleft((index, job))
                    else:
                        on_result(index, WorkerDied(code))
                    if pending:
                        pool.append(_Worker(self._ctx))
                    continue
                worker.job = None
                if kind == "interrupt":
                    raise KeyboardInterrupt
                if kind == "error":
                    raise payload
                on_result(index, payload)


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int,
    on_result: Callable[[int, Any], None],
    retries: int = 1,
) -> None:
    """Call ``fn(job)`` for every job in a :class:`ProcessPool` of ``workers`` processes.

    See :meth:`ProcessPool.run` for ``fn``, ``jobs``, ``on_result`` and what it raises.
    """
    with ProcessPool(workers, retries) as pool:
        pool.run(fn, jobs, on_result)
