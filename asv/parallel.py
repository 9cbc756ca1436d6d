"""Run independent jobs in worker processes that may die, without hanging and without losing
the other jobs' results.

:func:`run_jobs` is the one process pool of the project (``asvdock generate`` and ``asvdock
bench`` use it). Each worker is a 'spawn' process (no state inherited from the parent) that
takes one job at a time over its own pipe, so when a worker dies (SIGKILL, a segfault in
native code, ``os._exit``) the parent knows exactly which job it was running and how it died.
That job is retried ``retries`` times in a fresh worker (an episode is a pure function of its
job, so a retry gives the same result), then reported as a :class:`WorkerDied`; the other
workers carry on. ``concurrent.futures.ProcessPoolExecutor`` cannot do this: when one of its
workers dies it fails every job in flight with ``BrokenProcessPool`` (no exit status, no way to
tell which job killed it), and it has no way to stop running workers on Ctrl-C.

``KeyboardInterrupt`` stops everything: raised in the parent (Ctrl-C) or inside a job in a
worker, it terminates every worker and propagates; no result arrives after it.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

_STOP_TIMEOUT_S = 5.0  # s a worker gets to exit after the stop message, then it is killed


@dataclass(frozen=True)
class WorkerDied:
    """The result of a job whose worker process died (after the retries)."""

    exitcode: int  # the process's exit status; negative: killed by that signal

    @property
    def message(self) -> str:
        """``worker process died (signal SIGKILL)`` or ``worker process died (exit code 3)``."""
        if self.exitcode < 0:
            try:
                how = f"signal {signal.Signals(-self.exitcode).name}"
            except ValueError:
                how = f"signal {-self.exitcode}"
        else:
            how = f"exit code {self.exitcode}"
        return f"worker process died ({how})"


def _serve(conn: Connection, fn: Callable[[Any], Any]) -> None:
    """A worker's loop: (index, job) in, (kind, index, payload) out, until ``None`` arrives."""
    try:
        while True:
            message = conn.recv()
            if message is None:
                return
            index, job = message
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


class _Worker:
    def __init__(self, ctx, fn: Callable[[Any], Any]) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, fn), daemon=True)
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


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int,
    on_result: Callable[[int, Any], None],
    retries: int = 1,
) -> None:
    """Call ``fn(job)`` for every job, in ``workers`` processes, and hand each result over.

    Parameters
    ----------
    fn : callable
        A module-level function (it is imported by name in the workers).
    jobs : sequence
        Picklable jobs.
    workers : int
        Worker processes; 1 runs every job in this process (a dying job then ends the run).
        No more processes are started than there are jobs.
    on_result : callable
        ``on_result(index, result)`` in this process, as each job finishes (in completion
        order, not job order); ``result`` is a :class:`WorkerDied` when the job's worker died
        ``retries + 1`` times.
    retries : int
        How often a job whose worker died is run again in a fresh worker.

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C, or raised by a job: every worker is terminated first.
    Exception
        Whatever ``fn`` raised in a worker (the other workers are stopped first).
    """
    if workers <= 1 or len(jobs) <= 1:
        for index, job in enumerate(jobs):
            on_result(index, fn(job))
        return
    ctx = mp.get_context("spawn")
    pending = deque(enumerate(jobs))
    deaths: dict[int, int] = {}
    pool: list[_Worker] = []
    clean = False
    try:
        pool = [_Worker(ctx, fn) for _ in range(min(workers, len(jobs)))]
        while True:
            for worker in pool:
                if worker.job is None and pending:
                    worker.job = pending.popleft()
                    worker.conn.send(worker.job)
            busy = [w for w in pool if w.job is not None]
            if not busy:
                break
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
                    if deaths[index] <= retries:
                        pending.appendleft((index, job))
                    else:
                        on_result(index, WorkerDied(-1 if code is None else code))
                    if pending:
                        pool.append(_Worker(ctx, fn))
                    continue
                worker.job = None
                if kind == "interrupt":
                    raise KeyboardInterrupt
                if kind == "error":
                    raise payload
                on_result(index, payload)
        clean = True
    finally:
        for worker in pool:
            worker.stop(force=not clean)
