"""``asvdock controllers``, ``asvdock show``, ``--version``, and ``dock``'s threads and
overrides (issue 26, points 3, 4 and 6)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asv import controllers
from asv.cli import main
from mpc.config import load_spec, spec_to_dict
from mpc.registry import VARIANTS


def test_controllers_lists_every_registered_name_with_a_description(capsys):
    assert main(["controllers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == controllers.names()
    # Every shipped controller says what it is (other test files may register bare ones in
    # this process: their lines are the name alone).
    described = dict(line.split(maxsplit=1) for line in lines if len(line.split()) > 1)
    for name in [*VARIANTS, "expert", "oracle"]:
        assert described.get(name, "").strip(), f"{name} has no description"
    learned = next(line for line in lines if line.startswith("mpc-learned "))
    assert VARIANTS["mpc-learned"].description in learned


def test_show_prints_a_spec_that_loads_back_as_the_same_spec(capsys, tmp_path):
    assert main(["show", "mpc-learned-rt"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "copy.toml"
    path.write_text(text)
    assert spec_to_dict(load_spec(path)) == spec_to_dict(VARIANTS["mpc-learned-rt"])


def test_show_applies_overrides_and_warns_when_nothing_pulls(capsys, tmp_path):
    args = ["show", "mpc-handcrafted", "--set", "terms.goal_pose.weight=0"]
    args += ["--set", "terms.cost_to_go.weight=0"]
    assert main(args) == 0
    out, err = capsys.readouterr()
    path = tmp_path / "s.toml"
    path.write_text(out)
    weights = {t.name: t.weight for t in load_spec(path).terms}
    assert weights["goal_pose"] == 0.0 and weights["cost_to_go"] == 0.0
    assert "asvdock: warning:" in err and "target" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["show", "expert"], "not an NMPC variant"),
        (["show", "mpc-learned", "--set", "terms.nope.weight=1"], "nope"),
        (["show", "mpc-learned", "--set", "no-equals-sign"], "no-equals-sign"),
        (["show", "missing.toml"], "missing.toml"),
    ],
)
def test_show_refuses_in_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("asvdock: error:") and err.count("\n") == 1 and message in err


def test_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("asvdock ") and len(out.split()) >= 2


class _Still:
    name = "still"

    def reset(self, scenario) -> None:
        pass

    def act(self, t, state):
        return np.zeros(3)


def test_dock_runs_torch_on_one_thread_unless_asked(monkeypatch, tmp_path):
    """bench runs every network on one thread; dock did not (265 ms steps on a busy machine
    against 2.1 ms): it now does the same, and --threads sets the count."""
    import torch

    from mpc import cli as dock_cli

    seen = {}

    def build(name, model, record, overrides):
        seen["overrides"] = overrides
        return _Still()

    monkeypatch.setattr(dock_cli, "_build", build)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        out = tmp_path / "d.json"
        argv = ["dock", "--seed", "3", "--controller", "x", "--max-time", "0.5"]
        assert main([*argv, "--no-progress", "--json", str(out)]) == 0
        assert torch.get_num_threads() == 1
        assert json.loads(out.read_text())["threads"] == 1
        argv += ["--threads", "2", "--set", "terms.effort.weight=1", "--json", str(out)]
        assert main(argv) == 0  # with its progress line
        assert torch.get_num_threads() == 2
        summary = json.loads(out.read_text())
        assert summary["overrides"] == ["terms.effort.weight=1"] == seen["overrides"]
    finally:
        torch.set_num_threads(before)


def test_dock_with_overrides_builds_the_overridden_spec(monkeypatch):
    from mpc import cli as dock_cli
    from mpc import controller as nmpc

    built = {}

    def fake(spec, **options):
        built["spec"] = spec
        return _Still()

    monkeypatch.setattr(nmpc, "make_controller", fake)
    dock_cli._build("mpc-handcrafted", None, False, ["terms.effort.weight=7"])
    weights = {t.name: t.weight for t in built["spec"].terms}
    assert weights["effort"] == 7.0
