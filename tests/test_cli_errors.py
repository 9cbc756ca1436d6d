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


@pytest.fixture()
def places(tmp_path, small_dataset) -> dict[str, str]:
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
