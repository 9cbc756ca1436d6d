"""The ``ray`` engine: the same rows as the local process pool for the same seeds, worker
deaths recorded after one retry, Ctrl-C inside a task stops the run. One local Ray runtime,
started and stopped here (by the engine's own start-up code), serves every test of the module.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import os
import threading
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from asv.cli import main  # noqa: E402
from benchmarks.docking import BenchConfig, comparable, run_episodes, scenario_of  # noqa: E402
from benchmarks.ray_engine import RayEngine  # noqa: E402

# Each test starts a local Ray runtime (about 5 s) and runs episodes on it: CI runs them after
# make test (make test-acceptance).
pytestmark = [pytest.mark.slow, pytest.mark.acceptance]
PROVIDER = "test_bench_failures"  # registers the misbehaving controllers below
APPROACH = "test-bench-interrupts"  # a plain approach unless ASV_TEST_INTERRUPT_SEED names it
KILLS = "test-bench-kills-its-process"
KILLS_ONCE = "test-bench-kills-its-process-once"


def _config(controller: str, scenarios: int = 2, **changes) -> BenchConfig:
    config = BenchConfig(scenarios=scenarios, controllers=(controller,), oracle=False)
    return dataclasses.replace(config, max_time=8.0, providers=(PROVIDER,), **changes)


# Ray's workers keep the environment of the moment the runtime started: the controllers'
# triggers are set before, once. The interrupt is on scenario 2, which only its test runs.
TRIGGERS = {
    "ASV_TEST_KILL_SEED": str(scenario_of(_config(KILLS), 1).seed),
    "ASV_TEST_INTERRUPT_SEED": str(scenario_of(_config(APPROACH), 2).seed),
}


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        for name, value in TRIGGERS.items():
            patch.setenv(name, value)
        patch.setenv("ASV_TEST_KILL_ONCE_DIR", str(tmp_path_factory.mktemp("kill-once")))
        engine = RayEngine(workers=2)
        with engine:
            assert ray.is_initialized()
            yield
    assert not ray.is_initialized()


def test_ray_gives_the_rows_of_the_process_pool(local_ray, tmp_path, capsys):
    """Expert and a toy controller in gusts (the disturbance is seeded by the scenario)."""
    config = _config(APPROACH, disturbance="gusts")
    local = run_episodes(config, tmp_path / "local", workers=2, progress=False).records
    args = ["bench", "--engine", "ray", "--workers", "2", "--scenarios", "2", "--no-oracle"]
    args += ["--controllers", APPROACH, "--provider", PROVIDER, "--disturbance", "gusts"]
    args += ["--max-time", "8", "--out", str(tmp_path / "ray"), "--json", str(tmp_path / "s.json")]
    assert main([*args, "--no-figures", "--no-progress"]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["run"]["engine"] == "ray" and summary["run"]["episodes_run"] == 4
    on_ray = run_episodes(config, tmp_path / "ray", workers=2, progress=False, engine="ray")
    assert on_ray.ran == 0  # the CLI's rows are resumed: same settings, same file
    assert [r.key for r in on_ray.records] == [r.key for r in local]
    for a, b in zip(local, on_ray.records, strict=True):
        assert comparable(a) == comparable(b), a.key
    capsys.readouterr()


def test_a_task_whose_worker_dies_is_retried_then_recorded(local_ray, tmp_path):
    config = _config(KILLS)
    result = run_episodes(config, tmp_path, workers=2, progress=False, engine="ray")
    rows = {r.key: r for r in result.records}
    assert rows[(1, KILLS)].outcome == "runner_error"
    assert rows[(1, KILLS)].message.startswith("worker process died (Ray WorkerCrashedError")
    assert rows[(0, KILLS)].outcome == "timeout" and rows[(0, KILLS)].n_steps == 80
    assert result.ran == 4


def test_a_task_whose_worker_dies_once_gives_the_episode_on_the_retry(local_ray, tmp_path):
    result = run_episodes(_config(KILLS_ONCE), tmp_path, workers=2, progress=False, engine="ray")
    row = {r.key: r for r in result.records}[(1, KILLS_ONCE)]
    assert row.outcome == "timeout" and row.n_steps == 80


def test_ctrl_c_inside_a_task_stops_the_run(local_ray, tmp_path, monkeypatch):
    config = _config(APPROACH, scenarios=3)
    with pytest.raises(KeyboardInterrupt):
        run_episodes(config, tmp_path, workers=2, progress=False, engine="ray")
    rows = [json.loads(x) for x in (tmp_path / "episodes.jsonl").read_text().splitlines()[1:]]
    assert (2, APPROACH) not in [(r["scenario"], r["controller"]) for r in rows]
    # Resumed on the local engine (its workers start now, without the trigger).
    monkeypatch.delenv("ASV_TEST_INTERRUPT_SEED")
    again = run_episodes(config, tmp_path, workers=2, progress=False)
    assert again.ran == 6 - len(rows) and again.resumed == len(rows)
    assert {r.key: r for r in again.records}[(2, APPROACH)].n_steps == 80


# ---------------------------------------------------------- the local runtime's sockets


def _descendants(root: int) -> set[int]:
    """``root`` and every process below it (parents read from /proc/PID/stat)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:  # gone meanwhile
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry.name))
    found, todo = set(), [root]
    while todo:
        pid = todo.pop()
        found.add(pid)
        todo += children.get(pid, [])
    return found


def _socket_inodes(pid: int) -> set[int]:
    inodes = set()
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return inodes
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def _address(hex_address: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """An address of /proc/net/tcp{,6}: 32-bit words in host (little-endian) byte order."""
    raw = bytes.fromhex(hex_address)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return ipaddress.ip_address(words)


def listening_sockets(pids: set[int]) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN held by one of ``pids``."""
    inodes = set().union(*(_socket_inodes(pid) for pid in pids))
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], int(fields[9])
            if state == "0A" and inode in inodes:  # 0A: TCP_LISTEN
                host, port = local.split(":")
                found.append((str(_address(host)), int(port, 16)))
    return found


def _on_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    mapped = getattr(ip, "ipv4_mapped", None)  # ::ffff:127.0.0.1
    return (mapped or ip).is_loopback


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads /proc")
def test_the_local_runtime_listens_on_loopback_only(local_ray, tmp_path):
    """While a benchmark runs on the local runtime, every listening socket of this process and
    of every process below it (GCS, raylet, Ray workers, agents) is on loopback."""
    seen: dict[tuple[str, int], int] = {}  # socket -> how many looks found it
    looks = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.2):
            pids = _descendants(os.getpid())
            looks.append(len(pids))
            for socket in listening_sockets(pids):
                seen[socket] = seen.get(socket, 0) + 1

    sampler = threading.Thread(target=sample)
    sampler.start()
    try:
        result = run_episodes(
            _config(APPROACH, scenarios=2), tmp_path, workers=2, progress=False, engine="ray"
        )
    finally:
        stop.set()
        sampler.join()
    assert result.ran == 4
    # The test saw Ray's processes and their servers: GCS, raylet, the workers.
    assert looks and max(looks) > 3 and len(seen) >= 3, (looks, seen)
    outside = sorted(s for s in seen if not _on_loopback(s[0]))
    assert not outside, f"listening outside loopback: {outside}"
    assert ray.util.get_node_ip_address() == "127.0.0.1"
