"""Variant files as overlays (issue 19, point 4): ``extends`` plus the lines that differ.

The shipped variants are checked against their resolved specs as they were when each file was
a complete copy (``tests/fixtures/variant_specs.json``, written by ``spec_to_dict`` from those
files before they became overlays): the same specs, term and option order included, so every
controller, and every stored benchmark row's definition, is unchanged. Entries changed on
purpose since: ``mpc-learned-rt`` (``solver.jit = true``, its QP data compiled, 2026-12-24).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import pytest

from asv.cli import main
from asv.errors import ConfigurationError
from mpc.config import MAX_EXTENDS, load_spec, spec_from_dict, spec_to_dict
from mpc.registry import VARIANTS

VARIANT_DIR = Path(__file__).resolve().parents[1] / "mpc" / "variants"
REFERENCE = json.loads((Path(__file__).parent / "fixtures" / "variant_specs.json").read_text())
BASES = ("mpc-learned-ipopt", "mpc-handcrafted-ipopt")
#: Variants written as overlays from the start, so with no complete copy to compare against
#: (tests/test_mppi.py checks that they keep their base's problem).
BORN_AS_OVERLAYS = (
    "mppi-handcrafted",
    "mppi-learned",
    "mpc-handcrafted-rules",
    "mpc-learned-route",
)


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def refused(path: Path, *needles: str) -> str:
    with pytest.raises(ConfigurationError) as info:
        load_spec(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    for needle in needles:
        assert needle in message, message
    return message


def terms_of(spec) -> list[tuple[str, float, dict]]:
    return [(t.key, t.weight, dict(t.options)) for t in spec.terms]


# ----------------------------------------------------------------------- shipped variants
def test_every_shipped_variant_resolves_to_its_spec_before_the_overlays():
    assert sorted(VARIANTS) == sorted([*REFERENCE, *BORN_AS_OVERLAYS])
    for name, spec in VARIANTS.items():
        if name in BORN_AS_OVERLAYS:
            continue
        # json.dumps keeps key order: the terms' and their options' order are checked too.
        assert json.dumps(spec_to_dict(spec)) == json.dumps(REFERENCE[name]), name
        assert spec == spec_from_dict(REFERENCE[name], name), name


def test_every_shipped_variant_file_is_at_most_20_lines_and_all_but_the_bases_extend():
    for path in sorted(VARIANT_DIR.glob("*.toml")):
        text = path.read_text()
        assert len(text.splitlines()) <= 20, path.name
        assert ("extends = " in text) == (path.stem not in BASES), path.name


def test_show_prints_the_resolved_spec_of_an_overlay(capsys, tmp_path):
    assert main(["show", "mpc-learned-no-observer"]) == 0
    text = capsys.readouterr().out
    assert "extends" not in text and "[[terms]]" in text
    again = load_spec(write(tmp_path, "mpc-learned-no-observer.toml", text))
    assert again == VARIANTS["mpc-learned-no-observer"]
    assert not again.mpc.observer.enabled
    assert terms_of(again) == terms_of(VARIANTS["mpc-learned"])


# -------------------------------------------------------------------------------- merging
def test_a_table_key_replaces_the_bases_and_the_rest_is_inherited(tmp_path):
    path = write(
        tmp_path,
        "mine.toml",
        'extends = "mpc-learned"\n[mpc]\nhorizon = 12\n[solver]\nmax_iter = 7\n',
    )
    spec, base = load_spec(path), VARIANTS["mpc-learned"]
    assert spec.name == "mine"  # the file's own name, never the base's
    assert spec.mpc.horizon == 12 and spec.mpc.solver.max_iter == 7
    assert spec.mpc.dt == base.mpc.dt and spec.mpc.solver.tol == base.mpc.solver.tol
    assert spec.description == base.description and spec.reward_model == base.reward_model
    assert terms_of(spec) == terms_of(base)


def test_solver_options_are_merged_option_by_option(tmp_path):
    base = write(
        tmp_path,
        "base.toml",
        'extends = "mpc-learned"\n[solver.options]\n'
        '"ipopt.tol" = 1e-5\n"ipopt.acceptable_iter" = 3\n',
    )
    top = write(
        tmp_path, "top.toml", 'extends = "base.toml"\n[solver.options]\n"ipopt.tol" = 1e-6\n'
    )
    assert dict(load_spec(base).mpc.solver.options)["ipopt.tol"] == 1e-5
    assert dict(load_spec(top).mpc.solver.options) == {
        "ipopt.tol": 1e-6,
        "ipopt.acceptable_iter": 3,
    }


def test_a_term_is_changed_in_place_key_by_key(tmp_path):
    path = write(
        tmp_path,
        "mine.toml",
        'extends = "mpc-learned"\n[[terms]]\nname = "goal_pose"\nweight = 9.0\nramp = 0.25\n',
    )
    spec = load_spec(path)
    expected = [
        (k, 9.0, {**o, "ramp": 0.25}) if k == "goal_pose" else (k, w, o)
        for k, w, o in terms_of(VARIANTS["mpc-learned"])
    ]
    assert terms_of(spec) == expected  # same position; active_within, heading_weight kept
    assert all(t.label is None for t in spec.terms)


def test_a_term_is_found_by_its_label_and_a_new_one_is_appended(tmp_path):
    write(
        tmp_path,
        "base.toml",
        'extends = "mpc-handcrafted"\n'
        '[[terms]]\nname = "effort"\nlabel = "more_effort"\nweight = 1.0\n',
    )
    path = write(
        tmp_path,
        "top.toml",
        'extends = "base.toml"\n[[terms]]\nlabel = "more_effort"\nweight = 3.0\n',
    )
    keys = [t.key for t in VARIANTS["mpc-handcrafted"].terms]
    spec = load_spec(path)
    assert [t.key for t in spec.terms] == [*keys, "more_effort"]
    assert spec.terms[-1].name == "effort" and spec.terms[-1].weight == 3.0
    assert spec.weights()["effort"] == VARIANTS["mpc-handcrafted"].weights()["effort"]


def test_remove_and_replace_terms(tmp_path):
    path = write(
        tmp_path,
        "mine.toml",
        'extends = "mpc-handcrafted"\nremove_terms = ["cost_to_go", "velocity"]\n'
        'replace_terms = ["goal_pose"]\n[[terms]]\nname = "goal_pose"\nweight = 2.0\n',
    )
    spec = load_spec(path)
    assert [t.key for t in spec.terms] == [
        "goal_pose",
        "heading_alignment",
        "clearance",
        "effort",
        "smoothness",
    ]
    assert spec.terms[0].weight == 2.0 and spec.terms[0].options == ()  # options left out: gone


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ('extends = "mpc-learned"\nremove_terms = ["nope"]\n', ("remove_terms", "nope")),
        ('extends = "mpc-learned"\nremove_terms = "effort"\n', ("list of term labels",)),
        ('extends = "mpc-learned"\nreplace_terms = ["effort"]\n', ("no [[terms]] entry",)),
        (
            'extends = "mpc-learned"\nremove_terms = ["effort"]\nreplace_terms = ["effort"]\n',
            ("both removed and replaced",),
        ),
        (
            'extends = "mpc-learned"\n'
            '[[terms]]\nlabel = "effort"\nname = "smoothness"\nweight = 1\n',
            ("cannot change its name",),
        ),
        (
            'extends = "mpc-learned"\n[[terms]]\nname = "effort"\nweight = 1\n'
            '[[terms]]\nname = "effort"\nweight = 2\n',
            ("given once",),
        ),
        ('extends = "mpc-learned"\n[[terms]]\nweight = 1\n', ("with a name",)),
        ('extends = "mpc-learned"\n[[terms]]\nname = "warp"\nweight = 1\n', ("warp",)),
        ('extends = "mpc-learned"\n[[terms]]\nname = "effort"\nweight = -1\n', ("weight",)),
        ('extends = "mpc-learned"\nmpc = 3\n', ("[mpc] must be a table",)),
        ('extends = "mpc-learned"\n[mpc]\nhorizon = 100000\n', ("horizon",)),
        ('extends = "mpc-learned"\nsurprise = 1\n', ("unknown key", "surprise")),
        ('remove_terms = ["effort"]\n', ("needs extends",)),
        ('extends = "mpc-nope"\n', ("not a shipped variant", "mpc-learned")),
        ('extends = "../x"\n', ("not a shipped variant",)),
        ("extends = 3\n", ("extends",)),
    ],
)
def test_bad_overlays_are_one_line_errors(tmp_path, text, needles):
    refused(write(tmp_path, "bad.toml", text), *needles)


# ------------------------------------------------------------------------- where and how deep
def test_a_base_file_must_be_inside_the_extending_files_folder(tmp_path):
    inner = tmp_path / "inner"
    inner.mkdir()
    write(tmp_path, "outside.toml", 'extends = "mpc-learned"\n')
    refused(write(inner, "a.toml", 'extends = "../outside.toml"\n'), "inside")
    refused(write(inner, "b.toml", f'extends = "{tmp_path / "outside.toml"}"\n'), "inside")
    os.symlink(tmp_path / "outside.toml", inner / "link.toml")
    refused(write(inner, "c.toml", 'extends = "link.toml"\n'), "inside")
    (inner / "sub").mkdir()
    write(inner / "sub", "deeper.toml", 'extends = "mpc-learned"\n[mpc]\nhorizon = 10\n')
    assert load_spec(write(inner, "d.toml", 'extends = "sub/deeper.toml"\n')).mpc.horizon == 10
    refused(write(inner, "e.toml", 'extends = "missing.toml"\n'), "missing.toml")


def test_a_cycle_is_refused(tmp_path):
    write(tmp_path, "a.toml", 'extends = "b.toml"\n')
    write(tmp_path, "b.toml", 'extends = "a.toml"\n')
    refused(tmp_path / "a.toml", "circle", "a.toml -> b.toml -> a.toml")
    refused(write(tmp_path, "self.toml", 'extends = "self.toml"\n'), "circle")


def test_a_chain_of_max_extends_overlays_loads_and_one_more_is_refused(tmp_path):
    write(tmp_path, "f0.toml", 'extends = "mpc-learned-ipopt"\n[mpc]\nhorizon = 10\n')
    for i in range(1, MAX_EXTENDS + 1):
        write(tmp_path, f"f{i}.toml", f'extends = "f{i - 1}.toml"\n[solver]\nmax_iter = {i}\n')
    # f(MAX-1) -> ... -> f0 -> mpc-learned-ipopt.toml: MAX_EXTENDS files above the base.
    top = load_spec(tmp_path / f"f{MAX_EXTENDS - 1}.toml")
    assert top.mpc.horizon == 10 and top.mpc.solver.max_iter == MAX_EXTENDS - 1
    refused(tmp_path / f"f{MAX_EXTENDS}.toml", "deep")


def test_an_overlay_dict_resolves_like_a_file():
    spec = spec_from_dict({"extends": "mpc-learned-ipopt", "observer": {"enabled": False}}, "x")
    expected = dataclasses.replace(
        VARIANTS["mpc-learned-no-observer"],
        name="x",
        description=VARIANTS["mpc-learned-ipopt"].description,
    )
    assert spec == expected


def test_the_overlay_example_of_docs_mpc_md_resolves_as_it_says(tmp_path):
    doc = (VARIANT_DIR.parents[1] / "docs" / "mpc.md").read_text()
    section = doc.split("### Overlays", 1)[1]
    example = section.split("```toml\n", 1)[1].split("```", 1)[0]
    spec = load_spec(write(tmp_path, "example.toml", example))
    base = VARIANTS["mpc-learned"]
    keys = [t.key for t in base.terms if t.key != "cost_to_go"]
    assert spec.name == "learned-stiff-goal" and not spec.mpc.observer.enabled
    assert [t.key for t in spec.terms] == [*keys, "more_effort"]
    goal = next(t for t in spec.terms if t.key == "goal_pose")
    assert goal.weight == 8.0 and goal.options == base.terms[keys.index("goal_pose")].options
    assert spec.mpc.constraints == base.mpc.constraints and spec.mpc.solver == base.mpc.solver
