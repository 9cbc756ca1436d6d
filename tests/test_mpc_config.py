"""Tests of NMPC configuration files and specs: valid files load, bad ones are rejected with a
clear ConfigurationError that names the file and the entry."""

from __future__ import annotations

import importlib.util
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from asv import controllers
from asv.errors import ConfigurationError
from mpc.config import (
    ConstraintConfig,
    ControllerSpec,
    MpcConfig,
    SolverConfig,
    TermSpec,
    load_spec,
    spec_from_dict,
    spec_to_dict,
    spec_to_toml,
)
from mpc.controller import VARIANTS
from mpc.registry import load_variants

VARIANT_DIR = Path(__file__).resolve().parents[1] / "mpc" / "variants"

GOOD = """
name = "my-variant"
description = "a test"
reward_model = "handcrafted"

[mpc]
horizon = 12
dt = 0.25

[solver]
max_iter = 15

[constraints]
collision = "hard"
speed_limits = [0.3, 0.1, 0.1, 0.1]

[[terms]]
name = "goal_pose"
weight = 2.5
active_within = 2.0
heading_weight = 1.0

[[terms]]
name = "effort"
weight = 0.1

[[terms]]
name = "effort"
label = "more_effort"
weight = 1
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_good_file_loads(tmp_path):
    spec = load_spec(write(tmp_path, GOOD))
    assert spec.name == "my-variant" and spec.reward_model == "handcrafted"
    assert spec.mpc.horizon == 12 and spec.mpc.dt == 0.25 and spec.mpc.solver.max_iter == 15
    assert spec.mpc.constraints.collision == "hard"
    assert spec.mpc.constraints.speed_limits == (0.3, 0.1, 0.1, 0.1)
    assert [t.key for t in spec.terms] == ["goal_pose", "effort", "more_effort"]
    assert spec.weights() == {"goal_pose": 2.5, "effort": 0.1, "more_effort": 1.0}
    assert dict(spec.terms[0].options) == {"active_within": 2.0, "heading_weight": 1.0}


def test_round_trip_through_dict():
    for spec in VARIANTS.values():
        again = spec_from_dict(spec_to_dict(spec), spec.name)
        assert spec_to_dict(again) == spec_to_dict(spec)


def test_the_variants_are_the_shipped_files():
    files = sorted(VARIANT_DIR.glob("*.toml"))
    assert [f.stem for f in files] == list(VARIANTS)
    assert {"mpc-learned", "mpc-handcrafted", "mpc-learned-fast"} <= set(VARIANTS)
    for path in files:
        spec = load_spec(path)
        assert spec_to_dict(spec) == spec_to_dict(VARIANTS[path.stem]), path.name
        # Each file is written out in full (every option), as spec_to_toml writes it.
        assert path.read_text() == spec_to_toml(spec), path.name
    # Registered by name in the controller registry.
    assert set(VARIANTS) <= set(controllers.names())


def test_the_variant_files_are_package_data():
    pyproject = tomllib.loads((VARIANT_DIR.parents[1] / "pyproject.toml").read_text())
    assert "variants/*.toml" in pyproject["tool"]["setuptools"]["package-data"]["mpc"]
    found = sorted(e.name for e in resources.files("mpc").joinpath("variants").iterdir())
    assert [n for n in found if n.endswith(".toml")] == [f"{name}.toml" for name in VARIANTS]


def test_a_variant_file_must_be_named_after_its_variant(tmp_path):
    write(tmp_path, GOOD, "other-name.toml")
    with pytest.raises(ConfigurationError, match="'my-variant' in 'other-name.toml'"):
        load_variants(tmp_path)
    with pytest.raises(ConfigurationError, match="no variant files"):
        load_variants(tmp_path / "empty")
    write(tmp_path, GOOD, "my-variant.toml")
    (tmp_path / "other-name.toml").unlink()
    assert list(load_variants(tmp_path)) == ["my-variant"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('name = "goal_pose"', 'name = "goal_posture"'), "unknown cost term 'goal_posture'"),
        (("weight = 2.5", "weight = -1.0"), "weight must be >= 0"),
        (("weight = 2.5", 'weight = "heavy"'), "weight must be a number"),
        (("weight = 2.5", "weight = true"), "weight must be a number"),
        (("weight = 2.5", "weight = nan"), "weight must be finite"),
        (("heading_weight = 1.0", "heading_wieght = 1.0"), "no option.*heading_wieght"),
        (("horizon = 12", "horizon = 0"), "mpc.horizon"),
        (("horizon = 12", "horizont = 12"), r"\[mpc\]: unknown key"),
        (('collision = "hard"', 'collision = "sometimes"'), "constraints.collision"),
        (("max_iter = 15", 'name = "snopt"'), "solver.name"),
        (('label = "more_effort"', 'label = "effort"'), "labels must be unique"),
        (("[mpc]", "[mcp]"), "unknown key"),
        (("speed_limits = [0.3, 0.1, 0.1, 0.1]", "speed_limits = [0.3]"), "speed_limits"),
    ],
)
def test_bad_files_are_rejected(tmp_path, change, message):
    old, new = change
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigurationError, match=message) as info:
        load_spec(path)
    assert str(path) in str(info.value)  # the message names the file


def test_missing_pieces_are_rejected(tmp_path):
    with pytest.raises(ConfigurationError, match="no such controller config"):
        load_spec(tmp_path / "absent.toml")
    with pytest.raises(ConfigurationError, match="at least one"):
        load_spec(write(tmp_path, 'name = "x"\n'))
    with pytest.raises(ConfigurationError, match="needs 'name' and 'weight'"):
        load_spec(write(tmp_path, '[[terms]]\nname = "effort"\n'))
    with pytest.raises(ConfigurationError, match="not valid TOML"):
        load_spec(write(tmp_path, "[[terms]\n"))
    with pytest.raises(ConfigurationError, match=".toml or .yaml"):
        load_spec(write(tmp_path, GOOD, "c.json"))


@pytest.mark.skipif(importlib.util.find_spec("yaml") is not None, reason="PyYAML installed")
def test_yaml_without_pyyaml_says_so(tmp_path):
    with pytest.raises(ConfigurationError, match="PyYAML"):
        load_spec(write(tmp_path, "name: x\n", "c.yaml"))


@pytest.mark.skipif(importlib.util.find_spec("yaml") is None, reason="PyYAML not installed")
def test_yaml_file_loads(tmp_path):
    text = "name: y\nterms:\n  - name: effort\n    weight: 0.5\n"
    assert load_spec(write(tmp_path, text, "c.yaml")).weights() == {"effort": 0.5}


def test_dataclasses_validate_themselves():
    with pytest.raises(ConfigurationError):
        MpcConfig(dt=0.05, control_period=0.1)  # control period longer than the step
    with pytest.raises(ConfigurationError):
        MpcConfig(reward_field=(3, 20))
    with pytest.raises(ConfigurationError):
        SolverConfig(hessian="bfgs")
    with pytest.raises(ConfigurationError):
        ConstraintConfig(n_boxes=0)
    with pytest.raises(ConfigurationError, match="fatrop"):
        MpcConfig(solver=SolverConfig(name="fatrop"))  # soft collision by default
    with pytest.raises(ConfigurationError, match="at least one"):
        ControllerSpec(name="empty", terms=())
    with pytest.raises(ConfigurationError, match="weight must be >= 0"):
        TermSpec("effort", -0.5)
