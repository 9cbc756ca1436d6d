"""Every number on the ``asvdock`` command line: refused in one line with status 2, or accepted
within its documented limit (asv.cli's ``MAX_*``, benchmarks.cli.MAX_SCENARIOS, irl.cli's).

In-process and parse-only (``build_parser().parse_args``), so a thousand inputs take a few
seconds. Two properties per option: for numbers, accepted exactly when the documented limit
(written out here, independently of the parser) says so; for any text at all, never a
traceback, never more than one line, never a value outside the limit. Accepted values are then
handed to the config objects that use them (``PlantConfig``, ``GenerationConfig``,
``EnvConfig``, the plant's step count), which must take them without an error.
"""

from __future__ import annotations

import contextlib
import io
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv.cli import (
    MAX_COUNT,
    MAX_DEMONSTRATIONS,
    MAX_EPISODE_TIME_S,
    MAX_SEED,
    MIN_EPISODE_TIME_S,
    available_cpus,
    build_parser,
)
from benchmarks.cli import MAX_SCENARIOS
from irl.cli import MAX_ROLLOUTS, MAX_STATE_HEADING_RAD, MAX_STATE_POSITION_M, MAX_STATE_SPEED

PARSER = build_parser()
FUZZ = settings(
    derandomize=True,
    deadline=None,
    max_examples=30,
    suppress_health_check=[HealthCheck.too_slow],
)


def parse(argv: list[str]):
    """(namespace or None, status, stderr lines) of parsing ``argv``."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return PARSER.parse_args(argv), 0, err.getvalue().splitlines()
        except SystemExit as exc:
            return None, exc.code, err.getvalue().splitlines()


def check_time(value: float) -> None:
    """What an accepted --max-time must survive: the plant config and its step count."""
    from asv.envs import EnvConfig
    from asv.sim import PlantConfig

    cfg = PlantConfig(max_time=value)
    assert 1 <= math.ceil(cfg.max_time / cfg.dt - 1e-9) <= 36_000
    EnvConfig(max_time=value)


def check_demonstrations(value: int) -> None:
    from asv.dataset import GenerationConfig

    GenerationConfig(n_train=value, n_test=value)


# (base argv, option, kind, low, high, check of an accepted value or None). Kinds "int",
# "float" and "time" (a float in s) are refused outside [low, high]; "cpus" accepts any
# integer >= 1 and lowers it to the CPUs.
OPTIONS = [
    ("generate --out ds", "--n-train", "int", 0, MAX_DEMONSTRATIONS, check_demonstrations),
    ("generate --out ds", "--n-test", "int", 0, MAX_DEMONSTRATIONS, check_demonstrations),
    ("generate --out ds", "--seed", "int", 0, MAX_SEED, None),
    ("generate --out ds", "--workers", "cpus", 1, None, None),
    ("generate --out ds", "--dart-noise", "float", 0.0, 1.0, None),
    ("generate --out ds", "--max-time", "time", MIN_EPISODE_TIME_S, MAX_EPISODE_TIME_S, check_time),
    ("plot --out p.png", "--seed", "int", 0, MAX_SEED, None),
    ("train --data d --out m.pt", "--epochs", "int", 1, MAX_COUNT, None),
    ("train --data d --out m.pt", "--demos", "int", 1, MAX_COUNT, None),
    ("train --data d --out m.pt", "--threads", "cpus", 1, None, None),
    ("train --data d --out m.pt", "--seed", "int", 0, MAX_SEED, None),
    ("train --data d --out m.pt", "--rotate-velocity-p", "float", 0.0, 1.0, None),
    ("train --data d --out m.pt", "--drop-kinematics-p", "float", 0.0, 1.0, None),
    ("train --data d --out m.pt", "--drop-env-p", "float", 0.0, 1.0, None),
    ("evaluate --data d", "--rollouts", "int", 1, MAX_ROLLOUTS, None),
    ("evaluate --data d", "--threads", "cpus", 1, None, None),
    ("evaluate --data d", "--seed", "int", 0, MAX_SEED, None),
    ("reward-figure --out f.png", "--seed", "int", 0, MAX_SEED, None),
    ("dock --controller expert", "--seed", "int", 0, MAX_SEED, None),
    ("dock --controller expert", "--index", "int", 0, MAX_SEED, None),
    ("dock --controller expert --seed 1", "--dataset-seed", "int", 0, MAX_SEED, None),
    (
        "dock --controller expert --seed 1",
        "--max-time",
        "time",
        MIN_EPISODE_TIME_S,
        MAX_EPISODE_TIME_S,
        None,
    ),
    ("dock --controller expert --seed 1", "--threads", "cpus", 1, None, None),
    ("bench", "--scenarios", "int", 1, MAX_SCENARIOS, None),
    ("bench", "--workers", "cpus", 1, None, None),
    ("bench", "--max-time", "time", MIN_EPISODE_TIME_S, MAX_EPISODE_TIME_S, check_time),
]
IDS = [f"{base.split()[0]} {option}" for base, option, *_ in OPTIONS]


def _dest(option: str) -> str:
    return option.lstrip("-").replace("-", "_")


def _refused(status, lines, option: str) -> bool:
    return (
        status == 2
        and len(lines) == 1
        and lines[0].startswith("asvdock: error: ")
        and option in lines[0]
    )


def _within(kind: str, low, high, value) -> bool:
    """The documented limit, as the README states it."""
    if kind == "cpus":
        return 1 <= value <= available_cpus()
    if kind in ("float", "time"):
        return math.isfinite(value) and low <= value <= high
    return low <= value <= high


def _accepted_ok(args, lines, spec, value=None) -> None:
    """An accepted value: within its limit, with no output or (a clamp) one note."""
    _, option, kind, low, high, check = spec
    got = getattr(args, _dest(option))
    assert _within(kind, low, high, got), (option, got)
    clamped = kind == "cpus" and (value is None or value > available_cpus()) and bool(lines)
    if clamped:  # (value None: the text's number is not known here)
        assert got == available_cpus() and len(lines) == 1, lines
        assert lines[0].startswith(f"asvdock: note: {option} "), lines
    else:
        assert lines == [], lines
    if check is not None:
        check(got)


NUMBERS = st.one_of(
    st.integers(min_value=-(10**12), max_value=10**12),
    st.integers(),  # any size (Python refuses more than 4300 digits: a refusal)
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-5.0, max_value=5000.0),
)


@pytest.mark.parametrize("spec", OPTIONS, ids=IDS)
@FUZZ
@given(value=NUMBERS)
def test_a_number_is_accepted_exactly_within_its_limit(spec, value):
    base, option, kind, low, high, _ = spec
    text = repr(value) if isinstance(value, float) else str(value)
    args, status, lines = parse([*base.split(), f"{option}={text}"])
    if kind in ("int", "cpus"):
        # Integers as int() reads them; a float's text ("3.0", "1e8") is not an integer.
        expect = isinstance(value, int) and (value >= 1 if kind == "cpus" else low <= value <= high)
    else:
        expect = math.isfinite(value) and _within(kind, low, high, float(value))
    if expect:
        assert status == 0, (text, lines)
        _accepted_ok(args, lines, spec, value)
        if kind in ("int", "float", "time"):
            assert getattr(args, _dest(option)) == value
    else:
        assert _refused(status, lines, option), (text, status, lines)


TEXT = st.one_of(
    st.text(max_size=30),
    st.sampled_from(
        ["1e8", "1e308", "-0", "0x10", " 7 ", "1_000", "", "nan", "-inf", "+3", "٣", "1e-320"]
    ),
    st.from_regex(r"-?[0-9]{1,25}(\.[0-9]{0,5})?(e[+-]?[0-9]{1,4})?", fullmatch=True),
)


@pytest.mark.parametrize("spec", OPTIONS, ids=IDS)
@FUZZ
@given(text=TEXT)
def test_any_text_is_refused_in_one_line_or_accepted_within_the_limit(spec, text):
    base, option, *_ = spec
    args, status, lines = parse([*base.split(), f"{option}={text}"])
    if status == 0:
        _accepted_ok(args, lines, spec)
    else:
        assert _refused(status, lines, option), (text, status, lines)


LIMITS = (MAX_STATE_POSITION_M,) * 2 + (MAX_STATE_HEADING_RAD,) + (MAX_STATE_SPEED,) * 3
COMPONENT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-20_000.0, max_value=20_000.0),
    st.floats(min_value=-12.0, max_value=12.0),
)


@settings(derandomize=True, deadline=None, max_examples=150)
@given(values=st.one_of(st.lists(COMPONENT, min_size=1, max_size=7)))
def test_a_state_is_accepted_exactly_when_every_component_is_within_its_limit(values):
    text = ",".join(repr(v) for v in values)
    args, status, lines = parse(["reward-figure", "--out", "f.png", f"--state={text}"])
    expect = len(values) in (3, 6) and all(
        math.isfinite(v) and abs(v) <= limit for v, limit in zip(values, LIMITS, strict=False)
    )
    if expect:
        assert status == 0 and lines == [] and args.state == text
    else:
        assert _refused(status, lines, "--state"), (text, status, lines)
