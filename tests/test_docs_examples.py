"""The documentation cannot drift from the code.

* Every fenced ``python`` block of README.md and docs/*.md is run, in a fresh namespace and a
  temporary working directory (so examples may write ``out/...``). Keep examples small and
  fast; a sketch that is not meant to run goes in a ``text`` block.
* Every ``--option`` the README's command table lists for a subcommand exists in that
  subcommand's parser, and every subcommand has a row.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from asv.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)


def python_blocks() -> list[tuple[str, str]]:
    """(id, source) of every fenced python block, id = file:line."""
    blocks = []
    for doc in DOCS:
        text = doc.read_text()
        for match in FENCE.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            blocks.append((f"{doc.relative_to(ROOT)}:{line}", match.group(1)))
    return blocks


BLOCKS = python_blocks()


def test_the_readme_has_a_python_example():
    assert any(name.startswith("README.md") for name, _ in BLOCKS)


@pytest.mark.parametrize("source", [s for _, s in BLOCKS], ids=[n for n, _ in BLOCKS])
def test_documented_python_example_runs(source, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # dont_inherit: an example runs as a user's script would, without this module's
    # ``from __future__ import annotations`` (string annotations break a dataclass defined
    # in a namespace that is no module).
    code = compile(source, "<doc example>", "exec", dont_inherit=True)
    exec(code, {"__name__": "__doc_example__"})


def subparsers() -> dict:
    parser = build_parser()
    (action,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    return dict(action.choices)


def readme_command_rows() -> dict[str, str]:
    """Subcommand -> its row's first cell, from the README's command table."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        match = re.match(r"\| `asvdock ([a-z-]+)(.*?)` \|", line)
        if match:
            rows[match.group(1)] = match.group(2)
    return rows


def test_every_subcommand_has_a_readme_row():
    assert sorted(readme_command_rows()) == sorted(subparsers())


@pytest.mark.parametrize("command", sorted(readme_command_rows()))
def test_readme_options_exist_in_the_parser(command):
    options = set(re.findall(r"--[a-z][a-z0-9-]*", readme_command_rows()[command]))
    known = set(subparsers()[command]._option_string_actions)
    assert options, f"no options listed for {command}"
    assert options <= known, f"README lists {sorted(options - known)} for asvdock {command}"
