"""A stored benchmark row is reused only while what defines its episode is unchanged.

Editing a variant file, the model file, a harbour file or a condition between two runs reruns
exactly the rows it affects (issue 26, point 1); rows given as variant files or with ``--set``
overrides run under their own name (points 5 and 6).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from asv.conditions import Condition
from asv.controllers import register
from asv.errors import ConfigurationError
from asv.harbour_file import load_harbour
from asv.vessel import wrap_angle
from benchmarks import docking
from benchmarks.config import BenchConfig
from benchmarks.definitions import row_definitions, row_settings, uses_reward_model
from benchmarks.docking import run_episodes
from benchmarks.rows import resolve_rows, split_override
from irl.model import default_model_path
from mpc.config import apply_overrides, load_spec, spec_to_toml
from mpc.registry import VARIANTS

ROOT = Path(__file__).resolve().parents[1]
MARINA = ROOT / "examples" / "harbours" / "marina.toml"
STEER = "test-definitions-steer"


class Steer:
    """A PD law straight at the docking pose: cheap, deterministic, no model."""

    def reset(self, scenario) -> None:
        self.target = np.array(scenario.target, dtype=float)

    def act(self, t, state):
        c, s = math.cos(state[2]), math.sin(state[2])
        dx, dy = self.target[:2] - state[:2]
        err = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(self.target[2] - state[2])])
        return 3.0 * err - 15.0 * state[3:]


@register(STEER)
def _steer(**options):
    return Steer()


def _config(**kw) -> BenchConfig:
    base = dict(scenarios=1, controllers=(STEER,), oracle=False, max_time=6.0)
    base["providers"] = (__name__,)
    return BenchConfig(**{**base, **kw})


def _changed(before: dict, after: dict) -> set[str]:
    return {name for name in before if before[name] != after[name]}


# ----------------------------------------------------------------------- definitions, unit
NMPC = ("mpc-handcrafted", "mpc-learned")


def test_an_edited_spec_changes_its_own_row_only():
    base = _config(controllers=(*NMPC, STEER))
    edited = apply_overrides(VARIANTS["mpc-handcrafted"], ["terms.effort.weight=5"])
    other = dataclasses.replace(base, specs=(edited,))
    assert _changed(row_definitions(base), row_definitions(other)) == {"mpc-handcrafted"}
    # The shipped spec given as a spec is the same row as the shipped name.
    same = dataclasses.replace(base, specs=(VARIANTS["mpc-handcrafted"],))
    assert row_definitions(same) == row_definitions(base)


def test_a_model_file_defines_the_rows_that_read_maps(tmp_path):
    assert uses_reward_model(VARIANTS["mpc-learned"])
    assert not uses_reward_model(VARIANTS["mpc-handcrafted"])
    model = tmp_path / "m.pt"
    shutil.copy(default_model_path(), model)
    base = _config(controllers=(*NMPC, STEER), model=str(model))
    before = row_definitions(base)
    # The shipped checkpoint's bytes under another path: the same episodes.
    assert before == row_definitions(dataclasses.replace(base, model=None))
    with open(model, "ab") as fh:
        fh.write(b"\0")  # any byte of the file counts
    # The provider's controller may read --model too: its row reruns, the expert's does not.
    assert _changed(before, row_definitions(base)) == {"mpc-learned", STEER}


def test_the_harbour_and_the_condition_define_every_row():
    harbour = load_harbour(MARINA)
    base = _config(controllers=(*NMPC, STEER), harbour=harbour)
    wider = harbour.config.waterway_width + 0.5
    moved = dataclasses.replace(
        harbour, config=dataclasses.replace(harbour.config, waterway_width=wider)
    )
    everything = {"expert", *NMPC, STEER}
    assert (
        _changed(
            row_definitions(base),
            row_definitions(_config(controllers=(*NMPC, STEER), harbour=moved)),
        )
        == everything
    )
    a = _config(controllers=(*NMPC, STEER), condition=Condition("c", current_speed=0.05))
    b = dataclasses.replace(a, condition=Condition("c", current_speed=0.1))
    assert _changed(row_definitions(a), row_definitions(b)) == everything


def test_an_edited_expert_reruns_every_row_compared_with_it(monkeypatch):
    base = _config(controllers=NMPC)
    before = row_definitions(base)
    from benchmarks import definitions

    real = definitions._controller_part
    monkeypatch.setattr(
        definitions,
        "_controller_part",
        lambda config, name: {**real(config, name), "edited": name == "expert"},
    )
    assert _changed(before, row_definitions(base)) == {"expert", *NMPC}


def test_a_provider_module_source_defines_its_row(tmp_path, monkeypatch):
    source = tmp_path / "my_provider_for_definitions.py"
    source.write_text(
        "from asv.controllers import register\n"
        "class Still:\n"
        "    def reset(self, scenario):\n"
        "        pass\n"
        "    def act(self, t, state):\n"
        "        return [0.0, 0.0, 0.0]\n"
        "@register('my-provided')\n"
        "def build(**options):\n"
        "    return Still()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    config = _config(controllers=("my-provided",), providers=("my_provider_for_definitions",))
    docking.load_providers(config.providers)
    before = row_definitions(config)
    source.write_text(source.read_text() + "# a gain changed\n")
    assert _changed(before, row_definitions(config)) == {"my-provided"}
    sys.modules.pop("my_provider_for_definitions", None)


# ---------------------------------------------------------------------- resume, end to end
@pytest.fixture()
def fixed_code(monkeypatch):
    """The package's code fingerprint held fixed (another change would move the file aside)."""
    monkeypatch.setattr(docking, "code_fingerprint", lambda model=None: "fixed")


@pytest.mark.slow
def test_editing_a_variant_file_reruns_exactly_its_rows(tmp_path, fixed_code):
    variant = tmp_path / "my-hc.toml"
    text = spec_to_toml(VARIANTS["mpc-handcrafted"]).replace(
        'name = "mpc-handcrafted"', 'name = "my-hc"'
    )
    variant.write_text(text)
    out = tmp_path / "out"

    def run() -> docking.RunResult:
        names, specs = resolve_rows([STEER, str(variant)])
        config = _config(controllers=names, specs=specs, max_time=2.0)
        return run_episodes(config, out, workers=1, progress=False)

    first = run()
    assert (first.ran, first.resumed) == (3, 0)
    assert [r.controller for r in first.records] == ["expert", STEER, "my-hc"]
    assert (run().ran, run().resumed) == (0, 3)
    spec = load_spec(variant)
    variant.write_text(spec_to_toml(apply_overrides(spec, ["terms.effort.weight=5"])))
    again = run()
    assert (again.ran, again.resumed, again.rerun_stale) == (1, 2, 1)
    assert run().ran == 0  # the new row is the one resumed now, not the stale one


def test_an_edited_condition_or_model_reruns_exactly_its_rows(tmp_path, fixed_code):
    model = tmp_path / "m.pt"
    model.write_bytes(b"a checkpoint that only the provider's row could read")
    config = _config(condition=Condition("calm"), model=str(model))
    first = run_episodes(config, tmp_path, workers=1, progress=False)
    assert (first.ran, first.resumed) == (2, 0)
    model.write_bytes(b"another checkpoint")
    again = run_episodes(config, tmp_path, workers=1, progress=False)
    assert (again.ran, again.resumed, again.rerun_stale) == (1, 1, 1)
    assert again.records[1].definition == row_definitions(config)[STEER]
    windy = dataclasses.replace(config, condition=Condition("calm", current_speed=0.05))
    third = run_episodes(windy, tmp_path, workers=1, progress=False)
    assert (third.ran, third.resumed, third.rerun_stale) == (2, 0, 2)


def test_other_command_line_settings_are_still_refused(tmp_path, fixed_code):
    run_episodes(_config(), tmp_path, workers=1, progress=False)
    with pytest.raises(ConfigurationError, match="max_time"):
        run_episodes(_config(max_time=7.0), tmp_path, workers=1, progress=False)


# ------------------------------------------------------------------ rows from the command line
def test_variant_files_run_under_their_name_and_overrides_target_rows(tmp_path):
    variant = tmp_path / "v.toml"
    variant.write_text(
        spec_to_toml(VARIANTS["mpc-learned"]).replace('name = "mpc-learned"', 'name = "mine"')
    )
    names, specs = resolve_rows(["expert", "mpc-handcrafted", str(variant)])
    assert names == ("mpc-handcrafted", "mine") and [s.name for s in specs] == ["mine"]
    names, specs = resolve_rows(["mpc-handcrafted", str(variant)], ["mine:terms.effort.weight=3"])
    assert [s.name for s in specs] == ["mine"]
    effort = {t.name: t.weight for t in specs[0].terms}["effort"]
    assert effort == 3.0
    # Unprefixed: every NMPC row; a row lacking the key names itself and the prefix.
    names, specs = resolve_rows(["mpc-handcrafted", "mpc-learned"], ["terms.effort.weight=2"])
    assert {s.name: {t.name: t.weight for t in s.terms}["effort"] for s in specs} == {
        "mpc-handcrafted": 2.0,
        "mpc-learned": 2.0,
    }
    with pytest.raises(ConfigurationError, match="row 'mpc-handcrafted'.*NAME:KEY=VALUE"):
        resolve_rows(["mpc-handcrafted", "mpc-learned"], ["terms.learned_reward.weight=2"])
    with pytest.raises(ConfigurationError, match="not an NMPC row"):
        resolve_rows(["mpc-handcrafted"], ["expert:terms.effort.weight=2"])
    with pytest.raises(ConfigurationError, match="no NMPC row"):
        resolve_rows(["expert"], ["terms.effort.weight=2"])
    with pytest.raises(ConfigurationError, match="two rows named 'mine'"):
        resolve_rows([str(variant), str(variant)])


def test_split_override():
    assert split_override("terms.a.weight=1") == (None, "terms.a.weight=1")
    assert split_override("mpc-x:terms.a.weight=1") == ("mpc-x", "terms.a.weight=1")
    assert split_override('solver.name="a:b"') == (None, 'solver.name="a:b"')


def test_row_settings_record_the_overrides_and_the_spec():
    spec = apply_overrides(VARIANTS["mpc-handcrafted"], ["terms.effort.weight=5"])
    config = _config(
        controllers=("mpc-handcrafted", "mpc-learned"),
        specs=(spec,),
        overrides=("mpc-handcrafted:terms.effort.weight=5",),
    )
    settings = row_settings(config)
    assert settings["mpc-handcrafted"]["source"] == "spec"
    assert settings["mpc-handcrafted"]["overrides"] == ["mpc-handcrafted:terms.effort.weight=5"]
    assert settings["mpc-learned"] == {
        "definition": row_definitions(config)["mpc-learned"],
        "source": "shipped",
        "overrides": [],
    }
    assert settings["expert"]["source"] == "code"
    with pytest.raises(ConfigurationError, match="among the controllers"):
        _config(controllers=("mpc-learned",), specs=(spec,))
