"""Fuzz of the controller variant loader: a variant file is untrusted input.

Every generated input (a shipped variant's data with values replaced, keys added or removed;
a shipped variant's TOML text mutated line by line; arbitrary text; ``--set`` assignments) is
either refused with one ConfigurationError line, or accepted, and then the spec round-trips:
``spec_to_toml`` writes it, :func:`mpc.config.load_spec` reads it back, and the data is the
same. Any other exception fails the test.

Accepted means the spec validates (the dataclasses' limits and allow-lists); building the
solver from each accepted spec would take seconds per example, so it is not done here.

The default runs ``ASV_FUZZ_EXAMPLES`` (200) examples for each of the four tests, a few
seconds; a longer run: ``ASV_FUZZ_EXAMPLES=20000 .venv/bin/python -m pytest
tests/test_fuzz_variants.py -q`` (docs/mpc.md, "Limits and allowed options").
"""

from __future__ import annotations

import copy
import os
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv.errors import ConfigurationError
from mpc.config import (
    SOLVER_OPTIONS,
    ControllerSpec,
    apply_overrides,
    load_spec,
    spec_from_dict,
    spec_to_dict,
    spec_to_toml,
)
from mpc.controller import VARIANTS
from mpc.costs import TERMS

EXAMPLES = int(os.environ.get("ASV_FUZZ_EXAMPLES", "200"))
FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=True,  # a fixed seed: the same inputs on every run
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

VARIANT_DIR = Path(__file__).resolve().parents[1] / "mpc" / "variants"
BASES = {name: spec_to_dict(spec) for name, spec in VARIANTS.items()}
TEXTS = [path.read_text() for path in sorted(VARIANT_DIR.glob("*.toml"))]


def _keys(value: Any) -> set[str]:
    out: set[str] = set()
    if isinstance(value, dict):
        for key, item in value.items():
            out |= {key} | _keys(item)
    elif isinstance(value, list):
        for item in value:
            out |= _keys(item)
    return out


#: Keys the loader knows, so that added keys often land on something it reads.
KNOWN_KEYS = sorted(
    set().union(*(_keys(b) for b in BASES.values()))
    | {key for options in SOLVER_OPTIONS.values() for key in options}
    | {f for cls in TERMS.values() for f in cls.__dataclass_fields__}
    | {"ipopt.output_file", "ipopt.option_file_name", "ipopt.hsllib", "options", "label"}
)

SCALARS = st.one_of(
    # Plausible values first (a spec with them may be accepted, and must then round-trip),
    st.integers(min_value=0, max_value=30),
    st.floats(min_value=0.0, max_value=10.0),
    st.floats(min_value=0.0, max_value=10.0),
    # then what a hostile or careless file holds.
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 3, 20, 2**63, 10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 1e-300, float("nan"), float("inf"), -0.0, 0.5]),
    st.text(max_size=12),
    st.sampled_from(
        ["", "mumps", "soft", "hard", "rti", "ipopt", "yes", "-O3", "-wrapper", "a\nb", "x" * 300]
    ),
    st.booleans(),
    st.none(),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.sampled_from(KNOWN_KEYS) | st.text(max_size=6), inner, max_size=3),
    ),
    max_leaves=8,
)


def _containers(value: Any, path: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every dict and list inside ``value``, with its path."""
    out = []
    if isinstance(value, dict | list):
        out.append((path, value))
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            out += _containers(item, (*path, key))
    return out


@st.composite
def mutated_variants(draw) -> dict[str, Any]:
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    for _ in range(draw(st.integers(1, 4))):
        _, container = draw(st.sampled_from(_containers(data)))
        op = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if isinstance(container, list):
            if op == "delete" and container:
                container.pop(draw(st.integers(0, len(container) - 1)))
            elif op == "add" or not container:
                container.append(draw(VALUES))
            else:
                container[draw(st.integers(0, len(container) - 1))] = draw(VALUES)
        elif op == "delete" and container:
            del container[draw(st.sampled_from(sorted(container)))]
        elif op == "add" or not container:
            container[draw(st.sampled_from(KNOWN_KEYS) | st.text(max_size=6))] = draw(VALUES)
        else:
            container[draw(st.sampled_from(sorted(container)))] = draw(VALUES)
    return data


TOKENS = st.sampled_from(
    [
        "0", "0.3", "2.5", "12", "-1", "7", "100000", '"hard"', '[0.3, 0.2, 0.2, 0.1]',
        "false", "1e6", "1e308", "-1e308", "inf", "nan", "5e-324",
        "99999999999999999999999", "true", '"x"', '"mumps"', '""', "[]", "[1, [2]]",
        "[1, 2, 3, 4]", "{ a = 1 }", "1979-05-27", '"-O0"', '["-O0", "-wrapper", "/bin/sh,-c,id"]',
        '{ "ipopt.output_file" = "/tmp/x" }', '{ ipopt = { print_level = 5 } }',
    ]
)  # fmt: skip
LINES = st.sampled_from(
    [
        "[solver.options]",
        '"ipopt.output_file" = "victim.txt"',
        'ipopt.mu_strategy = "monotone"',
        "[[terms]]",
        'name = "goal_pose"',
        "weight = 1e308",
        "[mpc]",
        "horizon = 100000",
        "a = " + "[" * 3000 + "]" * 3000,
        "b = " + "{c=" * 50 + "1" + "}" * 50,
    ]
)


@st.composite
def mutated_texts(draw) -> str:
    lines = draw(st.sampled_from(TEXTS)).splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "value", "delete", "duplicate", "insert", "text"]))
        if op == "value" and "=" in lines[i]:
            lines[i] = lines[i].split("=", 1)[0] + "= " + draw(TOKENS)
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "insert":
            lines.insert(i, draw(LINES))
        else:
            lines.insert(i, draw(st.text(max_size=20)))
        lines = lines or [""]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


def _refused(call) -> ControllerSpec | None:
    """``call()``'s spec, or None after a one-line ConfigurationError (anything else raises)."""
    try:
        return call()
    except ConfigurationError as exc:
        assert "\n" not in str(exc), repr(str(exc))
        return None


def _round_trips(spec: ControllerSpec, workdir: Path) -> None:
    path = workdir / "again.toml"
    path.write_text(spec_to_toml(spec), encoding="utf-8")
    assert spec_to_dict(load_spec(path)) == spec_to_dict(spec)


@FUZZ
@given(data=mutated_variants())
def test_mutated_variant_data_is_refused_in_one_line_or_round_trips(data, workdir):
    spec = _refused(lambda: spec_from_dict(data, "fuzz.toml"))
    if spec is not None:
        _round_trips(spec, workdir)


@FUZZ
@given(text=mutated_texts())
def test_mutated_variant_text_is_refused_in_one_line_or_round_trips(text, workdir):
    path = workdir / "fuzz.toml"
    path.write_text(text, encoding="utf-8")
    spec = _refused(lambda: load_spec(path))
    if spec is not None:
        _round_trips(spec, workdir)


@FUZZ
@given(text=st.text(max_size=200), suffix=st.sampled_from([".toml", ".yaml"]))
def test_arbitrary_text_is_refused_in_one_line_or_round_trips(text, suffix, workdir):
    path = workdir / f"fuzz{suffix}"
    path.write_text(text, encoding="utf-8")
    spec = _refused(lambda: load_spec(path))
    if spec is not None:
        _round_trips(spec, workdir)


ASSIGNMENTS = st.one_of(
    st.builds(
        lambda key, value: f"{key}={value}",
        st.sampled_from(
            [
                "mpc.horizon",
                "mpc.dt",
                "solver.name",
                "solver.max_iter",
                "solver.jit_flags",
                "solver.options.ipopt.tol",
                "solver.options.ipopt.output_file",
                "constraints.n_boxes",
                "constraints.collision",
                "observer.enabled",
                "name",
                "terms.goal_pose.weight",
                "terms.goal_pose.delta",
                "terms.effort.name",
                "terms.velocity.scale",
                "terms.nothing.weight",
                "mpc",
                "terms",
                "x.y.z",
            ]
        ),  # fmt: skip
        TOKENS | TOKENS | st.text(max_size=10),
    ),
    st.text(max_size=30),
)


@FUZZ
@given(
    name=st.sampled_from(sorted(VARIANTS)),
    assignments=st.lists(ASSIGNMENTS, min_size=1, max_size=3),
)
def test_overrides_are_refused_in_one_line_or_round_trip(name, assignments, workdir):
    spec = _refused(lambda: apply_overrides(VARIANTS[name], assignments))
    if spec is not None:
        _round_trips(spec, workdir)
