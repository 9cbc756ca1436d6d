"""`asvdock bench` on bad input: exit status 2, one line on stderr, nothing written, before
any episode runs (the checks that used to come after a full run, or never)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from asv.cli import main
from benchmarks.store import results_lock

FAST = ["--scenarios", "1", "--controllers", "expert", "--no-oracle", "--workers", "1"]
FAST += ["--no-figures", "--no-progress"]


def _writable(directory: Path) -> bool:
    try:
        with tempfile.TemporaryFile(dir=directory):
            return True
    except OSError:
        return False


@pytest.fixture
def readonly(tmp_path):
    """A directory this process cannot write in (chmod; root ignores that, so then /sys)."""
    path = tmp_path / "ro"
    path.mkdir()
    path.chmod(0o555)
    if not _writable(path):
        yield path
    elif Path("/sys").is_dir() and not _writable(Path("/sys")):
        yield Path("/sys")
    else:
        pytest.skip("no read-only directory available")
    path.chmod(0o755)


def _cases(tmp: Path, readonly: Path) -> dict[str, tuple[list[str], str]]:
    a_file = tmp / "a_file"
    a_file.write_text("not a directory\n")
    a_dir = tmp / "a_dir"
    a_dir.mkdir()
    out = ["--out", str(tmp / "out")]
    return {
        "missing model": (
            [*out, "--scenarios", "1", "--controllers", "mpc-learned", "--no-oracle"]
            + ["--model", "/nope.pt", "--workers", "1"],
            "/nope.pt",
        ),
        "negative seed": ([*FAST, *out, "--seed", "-1"], "--seed must be >= 0"),
        "zero scenarios": ([*FAST, *out, "--scenarios", "0"], "--scenarios"),
        "zero workers": ([*FAST, *out, "--workers", "0"], "--workers"),
        "unknown controller": ([*FAST, *out, "--controllers", "nope"], "nope"),
        "address without ray": ([*FAST, *out, "--address", "auto"], "--engine ray"),
        "out is a file": ([*FAST, "--out", str(a_file)], "is a file"),
        "out under a file": ([*FAST, "--out", str(a_file / "sub")], "a file"),
        "out read-only": ([*FAST, "--out", str(readonly / "out")], "cannot write"),
        "json is a directory": ([*FAST, *out, "--json", str(a_dir)], "is a directory"),
        "json under a file": ([*FAST, *out, "--json", str(a_file / "s.json")], "a file"),
        "json read-only": ([*FAST, *out, "--json", str(readonly / "s.json")], "cannot write"),
    }


CASES = (
    "missing model",
    "negative seed",
    "zero scenarios",
    "zero workers",
    "unknown controller",
    "address without ray",
    "out is a file",
    "out under a file",
    "out read-only",
    "json is a directory",
    "json under a file",
    "json read-only",
)


@pytest.mark.parametrize("case", CASES)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, tmp_path, readonly, capsys):
    args, match = _cases(tmp_path, readonly)[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["bench", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("asvdock: error: ") and match in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no --out created


def test_a_second_benchmark_into_the_same_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    with results_lock(out):
        assert main(["bench", *FAST, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"asvdock: error: another benchmark is writing {out} (pid {os.getpid()})\n"
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_parsing_bench_options_does_not_import_ray():
    """Ray is imported by --engine ray only when the run starts: `asvdock --help` stays fast."""
    import subprocess
    import sys

    code = (
        "import sys; from asv.cli import build_parser; "
        "build_parser().parse_args(['bench', '--engine', 'ray', '--address', 'auto']); "
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
