"""The four floors hold (issue 19, point 3): asv (1) -> irl (2) -> mpc (3) -> benchmarks (4).

Read from the source with :mod:`ast`, every import counts, at module level or inside a
function, and so does ``importlib.import_module("...")`` with a literal name:

* no module imports a module of a higher floor (except the :data:`KNOWN_UPWARD` ones that
  issue 19 still has to move, each of which must still exist: fixing one means deleting its
  line here);
* no two modules of ``mpc`` import each other, directly or round a longer circle (except
  :data:`KNOWN_CYCLES`, likewise);
* no string constant on floor 1 names a module of a higher floor: controllers and
  subcommands of the upper floors are found through pyproject's entry points.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from asv import cli, controllers
from asv.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[1]
FLOORS = {"asv": 1, "irl": 2, "mpc": 3, "benchmarks": 4}

#: Upward imports that are allowed (importer, imported): none. The features live on floor 1;
#: the env and the CLI's --model check get reward models from irl's factory through an entry
#: point (asv.reward_models), or injected.
KNOWN_UPWARD: set[tuple[str, str]] = set()
#: Circles that are allowed: none (the solver strategies of mpc.strategy see the controller
#: through a protocol of their own, mpc.strategy.StepProblem).
KNOWN_CYCLES: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {
    _module_name(p): p
    for top in FLOORS
    for p in sorted((ROOT / top).rglob("*.py"))
    if "__pycache__" not in p.parts
}


def _absolute(name: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def imports_of(name: str, path: Path, tree: ast.AST | None = None) -> set[str]:
    """Every module ``name`` imports, anywhere in it (``from a import b``: ``a``, and ``a.b``
    when that is a module)."""
    out: set[str] = set()
    for node in ast.walk(tree or ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            module = _absolute(name, path, node)
            out.add(module)
            out |= {f"{module}.{a.name}" for a in node.names if f"{module}.{a.name}" in MODULES}
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                out.add(node.args[0].value)
    return out


TREES = {name: ast.parse(path.read_text()) for name, path in MODULES.items()}
GRAPH = {name: imports_of(name, path, TREES[name]) for name, path in MODULES.items()}


def floor(module: str) -> int:
    return FLOORS.get(module.split(".")[0], 0)  # 0: the standard library and dependencies


# ---------------------------------------------------------------------------- the scanner
def test_the_scanner_sees_imports_in_functions_relative_ones_and_import_module(tmp_path):
    path = tmp_path / "asv" / "envs" / "fake.py"
    source = (
        "import os\nfrom . import spaces\nfrom ..vessel import CYBERSHIP_II\n"
        "def f():\n    from mpc.config import load_spec\n"
        "    importlib.import_module('benchmarks.docking')\n"
    )
    tree = ast.parse(source)
    found = imports_of("asv.envs.fake", path, tree)
    assert {"os", "asv.envs", "asv.vessel", "mpc.config", "benchmarks.docking"} <= found
    assert floor("mpc.config") == 3 and floor("numpy") == 0


# ---------------------------------------------------------------------------------- floors
def test_no_module_imports_a_higher_floor():
    upward = {
        (name, target)
        for name, targets in GRAPH.items()
        for target in targets
        if floor(target) > floor(name) and target in MODULES
    }
    new = sorted(upward - KNOWN_UPWARD)
    assert not new, f"imports of a higher floor: {new}"
    fixed = sorted(KNOWN_UPWARD - upward)
    assert not fixed, f"no longer imported (delete from KNOWN_UPWARD): {fixed}"


def _cycle_edges(package: str) -> set[tuple[str, str]]:
    """Edges (a, b) of the import graph within ``package`` that lie on a circle."""
    graph = {
        n: {t for t in ts if t in MODULES and t.startswith(package + ".") and t != n}
        for n, ts in GRAPH.items()
        if n.startswith(package + ".")
    }

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            node = todo.pop()
            if node == goal:
                return True
            if node not in seen:
                seen.add(node)
                todo.extend(graph.get(node, ()))
        return False

    return {(a, b) for a, bs in graph.items() for b in bs if reaches(b, a)}


def test_no_circular_imports_within_mpc():
    edges = {tuple(sorted(edge)) for edge in _cycle_edges("mpc")}
    new = sorted(edges - KNOWN_CYCLES)
    assert not new, f"modules of mpc on an import circle: {new}"
    assert not KNOWN_CYCLES - edges, "a known circle is gone: delete it from KNOWN_CYCLES"
    # The registry of specs and the controller no longer import each other.
    assert "mpc.controller" not in GRAPH["mpc.registry"]


def test_the_cycle_finder_finds_a_circle():
    GRAPH["mpc.fake_a"], GRAPH["mpc.fake_b"] = {"mpc.fake_b"}, {"mpc.fake_a"}
    MODULES["mpc.fake_a"] = MODULES["mpc.fake_b"] = Path("x")
    try:
        assert ("mpc.fake_a", "mpc.fake_b") in _cycle_edges("mpc")
    finally:
        for name in ("mpc.fake_a", "mpc.fake_b"):
            del GRAPH[name], MODULES[name]


def test_floor_1_names_no_module_of_a_higher_floor_in_a_string():
    pattern = re.compile(r"(irl|mpc|benchmarks)(\.\w+)*(:\w+)?")
    named = [
        (name, node.value)
        for name, tree in TREES.items()
        if floor(name) == 1
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and pattern.fullmatch(node.value)
    ]
    assert not named, f"upper-floor modules named on floor 1 (use an entry point): {named}"


# ---------------------------------------------------------------------------- entry points
def _declared(group: str) -> dict[str, str]:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return pyproject["project"]["entry-points"][group]


@pytest.mark.parametrize("group", [controllers.ENTRY_POINTS, cli.COMMAND_ENTRY_POINTS])
def test_the_installed_entry_points_are_pyprojects(group):
    installed = {p.name: p.value for p in metadata.entry_points(group=group)}
    assert installed == _declared(group), (
        "the installed metadata is older than pyproject.toml: run pip install -e . (or make)"
    )
    for module in installed.values():
        assert module in MODULES, module


def test_the_providers_are_the_modules_of_the_old_list_and_the_baselines():
    assert controllers.provider_modules()[:5] == [
        "irl.bc",  # by entry name: bc, expert, expert-rules, mpc, oracle
        "asv.expert",
        "asv.expert_rules",
        "mpc.providers",
        "benchmarks.oracle",
    ]
    # (That they register every controller is held where the controllers are tested:
    # tests/test_mpc_config.py, tests/test_variants_cli.py.)


def test_a_module_listed_in_command_modules_still_registers(tmp_path, monkeypatch):
    (tmp_path / "asv_test_extra_command.py").write_text(
        "def register(sub):\n    sub.add_parser('extra-test-command')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "COMMAND_MODULES", (*cli.COMMAND_MODULES, "asv_test_extra_command"))
    try:
        parser = cli.build_parser()
        (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        assert {"extra-test-command", "bench", "dock", "train", "show"} <= set(sub.choices)
    finally:
        sys.modules.pop("asv_test_extra_command", None)
    # An entry point's module also listed there registers once (argparse refuses twice).
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("benchmarks.cli",))
    assert cli.command_modules().count("benchmarks.cli") == 1


def test_no_entry_points_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(metadata, "entry_points", lambda group: [])
    for call in (controllers.provider_modules, cli.command_modules):
        with pytest.raises(ConfigurationError, match="reinstall"):
            call()
