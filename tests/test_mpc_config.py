"""Tests of NMPC configuration files and specs: valid files load, bad ones are rejected with a
clear ConfigurationError that names the file and the entry."""

from __future__ import annotations

import dataclasses
import importlib.util
import shutil
import subprocess
import tomllib
from importlib import resources
from pathlib import Path

import casadi as ca
import pytest

from asv import controllers
from asv.errors import ConfigurationError
from asv.untrusted import MAX_FILE_BYTES
from mpc import config as C
from mpc.config import (
    JIT_FLAGS,
    SOLVER_OPTIONS,
    ConstraintConfig,
    ControllerSpec,
    MpcConfig,
    ObserverConfig,
    SolverConfig,
    TermSpec,
    apply_overrides,
    load_spec,
    spec_from_dict,
    spec_to_dict,
    spec_to_toml,
    spec_warnings,
)
from mpc.controller import VARIANTS, make_controller
from mpc.registry import load_variants
from mpc.solver import compiled_functions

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
        # Each file is an overlay or a base of non-default lines: what it resolves to is held
        # by tests/test_variant_overlays.py, and spec_to_toml writes it back in full.
        assert spec_from_dict(tomllib.loads(spec_to_toml(spec)), path.stem) == spec, path.name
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


# --------------------------------------------------- untrusted files: no code, no writes

WRAPPER = "/bin/sh,-c,touch {marker}"  # gcc -wrapper runs this instead of the compiler proper


def test_the_compiler_flag_payload_would_run_a_command(tmp_path):
    """The payload is real: handed to gcc, it runs the command (so the refusal below is what
    keeps it from running)."""
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    marker, src = tmp_path / "ran", tmp_path / "empty.c"
    src.write_text("int x;\n")
    flags = ["-O0", "-wrapper", WRAPPER.format(marker=marker)]
    subprocess.run(["gcc", *flags, "-c", str(src), "-o", str(tmp_path / "e.o")], check=False)
    assert marker.exists()


def test_a_compiler_flag_payload_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    flags = ["-O0", "-wrapper", WRAPPER.format(marker=marker)]
    text = GOOD.replace("max_iter = 15", f"max_iter = 15\njit = true\njit_flags = {flags!r}")
    path = write(tmp_path, text.replace("'", '"'))
    for load in (load_spec, make_controller):
        with pytest.raises(ConfigurationError, match="'-wrapper' is not an allowed compiler flag"):
            load(path)
    with pytest.raises(ConfigurationError, match="jit_flags"):
        SolverConfig(jit=True, jit_flags=tuple(flags))  # the Python path is checked too
    # And the compiler step checks again, whatever a caller hands it.
    with pytest.raises(ConfigurationError, match="-wrapper"):
        compiled_functions(None, tuple(flags))
    assert not marker.exists()
    for flag in ("-o/tmp/x", "@/etc/passwd", "-fplugin=evil.so", "-B/tmp", "-O1 -wrapper"):
        with pytest.raises(ConfigurationError, match="not an allowed compiler flag"):
            SolverConfig(jit_flags=(flag,))
    assert SolverConfig(jit_flags=JIT_FLAGS).jit_flags == JIT_FLAGS


def _tiny_ipopt(options: dict) -> None:
    x = ca.SX.sym("x")
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, **options}
    ca.nlpsol("tiny", "ipopt", {"x": x, "f": (x - 1) ** 2}, opts)(x0=0)


def test_the_output_file_payload_would_empty_a_file(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    _tiny_ipopt({"ipopt.output_file": str(victim)})
    assert "precious" not in victim.read_text()


@pytest.mark.parametrize(
    "options",
    [
        '"ipopt.output_file" = "{victim}"',
        'ipopt.output_file = "{victim}"',  # a dotted key: the same option
        '"ipopt.option_file_name" = "{victim}"',
        '"ipopt.hsllib" = "{victim}"',
        '"ipopt.linear_solver" = "{victim}"',
        '"ipopt.linear_solver" = "ma57"',
        'qpsol = "{victim}"',
    ],
)
def test_options_that_name_files_or_libraries_are_refused(tmp_path, options):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    text = GOOD.replace("max_iter = 15", "max_iter = 15\n[solver.options]\n" + options)
    path = write(tmp_path, text.format(victim=victim))
    for load in (load_spec, make_controller):
        with pytest.raises(ConfigurationError) as info:
            load(path)
        message = str(info.value)
        assert "\n" not in message and str(path) in message
        assert "is not an allowed option" in message or "must be one of ['mumps']" in message
    assert victim.read_text() == "precious\n"


def test_the_allowed_options_and_flags_are_documented():
    docs = (VARIANT_DIR.parents[1] / "docs" / "mpc.md").read_text()
    section = docs[docs.index("### Limits and allowed options") :]
    names = {key for options in SOLVER_OPTIONS.values() for key in options} | set(JIT_FLAGS)
    assert [n for n in sorted(names) if f"`{n}`" not in section] == []


def _sample(rule) -> object:
    """A value inside a rule's range (the low end: quiet printing, few iterations)."""
    if rule.choices:
        return rule.choices[0]
    if rule.kind is bool:
        return False
    if rule.kind is int:
        return int(rule.low)
    return (rule.low + min(rule.high, rule.low + 1.0)) / 2


@pytest.mark.parametrize("plugin", ["ipopt", "fatrop", "sqpmethod"])
def test_every_allowed_option_is_one_the_solver_knows(plugin, capfd):
    """The allow-list holds no name the plugin would refuse at build or solve time: each
    option, at a value inside its range, goes to a real solve of a tiny problem."""
    opts = {key: _sample(rule) for key, rule in SOLVER_OPTIONS[plugin].items()}
    cfg = SolverConfig(name=plugin, options=tuple(opts.items()))
    assert dict(cfg.options) == opts
    if plugin == "sqpmethod":
        opts["qpsol"] = "qrqp"  # as mpc.solver sets it; quiet, no plugin banner
    if plugin == "fatrop":
        opts["structure_detection"] = "none"
    x = ca.SX.sym("x", 2)
    solver = ca.nlpsol("tiny", plugin, {"x": x, "f": ca.sumsqr(x - 1)}, opts)
    solver(x0=[0, 0])
    capfd.readouterr()
    assert SOLVER_OPTIONS["rti"] == SOLVER_OPTIONS["ipopt"]  # rti's first solve and fallback


@pytest.mark.parametrize(
    ("name", "key", "value", "message"),
    [
        ("ipopt", "ipopt.max_iter", 1.5, "must be an integer"),
        ("ipopt", "ipopt.max_iter", 10**7, "at most 1000000"),
        ("ipopt", "ipopt.print_level", 13, "at most 12"),
        ("ipopt", "ipopt.tol", -1.0, "must be > 0"),
        ("ipopt", "ipopt.tol", float("nan"), "finite"),
        ("ipopt", "ipopt.tol", 1e308, "at most 1000000.0"),
        ("ipopt", "ipopt.mu_strategy", "fast", "must be one of"),
        ("ipopt", "ipopt.mu_linear_decrease_factor", 1.0, "must be < 1.0"),
        ("ipopt", "ipopt.warm_start_init_point", True, "must be one of \\['yes', 'no'\\]"),
        ("ipopt", "print_time", "no", "true or false"),
        ("ipopt", "tol_du", 1e-6, "not an allowed option for solver 'ipopt'"),
        ("sqpmethod", "ipopt.tol", 1e-6, "not an allowed option for solver 'sqpmethod'"),
        ("fatrop", "fatrop.acceptable_tol", 1e-3, "not an allowed option"),  # fatrop has none
    ],
)
def test_solver_options_are_typed_and_bounded(name, key, value, message):
    with pytest.raises(ConfigurationError, match=message) as info:
        SolverConfig(name=name, options={key: value})
    assert "\n" not in str(info.value)


def test_solver_options_as_nested_tables_and_their_round_trip(tmp_path):
    text = GOOD.replace(
        "max_iter = 15",
        'max_iter = 15\n[solver.options]\nipopt.mu_strategy = "monotone"\n'
        '"ipopt.max_cpu_time" = 2.5',
    )
    spec = load_spec(write(tmp_path, text))
    expected = {"ipopt.mu_strategy": "monotone", "ipopt.max_cpu_time": 2.5}
    assert dict(spec.mpc.solver.options) == expected
    again = load_spec(write(tmp_path, spec_to_toml(spec), "again.toml"))
    assert dict(again.mpc.solver.options) == expected
    table = GOOD.replace("max_iter = 15", "max_iter = 15\n[solver.options.ipopt]\nprint_level = 0")
    assert load_spec(write(tmp_path, table)).mpc.solver.options == (("ipopt.print_level", 0),)
    with pytest.raises(ConfigurationError, match="given twice"):
        SolverConfig(options=(("ipopt.tol", 1e-6), ("ipopt.tol", 1e-7)))


# ------------------------------------------------------------------------- size limits

LIMITS = [
    # (key in the message, build with a value, the limit (accepted), just beyond it)
    ("mpc.horizon", lambda v: MpcConfig(horizon=v), C.MAX_HORIZON, C.MAX_HORIZON + 1),
    ("mpc.substeps", lambda v: MpcConfig(substeps=v), C.MAX_SUBSTEPS, C.MAX_SUBSTEPS + 1),
    ("mpc.dt", lambda v: MpcConfig(dt=v, horizon=1), C.MAX_DT, C.MAX_DT * 1.01),
    ("mpc.dt", lambda v: MpcConfig(dt=v, control_period=v), C.MIN_DT, C.MIN_DT / 2),
    ("mpc.control_period", lambda v: MpcConfig(control_period=v), C.MIN_DT, C.MIN_DT / 2),
    ("mpc.horizon * mpc.dt", lambda v: MpcConfig(horizon=120, dt=v), 0.5, 0.51),
    ("mpc.reward_field", lambda v: MpcConfig(reward_field=(v, 4)), C.MAX_FIELD_SIDE, 81),
    ("mpc.value_field", lambda v: MpcConfig(value_field=(4, v)), C.MAX_FIELD_SIDE, 81),
    ("mpc.value_horizon", lambda v: MpcConfig(value_horizon=v), C.MAX_VALUE_HORIZON, 1001),
    (
        "mpc.map_every",
        lambda v: MpcConfig(
            map_every=v, solver=SolverConfig(name="rti"), constraints=ConstraintConfig("hard")
        ),
        C.MAX_MAP_EVERY,
        C.MAX_MAP_EVERY + 1,
    ),
    (
        "mpc.max_consecutive_failures",
        lambda v: MpcConfig(max_consecutive_failures=v),
        C.MAX_CONSECUTIVE_FAILURES,
        C.MAX_CONSECUTIVE_FAILURES + 1,
    ),
    ("mpc.spread_floor", lambda v: MpcConfig(spread_floor=v), C.MIN_MAGNITUDE, 1e-300),
    ("mpc.braking_gain", lambda v: MpcConfig(braking_gain=(v, 1, 1)), C.MAX_MAGNITUDE, 1e308),
    ("solver.max_iter", lambda v: SolverConfig(max_iter=v), C.MAX_SOLVER_ITER, 10**7),
    ("solver.warm_max_iter", lambda v: SolverConfig(warm_max_iter=v), C.MAX_SOLVER_ITER, 10**7),
    ("solver.tol", lambda v: SolverConfig(tol=v), C.MAX_MAGNITUDE, 1e308),
    ("solver.jit_flags", lambda v: SolverConfig(jit_flags=("-O1",) * v), C.MAX_JIT_FLAGS, 9),
    ("constraints.n_boxes", lambda v: ConstraintConfig(n_boxes=v), C.MAX_BOXES, 100_000),
    ("constraints.n_discs", lambda v: ConstraintConfig(n_discs=v), C.MAX_DISCS, 17),
    ("constraints.slack_l2", lambda v: ConstraintConfig(slack_l2=v), C.MAX_SLACK_PENALTY, 1e10),
    ("constraints.margin", lambda v: ConstraintConfig(margin=v), C.MAX_MAGNITUDE, 1e308),
    (
        "constraints.speed_limits",
        lambda v: ConstraintConfig(speed_limits=(v, 0.2, 0.2, 0.15)),
        C.MAX_MAGNITUDE,
        1e308,
    ),
    ("observer.substeps", lambda v: ObserverConfig(substeps=v), C.MAX_SUBSTEPS, 10**6),
    ("observer.position_std", lambda v: ObserverConfig(position_std=v), C.MIN_MAGNITUDE, 1e-300),
    (
        "observer.bias_time_constant",
        lambda v: ObserverConfig(bias_time_constant=v),
        C.MAX_MAGNITUDE,
        1e308,
    ),
    (
        "observer.initial_bias_std",
        lambda v: ObserverConfig(initial_bias_std=(v, 1.0, 1.0)),
        C.MAX_MAGNITUDE,
        1e308,
    ),
    ("weight", lambda v: TermSpec("effort", v), C.MAX_MAGNITUDE, 1e308),
    (
        "goal_pose.delta",
        lambda v: TermSpec("goal_pose", 1, (("delta", v),)),
        C.MAX_MAGNITUDE,
        1e308,
    ),
    (
        "goal_pose.delta",
        lambda v: TermSpec("goal_pose", 1, (("delta", v),)),
        C.MIN_MAGNITUDE,
        1e-300,
    ),
    (
        "velocity.scale",
        lambda v: TermSpec("velocity", 1, (("scale", (v, 0.1, 0.1)),)),
        C.MAX_MAGNITUDE,
        1e308,
    ),
    (
        "cost_to_go.resolution",
        lambda v: TermSpec("cost_to_go", 1, (("resolution", v),)),
        C.MIN_ROUTE_RESOLUTION,
        1e-6,
    ),
    (
        "cost terms",
        lambda v: ControllerSpec(
            "x", tuple(TermSpec("effort", 1, label=f"e{i}") for i in range(v))
        ),
        C.MAX_TERMS,
        C.MAX_TERMS + 1,
    ),
    (
        "description",
        lambda v: ControllerSpec("x", (TermSpec("effort", 1),), description="d" * v),
        C.MAX_DESCRIPTION_CHARS,
        C.MAX_DESCRIPTION_CHARS + 1,
    ),
    (
        "name",
        lambda v: ControllerSpec("n" * v, (TermSpec("effort", 1),)),
        C.MAX_NAME_CHARS,
        C.MAX_NAME_CHARS + 1,
    ),
]


@pytest.mark.parametrize(("key", "build", "limit", "beyond"), LIMITS)
def test_every_size_and_magnitude_has_a_limit(key, build, limit, beyond):
    build(limit)  # the limit itself is allowed
    with pytest.raises(ConfigurationError) as info:
        build(beyond)
    message = str(info.value)
    assert "\n" not in message and key in message
    assert str(limit) in message or (key == "mpc.horizon * mpc.dt" and "60.0 s" in message)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("horizon = 12", "horizon = 100000"), "mpc.horizon must be at most 200"),
        (("horizon = 12", "horizon = 12\nsubsteps = 1e6"), "mpc.substeps must be an integer in"),
        (('collision = "hard"', 'collision = "hard"\nn_boxes = 100000'), "at most 32"),
        (("dt = 0.25", "dt = 100000000000000000000000000000"), "mpc.dt must be at most 5.0"),
        (("dt = 0.25", "dt = 1" + "0" * 400), "mpc.dt must be finite"),  # beyond a double
        (("weight = 2.5", "weight = 1e308"), "weight must be at most"),
        (("heading_weight = 1.0", "heading_weight = -1e308"), "goal_pose.heading_weight"),
        (("active_within = 2.0", "active_within = 1" + "0" * 400), "goal_pose.active_within"),
    ],
)
def test_huge_values_in_a_file_are_refused_in_one_line(tmp_path, change, message):
    old, new = change
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigurationError, match=message) as info:
        load_spec(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("c.toml", "a = " + "[" * 3000 + "]" * 3000 + "\n"),
        ("c.toml", "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n"),
        ("c.toml", "[" + ".".join(["t"] * 3000) + "]\n"),
        ("c.yaml", "a: " + "[" * 3000 + "]" * 3000 + "\n"),
    ],
)
def test_deep_nesting_is_one_line(tmp_path, name, text):
    path = write(tmp_path, text, name)
    with pytest.raises(ConfigurationError, match="nested deeper than") as info:
        load_spec(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.skipif(importlib.util.find_spec("yaml") is None, reason="PyYAML not installed")
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: &x [1, 2]\nb: [*x, *x]\n", "aliases"),  # the start of an exponential alias bomb
        ("a: 2001-13-45\n", "not valid YAML"),
        ("a: [\n", "not valid YAML"),
        ("a: !!python/object/apply:os.system [ls]\n", "not valid YAML"),
    ],
)
def test_yaml_that_could_hurt_is_one_line(tmp_path, text, message):
    path = write(tmp_path, text, "c.yaml")
    with pytest.raises(ConfigurationError, match=message) as info:
        load_spec(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_a_file_too_large_is_refused_before_it_is_read(tmp_path):
    path = write(tmp_path, GOOD + "#" * MAX_FILE_BYTES)
    with pytest.raises(ConfigurationError, match="too large"):
        load_spec(path)


def test_text_fields_are_one_line_and_round_trip(tmp_path):
    spec = ControllerSpec(
        "quoted", (TermSpec("effort", 1),), description='a "quoted" \\ back\\slash, ünïcode'
    )
    again = load_spec(write(tmp_path, spec_to_toml(spec), "quoted.toml"))
    assert again.description == spec.description
    for bad in ("two\nlines", "tab\there", "nul\x00", ""):
        with pytest.raises(ConfigurationError, match="name"):
            ControllerSpec(bad, (TermSpec("effort", 1),))
    with pytest.raises(ConfigurationError, match="label"):
        TermSpec("effort", 1, label="has.dot")


# -------------------------------------------------------------------------- overrides


def test_overrides_set_weights_options_and_tables():
    spec = VARIANTS["mpc-learned"]
    out = apply_overrides(
        spec,
        [
            "terms.heading_alignment.weight=0",
            "terms.goal_pose.active_within = 2.0",
            "mpc.horizon=12",
            "constraints.speed_limits=[0.3, 0.1, 0.1, 0.1]",
            'solver.options.ipopt.mu_strategy="monotone"',
            'reward_model="handcrafted"',
        ],
    )
    assert out.weights()["heading_alignment"] == 0.0
    assert dict(out.terms[6].options)["active_within"] == 2.0
    assert out.mpc.horizon == 12 and out.mpc.constraints.speed_limits == (0.3, 0.1, 0.1, 0.1)
    assert dict(out.mpc.solver.options) == {"ipopt.mu_strategy": "monotone"}
    assert out.reward_model == "handcrafted"
    # Everything else is the variant's, and the variant itself is unchanged.
    assert out.weights() == {**spec.weights(), "heading_alignment": 0.0}
    assert spec.mpc.horizon == 20 and spec.weights()["heading_alignment"] == 0.5
    assert apply_overrides(spec, []) == spec
    # Only the end result must be valid: rti needs hard collision rows.
    rt = apply_overrides(spec, ['solver.name="rti"', 'constraints.collision="hard"'])
    assert rt.mpc.solver.name == "rti"


@pytest.mark.parametrize(
    ("assignments", "message"),
    [
        (["mpc.horizon"], "override 'mpc.horizon': expected dotted.key=VALUE"),
        (["mpc..horizon=3"], "is not a dotted key"),
        (["solver.name=rti"], "'rti' is not a TOML value"),
        (["mpc.horizon=5\nmpc.dt=1"], "one line"),
        (["mpc.horizon=5 x = 3"], "is not a TOML value"),
        (["mpc.horizont=5"], r"\[mpc\] has no key 'horizont'"),
        (["mpc.solver=5"], r"\[mpc\] has no key 'solver'"),
        (["solver.options={}"], "solver.options is a table"),
        (["terms.nothing.weight=1"], "no term 'nothing'; the terms are"),
        (['terms.effort.name="smoothness"'], "cannot be overridden"),
        (["terms.weight=1"], "unknown key 'terms.weight'"),
        (["horizon=5"], "unknown key 'horizon'"),
        (["mpc.horizon=100000"], "with override 'mpc.horizon=100000': mpc.horizon must be at"),
        (["terms.goal_pose.weight=-1"], "with override 'terms.goal_pose.weight=-1'"),
        (["terms.goal_pose.delt=1"], "has no option"),
        (['solver.options.ipopt.output_file="/tmp/x"'], "is not an allowed option"),
        (['solver.jit_flags=["-wrapper"]'], "not an allowed compiler flag"),
        # The culprit is the assignment after which the spec stayed invalid.
        (
            ['solver.name="fatrop"', "mpc.horizon=5"],
            "with override 'solver.name=\"fatrop\"': solver",
        ),
    ],
)
def test_bad_overrides_are_one_line_naming_the_assignment(assignments, message):
    with pytest.raises(ConfigurationError, match=message) as info:
        apply_overrides(VARIANTS["mpc-learned-ipopt"], assignments)
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- warnings


def _spec(*terms: TermSpec, reward_model: str = "default") -> ControllerSpec:
    return ControllerSpec("hand-made", terms, reward_model=reward_model)


def test_spec_warnings():
    gated_goal = TermSpec("goal_pose", 1.0, (("active_within", 1.5),))
    assert all(spec_warnings(spec) == [] for spec in VARIANTS.values())
    assert spec_warnings(_spec(TermSpec("goal_pose", 1.0), TermSpec("effort", 0.1))) == []
    assert spec_warnings(_spec(TermSpec("cost_to_go", 1.0), gated_goal)) == []
    # Every weight zero.
    (only,) = spec_warnings(_spec(TermSpec("goal_pose", 0.0), TermSpec("effort", 0.0)))
    assert "every cost term has weight 0" in only
    # Weight on terms that only damp, repel or turn.
    damp = (TermSpec("effort", 1.0), TermSpec("heading_alignment", 1.0), TermSpec("clearance", 1))
    (only,) = spec_warnings(_spec(*damp, TermSpec("goal_pose", 0.0)))
    assert "no term pulls toward the target" in only
    # The only pull is gated near the target.
    (only,) = spec_warnings(_spec(gated_goal, TermSpec("effort", 0.1)))
    assert "nothing pulls from farther than 1.5 m" in only
    # The only pull comes from an untrained network.
    maps = (TermSpec("learned_reward", 1.0), TermSpec("soft_value", 2.0))
    assert spec_warnings(_spec(*maps)) == []
    (only,) = spec_warnings(_spec(*maps, reward_model="random"))
    assert '"random"' in only
    assert spec_warnings(_spec(*maps, TermSpec("goal_pose", 1.0), reward_model="random")) == []


def test_the_dataclass_path_is_checked_like_a_file():
    spec = VARIANTS["mpc-learned"]
    solver = spec.mpc.solver
    with pytest.raises(ConfigurationError, match="ipopt.output_file"):
        dataclasses.replace(solver, options=(("ipopt.output_file", "/tmp/x"),))
    with pytest.raises(ConfigurationError, match="mpc.horizon"):
        dataclasses.replace(spec.mpc, horizon=100_000)
