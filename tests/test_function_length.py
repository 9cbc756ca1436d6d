"""No function of the four floors runs past 80 lines of code without saying why.

Lines are counted from ``def`` to the function's last line, its docstring left out (numpydoc
docstrings with shapes and units are asked for, and should not push code apart). A longer
function states its reason in a docstring paragraph that starts with ``Length:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = ("asv", "irl", "mpc", "benchmarks")
LIMIT = 80


def code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of ``node`` without its docstring."""
    lines = node.end_lineno - node.lineno + 1
    if ast.get_docstring(node, clean=False) is not None:
        doc = node.body[0]
        lines -= doc.end_lineno - doc.lineno + 1
    return lines


def long_functions(source: str) -> list[tuple[str, int, bool]]:
    """(name, code lines, states a reason) of each function of ``source`` over the limit."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = code_lines(node)
            if n > LIMIT:
                doc = ast.get_docstring(node) or ""
                reason = any(p.strip().startswith("Length:") for p in doc.split("\n\n"))
                out.append((node.name, n, reason))
    return out


def test_the_counter_leaves_the_docstring_out_and_sees_a_reason():
    body = "\n".join(f"    x{i} = {i}" for i in range(LIMIT))  # def line + 80: 81 lines
    doc = '    """Doc.\n\n    More.\n    """\n'
    assert long_functions(f"def f():\n{doc}{body}\n") == [("f", LIMIT + 1, False)]
    assert long_functions(f"def f():\n{doc}{body[: body.rindex(chr(10))]}\n") == []
    why = '    """Doc.\n\n    Length: one line per option.\n    """\n'
    assert long_functions(f"def f():\n{why}{body}\n") == [("f", LIMIT + 1, True)]


def test_no_function_runs_past_80_lines_without_a_stated_reason():
    offenders = [
        f"{path.relative_to(ROOT)}: {name} ({n} lines)"
        for top in FLOORS
        for path in sorted((ROOT / top).rglob("*.py"))
        for name, n, reason in long_functions(path.read_text())
        if not reason
    ]
    assert not offenders, "functions over 80 lines with no 'Length:' reason: " + ", ".join(
        offenders
    )
