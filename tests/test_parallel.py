"""The worker pool (asv.parallel): every job's result arrives once, a dying worker costs only
its own job (retried, then reported with how it died), Ctrl-C and errors stop every worker.

The jobs below are module-level functions: the 'spawn' workers import this module by name.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import pytest

import asv.parallel
from asv.parallel import ProcessPool, WorkerDied, run_jobs


def square(job):
    return job * job


def die_on(job):
    """job = (value, how, marker dir or None): dies as ``how`` says; with a marker directory
    only the first time (the marker file remembers the first attempt)."""
    value, how, marker = job
    first = marker is None or not (Path(marker) / f"{value}").exists()
    if marker is not None:
        (Path(marker) / f"{value}").touch()
    if how and first:
        if how == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        elif how == "exit":
            os._exit(3)
        elif how == "interrupt":
            raise KeyboardInterrupt
        elif how == "raise":
            raise ValueError(f"job {value} is broken")
    time.sleep(0.05)
    return value


def _collect(fn, jobs, workers, retries=1):
    got = []
    run_jobs(fn, jobs, workers, lambda i, r: got.append((i, r)), retries=retries)
    return got


def test_every_result_arrives_once_for_any_worker_count():
    jobs = list(range(7))
    for workers in (1, 2, 3):
        got = _collect(square, jobs, workers)
        assert sorted(got) == [(i, i * i) for i in jobs]


@pytest.mark.parametrize(("how", "message"), [("kill", "signal SIGKILL"), ("exit", "exit code 3")])
def test_a_dying_job_is_reported_and_the_others_finish(how, message):
    jobs = [(i, how if i == 1 else None, None) for i in range(5)]
    got = dict(_collect(die_on, jobs, workers=2))
    assert sorted(got) == list(range(5))
    assert isinstance(got[1], WorkerDied)
    assert got[1].message == f"worker process died ({message})"
    assert {i: got[i] for i in (0, 2, 3, 4)} == {0: 0, 2: 2, 3: 3, 4: 4}
    assert not mp.active_children()


def test_a_worker_that_dies_once_is_retried_with_the_same_job(tmp_path):
    jobs = [(i, "kill" if i in (0, 3) else None, str(tmp_path)) for i in range(4)]
    assert sorted(_collect(die_on, jobs, workers=2)) == [(i, i) for i in range(4)]
    # Without retries the same deaths are reported.
    for marker in tmp_path.iterdir():
        marker.unlink()
    got = dict(_collect(die_on, jobs, workers=2, retries=0))
    assert isinstance(got[0], WorkerDied) and isinstance(got[3], WorkerDied)


def test_keyboard_interrupt_in_a_job_stops_every_worker():
    # Job 2 interrupts; the slow jobs after it must not be reported.
    jobs = [(i, "interrupt" if i == 2 else None, None) for i in range(40)]
    got = []
    with pytest.raises(KeyboardInterrupt):
        run_jobs(die_on, jobs, 2, lambda i, r: got.append(i))
    assert 2 not in got and len(got) < 10
    assert not mp.active_children()


def test_an_exception_in_a_job_propagates_and_stops_the_workers():
    jobs = [(i, "raise" if i == 1 else None, None) for i in range(6)]
    with pytest.raises(ValueError, match="job 1 is broken"):
        _collect(die_on, jobs, workers=2)
    assert not mp.active_children()


def test_worker_died_messages():
    assert WorkerDied(-signal.SIGSEGV).message == "worker process died (signal SIGSEGV)"
    assert WorkerDied(1).message == "worker process died (exit code 1)"


def test_a_pool_keeps_its_workers_from_one_run_to_the_next(monkeypatch):
    started = []

    class Counted(asv.parallel._Worker):
        def __init__(self, *args, **kwargs):
            started.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(asv.parallel, "_Worker", Counted)
    got = []
    with ProcessPool(3) as pool:
        pool.run(square, [1, 2], lambda i, r: got.append(r))  # two jobs: two workers
        pool.run(square, [3, 4, 5, 6], lambda i, r: got.append(r))  # one more
        pool.run(square, [7], lambda i, r: got.append(r))  # one job: in this process
    assert sorted(got) == [1, 4, 9, 16, 25, 36, 49] and len(started) == 3
    assert not mp.active_children()
