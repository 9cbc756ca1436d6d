"""The exit-2 contract of ``asvdock``: bad input gives status 2 and one line on stderr, at once.

One table, one row per bad input: the arguments (split at blanks, with placeholders for the
files the fixture makes) and a piece of the message. Every row is run through
``asv.cli.main`` in-process and must return 2, print exactly one line ``asvdock: error: ...``
on stderr, and leave the files around it as they were (no output created, nothing
overwritten). To add a case, add a row (another test file can import :data:`CASES`'s shape
and the ``places`` fixture's idea: see the placeholders below).

Placeholders: ``{tmp}`` the test's directory, ``{data}`` a good small dataset, ``{bad}`` the
same dataset with a byte of each split file flipped, ``{junk_toml}``/``{junk_pt}`` files of
random bytes, ``{dir}`` an existing directory, ``{file}`` an existing file, ``{ro}`` a
directory that cannot be written.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asv.cli import main
from asv.dataset import GenerationConfig, generate
from asv.planner import PlannerConfig

# Small and fast: a cheap planner, one demonstration per split.
SMALL = GenerationConfig(n_train=2, n_test=1, seed=5, planner=PlannerConfig(iterations=300))

#: (id, argv split at blanks, a piece of the message). Outputs go to placeholders or {tmp}.
CASES = [
    # Numbers that the code downstream would choke on (numpy seeds, torch threads) or ignore.
    ("generate-seed", "generate --out {tmp}/ds --seed -1", "--seed"),
    ("plot-seed", "plot --seed -1 --out {tmp}/p.png", "--seed"),
    ("figure-seed", "reward-figure --seed -1 --out {tmp}/f.png", "--seed"),
    ("train-threads", "train --data {data} --out {tmp}/m.pt --threads 0", "--threads"),
    ("evaluate-threads", "evaluate --data {data} --threads 0", "--threads"),
    ("train-epochs", "train --data {data} --out {tmp}/m.pt --epochs 0", "--epochs"),
    ("train-drop-env", "train --data {data} --out {tmp}/m.pt --drop-env-p 1.5", "--drop-env-p"),
    ("generate-workers", "generate --out {tmp}/ds --workers 0", "--workers"),
    ("figure-state", "reward-figure --state a,b,c --out {tmp}/f.png", "--state"),
    ("figure-state-nan", "reward-figure --state nan,0,0 --out {tmp}/f.png", "--state"),
    ("plot-format", "plot --seed 1 --out {tmp}/p.xyz", ".xyz"),
    ("dock-seed", "dock --seed -3 --controller expert", "--seed"),
    ("dock-toml-bytes", "dock --seed 1 --controller {junk_toml}", "junk.toml"),
    ("dock-family", "dock --seed 1 --controller expert --family nope", "--family"),
    ("dock-harbour-absent", "dock --seed 1 --controller expert --harbour {tmp}/no.toml", "no.toml"),
    ("dock-harbour-bytes", "dock --seed 1 --controller expert --harbour {junk_toml}", "junk.toml"),
    (
        "dock-harbour-and-family",
        "dock --seed 1 --controller expert --family varied --harbour {junk_toml}",
        "give one of them",
    ),
    ("dock-max-time", "dock --seed 1 --controller expert --max-time 0", "--max-time"),
    ("missing-option", "train --data {data}", "--out"),
    ("route-resolution", "train-route --data {data} --out {tmp}/r.json --resolution 5", "0.2"),
    ("route-l2", "train-route --data {data} --out {tmp}/r.json --l2 nan", "--l2"),
    ("route-out-dir", "train-route --data {data} --out {dir}", "is a directory"),
    ("route-corrupt", "train-route --data {bad} --out {tmp}/r.json", "train.npz"),
    # A flipped byte in a split file.
    ("train-corrupt", "train --data {bad} --out {tmp}/m.pt", "train.npz"),
    ("evaluate-corrupt", "evaluate --data {bad}", "train.npz"),
    ("evaluate-family-absent", "evaluate --data {data} --family varied", "no varied"),
    ("figure-bend-paper", "reward-figure --case bend --seed 0 --out {tmp}/f.png", "no clutter"),
    ("plot-corrupt", "plot --data {bad} --split train --out {tmp}/p.png", "train.npz"),
    # A checkpoint of random bytes: torch's many-line text must not come through.
    ("evaluate-junk-model", "evaluate --data {data} --model {junk_pt}", "junk.pt"),
    ("figure-junk-model", "reward-figure --model {junk_pt} --out {tmp}/f.png", "junk.pt"),
    # Output paths: a directory, a file where a directory is needed, a read-only directory.
    ("generate-out-file", "generate --out {file}", "is a file"),
    ("generate-out-other-files", "generate --out {dir}", "not a dataset"),
    ("generate-json-dir", "generate --out {tmp}/ds --json {dir}", "is a directory"),
    ("generate-out-readonly", "generate --out {ro}/ds", "cannot write"),
    ("plot-out-dir", "plot --seed 1 --out {dir}", "is a directory"),
    ("plot-json-readonly", "plot --seed 1 --out {tmp}/p.png --json {ro}/s.json", "cannot write"),
    ("train-out-dir", "train --data {data} --out {dir}", "is a directory"),
    ("train-out-under-file", "train --data {data} --out {file}/m.pt", "is a file"),
    (
        "train-json-readonly",
        "train --data {data} --out {tmp}/m.pt --json {ro}/t.json",
        "cannot write",
    ),
    ("evaluate-json-dir", "evaluate --data {data} --json {dir}", "is a directory"),
    ("figure-out-readonly", "reward-figure --out {ro}/f.png", "cannot write"),
    (
        "figure-json-under-file",
        "reward-figure --out {tmp}/f.png --json {file}/x/s.json",
        "is a file",
    ),
    ("dock-out-file", "dock --seed 1 --controller expert --out {file}", "is a file"),
    ("dock-json-dir", "dock --seed 1 --controller expert --json {dir}", "is a directory"),
    ("dock-out-readonly", "dock --seed 1 --controller expert --out {ro}/figs", "cannot write"),
    # Sizes with a limit (asv.cli's MAX_*, benchmarks.cli.MAX_SCENARIOS, irl.cli's), refused
    # by the parser before anything is allocated: a list of 1e8 jobs is gigabytes.
    ("generate-n-train-huge", "generate --out {tmp}/ds --n-train 100000001", "--n-train"),
    ("generate-n-test-float", "generate --out {tmp}/ds --n-test 1e8", "--n-test"),
    ("generate-n-test-negative", "generate --out {tmp}/ds --n-test -1", "--n-test"),
    ("bench-scenarios-huge", "bench --scenarios 100000000 --out {tmp}/b", "--scenarios"),
    ("bench-scenarios-zero", "bench --scenarios 0 --out {tmp}/b", "--scenarios"),
    ("evaluate-rollouts-huge", "evaluate --data {data} --rollouts 1000000", "--rollouts"),
    ("train-epochs-huge", "train --data {data} --out {tmp}/m.pt --epochs 10000000", "--epochs"),
    ("dock-seed-huge", "dock --seed 4294967296 --controller expert", "--seed"),
    ("dock-index-huge", "dock --index 99999999999 --controller expert", "--index"),
    ("generate-seed-digits", "generate --out {tmp}/ds --seed " + "9" * 5000, "--seed"),
    ("generate-workers-float", "generate --out {tmp}/ds --workers 1e3", "--workers"),
    ("bench-workers-zero", "bench --workers 0 --out {tmp}/b", "--workers"),
    # Finite numbers that overflow downstream (1e308 s / 0.1 s steps), and non-finite ones.
    ("generate-max-time-huge", "generate --out {tmp}/ds --max-time 1e308", "--max-time"),
    ("generate-max-time-inf", "generate --out {tmp}/ds --max-time inf", "--max-time"),
    ("bench-max-time-huge", "bench --max-time 1e308 --out {tmp}/b", "--max-time"),
    ("bench-max-time-nan", "bench --max-time nan --out {tmp}/b", "--max-time"),
    ("dock-max-time-huge", "dock --seed 1 --controller expert --max-time 3601", "--max-time"),
    ("generate-dart-noise", "generate --out {tmp}/ds --dart-noise 1e308", "--dart-noise"),
    ("figure-state-huge", "reward-figure --state 1e308,0,0 --out {tmp}/f.png", "|x| must be"),
    ("figure-state-speed", "reward-figure --state 0,0,0,50,0,0 --out {tmp}/f.png", "|u| must"),
    ("figure-state-psi", "reward-figure --state 0,0,1e9 --out {tmp}/f.png", "|psi| must"),
    # A small checkpoint that declares a huge network, grid or horizon (irl.model's MAX_*).
    ("evaluate-wide-model", "evaluate --data {data} --model {wide_pt}", "stage1_widths"),
    ("figure-huge-grid", "reward-figure --model {grid_pt} --out {tmp}/f.png", "grid size"),
    ("figure-long-horizon", "reward-figure --model {horizon_pt} --out {tmp}/f.png", "horizon"),
    ("figure-many-weights", "reward-figure --model {weights_pt} --out {tmp}/f.png", "weights"),
    # --model is read even when no row or controller uses it.
    (
        "bench-unused-junk-model",
        "bench --controllers expert --no-oracle --model {junk_pt} --out {tmp}/b",
        "junk.pt",
    ),
    ("dock-unused-junk-model", "dock --seed 1 --controller expert --model {junk_pt}", "junk.pt"),
]


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("small") / "ds"
    generate(out, SMALL, workers=1, progress=False)
    return out


def flip_byte(path: Path, offset: int) -> None:
    """Flip every bit of the byte at ``offset`` of ``path``."""
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def _readonly_dir(base: Path) -> Path | None:
    """A directory no file can be made in: chmod 0o555, or /sys where that does not bind
    (root ignores permission bits); None when neither works here."""
    ro = base / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    for candidate in (ro, Path("/sys")):
        try:
            probe = candidate / ".probe"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError:
            return candidate
    return None


@pytest.fixture(scope="module")
def evil_checkpoints(tmp_path_factory) -> dict[str, str]:
    """The shipped checkpoint (110 kB, loads with weights_only) with one declared size
    changed: each would take gigabytes or hours to build or run."""
    import torch

    from irl.model import default_model_path

    root = tmp_path_factory.mktemp("evil")
    changes = {
        "wide_pt": ("network", "stage1_widths", [100_000, 32, 32, 16]),
        "grid_pt": ("grid", "size", 100_000),
        "horizon_pt": (None, "horizon", 10**9),
        "weights_pt": ("network", "stage2_widths", [1024] * 30),
    }
    out = {}
    for name, (table, key, value) in changes.items():
        payload = torch.load(default_model_path(), map_location="cpu", weights_only=True)
        (payload[table] if table else payload)[key] = value
        torch.save(payload, root / f"{name}.pt")
        out[name] = str(root / f"{name}.pt")
    return out


@pytest.fixture()
def places(tmp_path, small_dataset, evil_checkpoints) -> dict[str, str]:
    data = tmp_path / "data"
    shutil.copytree(small_dataset, data)
    bad = tmp_path / "bad"
    shutil.copytree(small_dataset, bad)
    for name in ("train.npz", "test.npz"):
        flip_byte(bad / name, 100)  # inside the first entry's compressed data
    rng = np.random.default_rng(0)
    (tmp_path / "junk.toml").write_bytes(rng.bytes(256))
    (tmp_path / "junk.pt").write_bytes(rng.bytes(256))
    (tmp_path / "adir").mkdir()
    (tmp_path / "adir" / "notes.txt").write_text("mine")
    (tmp_path / "afile").write_text("mine")
    ro = _readonly_dir(tmp_path)
    yield {
        "tmp": str(tmp_path),
        "data": str(data),
        "bad": str(bad),
        "junk_toml": str(tmp_path / "junk.toml"),
        "junk_pt": str(tmp_path / "junk.pt"),
        "dir": str(tmp_path / "adir"),
        "file": str(tmp_path / "afile"),
        "ro": None if ro is None else str(ro),
        **evil_checkpoints,
    }
    (tmp_path / "ro").chmod(0o755)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Every path under ``root``; files with their size and modification time.

    (A directory's own time is left out: the path checks' probe files touch it.)
    """
    out = {}
    for path in sorted(root.rglob("*")):
        st = path.stat()
        out[str(path.relative_to(root))] = (st.st_size, st.st_mtime_ns) if path.is_file() else ()
    return out


def assert_bad_input(argv: list[str], message: str, root: Path, capsys) -> None:
    """Run ``asvdock argv`` in-process: status 2, one line ``asvdock: error: ...`` containing
    ``message`` (no escape codes), and nothing under ``root`` created or changed.

    For other test files' rows too (``from test_cli_errors import assert_bad_input``).
    """
    before = snapshot(root)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("asvdock: error: ") and message in lines[0], lines[0]
    assert "\x1b" not in lines[0]
    assert snapshot(root) == before


@pytest.mark.parametrize(("argv", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    places, tmp_path, capsys, argv, message
):
    if "{ro}" in argv and places["ro"] is None:
        pytest.skip("no directory here refuses writes")
    argv = [a.format(**places) for a in argv.split()]
    assert_bad_input(argv, message, tmp_path, capsys)
    if places["ro"] == "/sys":
        assert not any(Path(a).exists() for a in argv if a.startswith("/sys/"))


def test_the_flipped_byte_is_caught_by_the_loader_not_before(places):
    """The corrupt-dataset rows must fail in the loader (zlib/CRC), not on a path check."""
    from asv.dataset import load
    from asv.errors import DatasetError

    with pytest.raises(DatasetError, match="corrupt"):
        load(places["bad"], "train")
    assert len(load(places["data"], "train")) == SMALL.n_train


def test_ctrl_c_prints_one_line_and_returns_130(tmp_path, capsys, monkeypatch):
    import asv.dataset

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(asv.dataset, "generate", interrupted)
    assert main(["generate", "--out", str(tmp_path / "ds"), "--n-train", "1"]) == 130
    assert capsys.readouterr().err == "asvdock: interrupted\n"


def test_help_is_not_an_error(capsys):
    assert main(["generate", "--help"]) == 0
    assert "--out" in capsys.readouterr().out


def _console_script() -> list[str]:
    script = Path(sys.executable).parent / "asvdock"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "asv.cli"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["generate", "--out", "{tmp}/ds", "--seed", "-1"], "--seed"),
        (["train", "--data", "{bad}", "--out", "{tmp}/m.pt"], "train.npz"),
        (["plot", "--seed", "1", "--out", "{tmp}/p.xyz"], ".xyz"),
    ],
)
def test_console_script_exit_status_and_single_line(places, tmp_path, argv, message):
    argv = [a.format(**places) for a in argv]
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.run(
        [*_console_script(), *argv], capture_output=True, text=True, env=env, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("asvdock: error: "), proc.stderr
    assert message in lines[0]
    assert not (tmp_path / "m.pt").exists() and not (tmp_path / "ds").exists()


def test_the_recorded_training_command_names_every_changed_setting():
    # The checkpoint stores this line as "how to reproduce me": a setting left out of it
    # would reproduce a different model.
    from asv.cli import build_parser
    from irl.cli import _train_command

    argv = "train --data d --out m.pt --variant two-stage --rotate-velocity-p 0.5 --drop-env-p 0"
    line = _train_command(build_parser().parse_args(argv.split()))
    assert line.endswith("--seed 0 --rotate-velocity-p 0.5 --drop-env-p 0")
    default = _train_command(build_parser().parse_args("train --data d --out m.pt".split()))
    assert "--drop-env-p" not in default and "--rotate-velocity-p" not in default


# ------------------------------------------------------- workers and threads: a clamp


@pytest.mark.parametrize(
    "argv",
    [
        "train --data d --out m.pt --threads 10000",
        "evaluate --data d --threads 10000",
        "generate --out ds --workers 10000",
        "bench --workers 10000",
    ],
)
def test_workers_and_threads_above_the_cpus_are_lowered_to_them_with_a_note(argv, capsys):
    from asv.cli import available_cpus, build_parser

    args = build_parser().parse_args(argv.split())
    option = argv.split()[-2]
    assert getattr(args, option.lstrip("-")) == available_cpus()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"asvdock: note: {option} 10000: ")
    # Within the CPUs: unchanged, no note.
    args = build_parser().parse_args([*argv.split()[:-1], "1"])
    assert getattr(args, option.lstrip("-")) == 1 and capsys.readouterr().err == ""


# ------------------------------------------------------------------------ disk full


@pytest.fixture(scope="module")
def one_record():
    """A recorded demonstration (the small planner), for a generate that skips the expert."""
    from asv.dataset import _record_one

    return _record_one((SMALL, "train", 0))


@pytest.fixture()
def quick_generate(monkeypatch, one_record):
    """``asvdock generate`` without flying the expert: every job returns ``one_record``."""
    import asv.dataset

    monkeypatch.setattr(asv.dataset, "_record_one", lambda job: one_record)


def full_disk_for(monkeypatch, name: str) -> None:
    """Make every ``fsync`` of a file whose name contains ``name`` fail as a full disk does
    (the atomic writes and the benchmark's rows all fsync before they count as written)."""
    import errno

    real = os.fsync

    def fsync(fd):
        if name in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)


def tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def assert_disk_full_line(capsys, path_piece: str) -> None:
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("asvdock: error: no space left on device writing ")
    assert path_piece in lines[0], lines[0]


needs_proc = pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")


@needs_proc
def test_a_full_disk_while_generating_is_one_line_and_the_old_dataset_stays(
    places, tmp_path, capsys, monkeypatch, quick_generate
):
    before = tree(Path(places["data"]))
    full_disk_for(monkeypatch, "train.npz")
    argv = ["generate", "--out", places["data"], "--n-train", "1", "--n-test", "1"]
    assert main([*argv, "--no-progress"]) == 2
    assert_disk_full_line(capsys, "train.npz")
    assert tree(Path(places["data"])) == before  # the earlier dataset, byte for byte
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".data.")]  # no temporaries


@needs_proc
def test_a_full_disk_on_the_json_summary_is_one_line_and_the_dataset_is_complete(
    tmp_path, capsys, monkeypatch, quick_generate
):
    full_disk_for(monkeypatch, "m.json")
    argv = ["generate", "--out", str(tmp_path / "ds"), "--n-train", "1", "--n-test", "0"]
    assert main([*argv, "--json", str(tmp_path / "m.json"), "--no-progress"]) == 2
    assert_disk_full_line(capsys, str(tmp_path / "m.json"))
    from asv.dataset import load

    assert len(load(tmp_path / "ds", "train")) == 1  # written before the summary: intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


@needs_proc
@pytest.mark.slow
def test_a_full_disk_in_bench_is_one_line_and_the_rows_stay(tmp_path, capsys, monkeypatch):
    out = tmp_path / "b"
    argv = "bench --scenarios 1 --controllers expert --no-oracle --workers 1 --max-time 90"
    argv = [*argv.split(), "--no-figures", "--no-gif", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    rows = (out / "episodes.jsonl").read_bytes()
    capsys.readouterr()
    # The --json summary, written last: the resumed rows and the report stay as they were.
    summary = tmp_path / "summary-out.json"
    full_disk_for(monkeypatch, "summary-out.json")
    assert main([*argv, "--json", str(summary)]) == 2
    assert_disk_full_line(capsys, str(summary))
    assert (out / "episodes.jsonl").read_bytes() == rows and not summary.exists()
    # The results file itself (its header, written afresh with --fresh).
    monkeypatch.undo()
    full_disk_for(monkeypatch, "/episodes.jsonl")
    assert main([*argv, "--fresh"]) == 2
    assert_disk_full_line(capsys, str(out / "episodes.jsonl"))


# ---------------------------------------------------- temporaries of killed runs


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_killed_runs_temporaries_are_removed_a_live_runs_are_kept(
    tmp_path, capsys, quick_generate
):
    dead, live = _dead_pid(), os.getppid()  # pytest's parent outlives the test
    stale_dir = tmp_path / f".ds.{dead}.abcd1234.tmp"
    (stale_dir / "train.npz").parent.mkdir()
    (stale_dir / "train.npz").write_bytes(b"half a dataset")
    stale_old = tmp_path / f".ds.{dead}.efgh5678.old"
    stale_old.mkdir()
    stale_file = tmp_path / f".m.json.{dead}.ijkl9012.tmp"
    stale_file.write_bytes(b"{")
    running = tmp_path / f".ds.{live}.mnop3456.tmp"
    running.mkdir()
    other = tmp_path / f".other.{dead}.qrst7890.tmp"  # another name's: not this run's to judge
    other.mkdir()
    argv = ["generate", "--out", str(tmp_path / "ds"), "--n-train", "1", "--n-test", "0"]
    assert main([*argv, "--json", str(tmp_path / "m.json"), "--no-progress"]) == 0
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["ds", "m.json", running.name, other.name])


# ------------------------------------------------------ a results file's header


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ({"settings": ["a", "list"], "code": "0123abcd"}, "settings is a list"),
        ({"settings": {}, "code": "../../elsewhere"}, "not a fingerprint"),
        ({"settings": {}, "code": ["x"]}, "not a fingerprint"),
    ],
)
def test_a_results_header_of_wrong_types_is_one_line_and_left_alone(
    tmp_path, capsys, header, message
):
    import json

    from benchmarks.records import SCHEMA_VERSION
    from benchmarks.store import MAGIC

    out = tmp_path / "b"
    out.mkdir()
    line = {"type": "header", "magic": MAGIC, "schema_version": SCHEMA_VERSION, **header}
    (out / "episodes.jsonl").write_text(json.dumps(line) + "\n")
    before = (out / "episodes.jsonl").read_bytes()
    argv = "bench --scenarios 1 --controllers expert --no-oracle --workers 1 --max-time 90"
    argv = [*argv.split(), "--no-figures", "--no-gif", "--no-progress", "--out", str(out)]
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("asvdock: error: ") and message in lines[0]
    assert (out / "episodes.jsonl").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
