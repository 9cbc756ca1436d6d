"""Ctrl-C: status 130 and the one line ``asvdock: interrupted``, wherever and however often it
comes (asv.cli's handler), and worker processes that leave Ctrl-C to their parent.

The acceptance test signals a real ``asvdock bench`` at 20 moments drawn from a fixed seed,
spread over its imports, the building of its controllers and its episodes, the way a
terminal does (SIGINT to the whole process group).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from asv.cli import main
from asv.parallel import ProcessPool

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

LINE = "asvdock: interrupted\n"


def _console_script() -> list[str]:
    script = Path(sys.executable).parent / "asvdock"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "asv.cli"]


# ---------------------------------------------------------------- the acceptance test

TRIES = 20
#: s after the start at which SIGINT comes: past Python's own start-up (the first ~50 ms
#: belong to Python's default handler, see asv.cli._CtrlC), through the imports (~2.5 s on
#: the 2-core test machine), the controllers' construction (~1 s) and into the episodes.
DELAYS = (0.15, 4.5)
#: Long enough that every signal lands while it runs (no warning either: 90 s is over the
#: expert's median time to dock).
BENCH = (
    "bench --scenarios 1 --controllers mpc-handcrafted --no-oracle --workers 2 --max-time 90 "
    "--no-figures --no-gif --no-progress --fresh"
).split()


@pytest.mark.slow
@pytest.mark.acceptance  # a minute of its own: CI runs it (make test-acceptance)
def test_ctrl_c_at_20_random_moments_of_bench_gives_130_and_one_line(tmp_path):
    rng = random.Random(18)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    outcomes = []
    low, high = DELAYS
    for i in range(TRIES):  # one moment in each twentieth of the span (stratified draws)
        delay = low + (i + rng.random()) * (high - low) / TRIES
        proc = subprocess.Popen(
            [*_console_script(), *BENCH, "--out", str(tmp_path / f"run{i}")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tmp_path,
            start_new_session=True,  # its own process group, signalled like a terminal does
        )
        time.sleep(delay)
        running = proc.poll() is None
        if running:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            err += "\n<still running 60 s after Ctrl-C>"
        outcomes.append((round(delay, 2), running, proc.returncode, out, err))
    bad = [o for o in outcomes if not (o[1] and o[2] == 130 and o[3] == "" and o[4] == LINE)]
    assert not bad, "\n".join(
        f"delay {d} s: running {r}, rc {c}, out {o!r}, err {e!r}" for d, r, c, o, e in bad
    )


# ------------------------------------------------------------------- the handler's parts


def _send_sigint_soon(delay: float = 0.2) -> None:
    main_id = threading.main_thread().ident
    threading.Timer(delay, signal.pthread_kill, (main_id, signal.SIGINT)).start()


def test_an_interrupt_that_a_library_swallows_is_raised_again(tmp_path, capfd, monkeypatch):
    """As CasADi does while a controller is built: the KeyboardInterrupt is caught and the
    work goes on; the watchdog raises it again within about half a second."""
    import asv.dataset

    swallowed = []

    def swallows_once(*args, **kwargs):
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            try:
                time.sleep(0.01)
            except KeyboardInterrupt:
                if swallowed:
                    raise
                swallowed.append(time.monotonic())
        return {}

    monkeypatch.setattr(asv.dataset, "generate", swallows_once)
    previous = signal.getsignal(signal.SIGINT)
    _send_sigint_soon()
    start = time.monotonic()
    assert main(["generate", "--out", str(tmp_path / "ds")]) == 130
    took = time.monotonic() - start
    assert swallowed and time.monotonic() - swallowed[0] < 2.0 and took < 5.0
    captured = capfd.readouterr()
    assert captured.err == LINE and captured.out == ""
    assert signal.getsignal(signal.SIGINT) is previous  # main(argv) leaves no handler behind


SLOW_IMPORT = textwrap.dedent(
    """
    import os, signal, time

    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while this module is being imported
    end = time.monotonic() + 0.6  # bytecodes on which the handler would raise, 3 watchdog looks
    while time.monotonic() < end:
        time.sleep(0.01)
    finished = True
    """
)


def test_ctrl_c_during_an_import_lands_once_the_import_has_ended(tmp_path, capfd, monkeypatch):
    """Raised inside a native module's initialisation, the interrupt aborts the process (a C++
    exception through its init): it waits until the import has ended, then lands."""
    import asv.dataset

    (tmp_path / "asvdock_slow_import.py").write_text(SLOW_IMPORT)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "asvdock_slow_import", raising=False)
    after_import = []

    def imports_then_works(*args, **kwargs):
        import asvdock_slow_import

        after_import.append(asvdock_slow_import.finished)
        time.sleep(10)  # where the interrupt lands, within the watchdog's half second
        return {}

    monkeypatch.setattr(asv.dataset, "generate", imports_then_works)
    start = time.monotonic()
    assert main(["generate", "--out", str(tmp_path / "ds")]) == 130
    assert after_import == [True] and time.monotonic() - start < 5.0
    assert sys.modules["asvdock_slow_import"].finished
    assert capfd.readouterr().err == LINE


def test_an_interrupt_that_lands_outside_the_run_is_not_raised_and_main_still_gives_130(capfd):
    """The watchdog's signal once landed in main's own frame, between ``except
    KeyboardInterrupt`` and ``finish``: raised there, it escaped main (status -2, nothing
    printed). Outside ``_run`` neither handler raises; ``finish`` gives 130 and the line."""
    from asv.cli import _CtrlC

    ctrl_c = _CtrlC(keep=False)
    try:
        here = sys._getframe()
        ctrl_c._handle(signal.SIGINT, here)  # neither raises: no _run on this stack
        ctrl_c._rearm(signal.SIGUSR2, here)
    finally:
        status = ctrl_c.finish(130 if ctrl_c.interrupted else 0)
    assert status == 130 and capfd.readouterr().err == LINE


def test_what_is_printed_after_ctrl_c_does_not_reach_stderr(tmp_path, capfd, monkeypatch):
    """A library's warning on its way out (CasADi prints one from C++ on fd 2) and the
    command's own error are silenced: the one line is all."""
    import asv.dataset
    from asv.errors import ConfigurationError

    def noisy(*args, **kwargs):
        try:
            time.sleep(10)
        except KeyboardInterrupt:
            os.write(2, b'CasADi - WARNING("KeyboardInterruptException")\n')
            print("a traceback-like line", file=sys.stderr)
            raise ConfigurationError("cleanup failed") from None

    monkeypatch.setattr(asv.dataset, "generate", noisy)
    _send_sigint_soon()
    assert main(["generate", "--out", str(tmp_path / "ds")]) == 130
    assert capfd.readouterr().err == LINE


STUCK = textwrap.dedent(
    """
    import sys, time
    import asv.dataset

    announced = []

    def hold(depth):
        # Each level catches what escapes the level below and goes back into it: a
        # KeyboardInterrupt that lands inside an except clause (between bytecodes) is caught
        # one level up, so it would take 20 interrupts in a row, each landing in a handler,
        # to get out. The watchdog raises a couple at most.
        while True:
            try:
                if depth:
                    hold(depth - 1)
                else:
                    # "ready" once all 21 try blocks are entered: printed before them, a
                    # loaded machine could deliver the first Ctrl-C outside them all.
                    if not announced:
                        announced.append(True)
                        print("ready", flush=True)
                    time.sleep(10)
            except KeyboardInterrupt:
                pass

    def stuck(*args, **kwargs):
        # Swallows every interrupt, as a library can: only a second Ctrl-C ends it.
        hold(20)

    asv.dataset.generate = stuck
    from asv.cli import main
    sys.exit(main(["generate", "--out", sys.argv[1]]))
    """
)


def test_a_second_ctrl_c_ends_the_process_with_130_and_one_line(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", STUCK, str(tmp_path / "ds")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline() == "ready\n"
    proc.send_signal(signal.SIGINT)
    time.sleep(1.0)  # the watchdog raises it twice meanwhile; both are swallowed
    assert proc.poll() is None
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and err == LINE and out == ""
    assert time.monotonic() - sent < 5.0


def sigint_blocked(_job) -> bool:
    """In a worker: whether SIGINT is blocked (the SigBlk mask of /proc/self/status)."""
    with open("/proc/self/status") as f:
        mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigBlk:"))
    return bool(mask & (1 << (signal.SIGINT - 1)))


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_workers_start_with_sigint_blocked_and_the_parent_does_not():
    got = {}
    with ProcessPool(2) as pool:
        pool.run(sigint_blocked, [0, 1], got.__setitem__)
    assert got == {0: True, 1: True}
    assert not sigint_blocked(None)
