"""Fuzzing the harbour loader (:mod:`asv.harbour_file`): every input is refused or drawn.

Inputs: the shipped example (``examples/harbours/marina.toml``), the paper's harbour, a small
harbour and three varied-family harbours written as harbour files, each mutated one to four
times (a value replaced by nan, inf, 1e308, a huge or negative integer, a string, a list, a
table or a deep nesting; a number scaled; a key deleted or added); and TOML text: lines of
harbour keys and hostile literals, the example with characters changed, random text and bytes.

Each must be refused with one :class:`~asv.errors.ConfigurationError` line that starts with
the file (``--harbour PATH:``), or accepted and drawn (the loader's ``check=True``: scenario
seed 0), within :data:`MAX_SECONDS` and :data:`MAX_BYTES` more memory, without a warning
(an overflow in numpy or shapely is one). No other exception may escape.

The seed is fixed (``derandomize``). ``ASV_FUZZ_EXAMPLES`` sets the inputs of each of the two
tests (default 300 and 250); docs/harbours.md records a full run.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import os
import resource
import time
import tomllib
import warnings
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv.errors import ConfigurationError
from asv.families import CLUTTER_KINDS, draw_varied
from asv.harbour import HarbourConfig
from asv.harbour_file import harbour_from_data, load_harbour

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "harbours" / "marina.toml"
#: s and bytes one input may take (its time, and the growth of the process's peak memory).
MAX_SECONDS = 10.0
MAX_BYTES = 1 << 30
FULL = os.environ.get("ASV_FUZZ_EXAMPLES")
DICT_EXAMPLES = int(FULL) if FULL else 300
TEXT_EXAMPLES = int(FULL) if FULL else 250
SETTINGS = settings(
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# ---------------------------------------------------------------------------- base harbours
def _varied_harbour(seed: int) -> dict:
    """A varied-family scenario's harbour as the dict of a harbour file (clutter as polygons)."""
    sc = draw_varied(seed).scenario
    return {
        "name": f"varied-{seed}",
        "occupied": list(sc.occupied),
        "harbour": dataclasses.asdict(sc.config),
        "clutter": [
            {"kind": o.kind, "polygon": [list(c) for c in o.polygon.exterior.coords[:-1]]}
            for o in sc.obstacles
            if o.kind in CLUTTER_KINDS
        ],
    }


BASES = [
    tomllib.loads(EXAMPLE.read_text()),
    {},
    {
        "name": "small",
        "occupied": [0],
        "harbour": {"n_bays_per_side": 2, "end_margin": 4.0},
        "spawn": {"speed": [0.0, 0.2], "yaw_rate": 0.05},
        "clutter": [{"kind": "buoy", "circle": [8.0, 0.0, 0.3]}],
    },
    *(_varied_harbour(seed) for seed in range(3)),
]


# ----------------------------------------------------------------------------- mutations
def _deep(levels: int = 20) -> list:
    """A fresh list nested ``levels`` deep (deeper than asv.untrusted.MAX_DEPTH)."""
    value: list = []
    for _ in range(levels):
        value = [value]
    return value


SCALARS = st.one_of(
    st.sampled_from(
        [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0, -1, 0.0, 1e6, True, ""]
        + [2**63 - 1, -(2**63), 10**30, 10**400, "x" * 300, "paper", "a/b", "n" * 65]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20.0, 20.0),  # plausible values: many inputs are accepted and drawn
    st.integers(-3, 40),
    st.integers(-(2**70), 2**70),
    st.text(max_size=12),
    st.builds(_deep),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=10,
)
KEYS = st.sampled_from(
    ["name", "occupied", "harbour", "spawn", "clutter", "kind", "box", "polygon", "circle"]
    + ["hull", "x", "y", "speed", "yaw_rate", *(f.name for f in dataclasses.fields(HarbourConfig))]
) | st.text(max_size=8)
FACTORS = st.sampled_from([0.0, -1.0, 0.5, 0.8, 0.9, 0.95, 1.05, 1.1, 1.2, 2.0, 10.0, 1e300])


def _places(value, path=()):
    """Every (path) in ``value``: the root, each key of a table and each item of a list."""
    yield path
    if isinstance(value, dict | list):
        for key, item in value.items() if isinstance(value, dict) else enumerate(value):
            yield from _places(item, (*path, key))


def _get(value, path):
    for key in path:
        value = value[key]
    return value


def _mutate(data, draw) -> dict:
    """One mutation of ``data`` in place, chosen by ``draw`` (hypothesis' data.draw)."""
    places = list(_places(data))
    path = draw(st.sampled_from(places))
    # Scaling a number keeps most files legal, so that many are drawn, near their bounds.
    op = draw(st.sampled_from(["replace", "scale", "scale", "scale", "delete", "add"]))
    target = _get(data, path)
    if op == "add" and isinstance(target, dict):
        target[draw(KEYS)] = draw(VALUES)
    elif op == "add" and isinstance(target, list):
        target.append(draw(VALUES))
    elif path and op == "delete":
        del _get(data, path[:-1])[path[-1]]
    elif (
        path and op == "scale" and isinstance(target, int | float) and not isinstance(target, bool)
    ):
        with contextlib.suppress(OverflowError):  # 10**400 * 0.5: left as it is
            _get(data, path[:-1])[path[-1]] = target * draw(FACTORS)
    elif path:
        _get(data, path[:-1])[path[-1]] = draw(VALUES)
    return data


# ----------------------------------------------------------------------------- the check
@contextlib.contextmanager
def _memory_cap(extra: int):
    """Cap the address space at its present size plus ``extra`` bytes (Linux), then restore."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    try:
        with open("/proc/self/statm") as fh:
            size = int(fh.read().split()[0]) * resource.getpagesize()
    except OSError:  # not Linux: the peak-memory check below still runs
        yield
        return
    cap = size + extra if hard == resource.RLIM_INFINITY else min(size + extra, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _peak_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def refused_or_drawn(call, where: str, counts: Counter) -> None:
    """Run ``call`` (a loader with ``check=True``): one line starting with ``where``, or a
    harbour drawn; in time and memory; no warning; counted in ``counts``."""
    peak, start = _peak_bytes(), time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an overflow (RuntimeWarning) fails the input
            call()
        counts["drawn"] += 1
    except ConfigurationError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"{where}: "), message
        assert len(message) < 1000, message[:300]
        counts["refused"] += 1
    elapsed = time.perf_counter() - start
    assert elapsed < MAX_SECONDS, f"{elapsed:.1f} s"
    assert _peak_bytes() - peak < MAX_BYTES
    counts["slowest"] = max(counts["slowest"], elapsed)


# --------------------------------------------------------------------------------- tests
def test_mutated_harbours_are_refused_in_one_line_or_drawn():
    counts: Counter = Counter()

    @settings(SETTINGS, max_examples=DICT_EXAMPLES)
    @given(st.data())
    def run(data):
        base = data.draw(st.sampled_from(range(len(BASES))))
        harbour = copy.deepcopy(BASES[base])
        for _ in range(data.draw(st.integers(1, 4))):
            harbour = _mutate(harbour, data.draw)
        where = "--harbour fuzz.toml"
        refused_or_drawn(lambda: harbour_from_data(harbour, where), where, counts)

    with _memory_cap(MAX_BYTES):
        run()
    print(f"harbour dicts: {dict(counts)}")  # shown with pytest -s
    total = counts["drawn"] + counts["refused"]
    assert total >= DICT_EXAMPLES
    # Both outcomes are exercised: the mutations are not all refused at the first key.
    assert counts["drawn"] >= 0.05 * total and counts["refused"] >= 0.3 * total, counts


LITERALS = [
    "nan", "inf", "-inf", "1e308", "-1e308", "5e-324", "9223372036854775807", "9" * 40, "0",
    "-1", "3", "2.5", "8.0", '"buoy"', '"pontoon"', '"mole"', '"x"', "true", "[1, 2]",
    "[1.0, 2.0, 0.3]", "[-1.0, 1.0]", "[[0, 0], [1, 0], [0, 1]]", "[4.0, -1.0, 8.0, 0.5]",
    "[5.0, 0.0, 0.5, 2.0, 0.8]", "{a = 1}", "[" * 40 + "]" * 40, '"' + "a" * 300 + '"',
]  # fmt: skip
LINES = st.one_of(
    st.sampled_from(["[harbour]", "[spawn]", "[[clutter]]", "[harbour", "[[clutter]", "", "#"]),
    st.builds(
        "{} = {}".format,
        KEYS.filter(lambda k: k.isidentifier()),
        st.sampled_from(LITERALS) | st.floats(-30, 30).map(repr) | st.integers().map(str),
    ),
)
MARINA = EXAMPLE.read_text()
SPLICES = st.lists(
    st.tuples(st.integers(0, len(MARINA)), st.integers(0, 8), st.text(max_size=6)), max_size=4
)


def _spliced(splices) -> str:
    text = MARINA
    for at, cut, new in splices:
        text = text[:at] + new + text[at + cut :]
    return text


TEXTS = st.one_of(
    st.lists(LINES, max_size=30).map("\n".join),
    SPLICES.map(_spliced),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=200),
    st.binary(max_size=200),
)


def test_random_harbour_files_are_refused_in_one_line_or_drawn(tmp_path):
    counts: Counter = Counter()
    path = tmp_path / "fuzz.toml"

    @settings(SETTINGS, max_examples=TEXT_EXAMPLES)
    @given(TEXTS)
    def run(text):
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        refused_or_drawn(lambda: load_harbour(path), f"--harbour {path}", counts)

    with _memory_cap(MAX_BYTES):
        run()
    print(f"harbour files: {dict(counts)}")  # shown with pytest -s
    assert counts["drawn"] + counts["refused"] >= TEXT_EXAMPLES
    assert counts["drawn"] >= 0.05 * TEXT_EXAMPLES, counts  # the example, spliced harmlessly
