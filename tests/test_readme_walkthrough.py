"""The README's walk-through "Change one cost weight and compare" runs as written (issue 26).

Its commands are read from the README's ``sh`` block and run in a fresh directory through
``asvdock``'s entry point (``> FILE`` is the only shell syntax it uses: stdout to FILE). Then
the effects the README promises are checked: the variant file is the overridden spec, the
bench ran both rows, and an edited variant reruns only its own row.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shlex
from pathlib import Path

import pytest

from asv.cli import main
from mpc.config import load_spec

ROOT = Path(__file__).resolve().parents[1]
HEADING = "## Change one cost weight and compare"


def walkthrough() -> list[str]:
    """The commands of the walk-through's ``sh`` block, comments stripped."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index(HEADING) :]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    lines = [line.split("  #")[0].strip() for line in block.splitlines()]
    return [line for line in lines if line]


def run(command: str) -> None:
    """One walk-through line through ``asvdock``'s main, ``> FILE`` redirecting stdout."""
    words = shlex.split(command)
    assert words[0] == "asvdock", command
    target = None
    if ">" in words:
        at = words.index(">")
        words, target = words[:at], words[at + 1]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(words[1:])
    assert status == 0, (command, status)
    if target:
        Path(target).write_text(out.getvalue())


def test_the_walkthrough_is_short():
    assert 1 <= len(walkthrough()) <= 5


@pytest.mark.slow
@pytest.mark.acceptance  # a minute of its own: CI runs it (make test-acceptance)
def test_the_walkthrough_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from benchmarks import docking

    # Held fixed: an edit of the package's code between the two benches (another test
    # process's doing, never the user's) would move the whole file aside.
    monkeypatch.setattr(docking, "code_fingerprint", lambda model=None: "fixed")
    commands = walkthrough()
    for command in commands:
        run(command)
    spec = load_spec("no-heading.toml")
    weights = {t.name: t.weight for t in spec.terms}
    assert spec.name == "no-heading" and weights["heading_alignment"] == 0.0
    summary = json.loads(Path("out/try/summary.json").read_text())
    assert summary["rows"] == ["expert", "mpc-handcrafted", "no-heading"]
    assert summary["row_settings"]["no-heading"]["source"] == "spec"
    assert Path("out/try/compare_paper_test_00.png").stat().st_size > 10_000
    # "Edit a weight in no-heading.toml and run the same bench again: only that row's
    # episodes run again."
    text = Path("no-heading.toml").read_text()
    Path("no-heading.toml").write_text(
        re.sub(r'(name = "effort"\nweight = )[0-9.e+-]+', r"\g<1>0.5", text)
    )
    assert {t.name: t.weight for t in load_spec("no-heading.toml").terms}["effort"] == 0.5
    bench = next(c for c in commands if c.startswith("asvdock bench"))
    run(bench)
    run_info = json.loads(Path("out/try/summary.json").read_text())["run"]
    scenarios = 1
    assert run_info["episodes_run"] == run_info["episodes_rerun_stale"] == scenarios
    assert run_info["episodes_resumed"] == 2 * scenarios
