"""Fuzzing the conditions loader (:func:`asv.conditions.load_conditions`): refused or built.

Inputs: the robustness suite, the ``--disturbance`` presets and combined conditions written as
conditions files, each mutated one to four times (as in tests/test_fuzz_harbour.py, whose
mutations and checks this file shares); and TOML text: lines of condition keys and hostile
literals, a good file with characters changed, random text and bytes.

Each must be refused with one :class:`~asv.errors.ConfigurationError` line that starts with
the file, or accepted: every condition built into its plant config, and the plant of one of
them stepped for 1 s at full thrust to a finite state; within 10 s and 1 GiB more memory,
without a warning. No other exception may escape.

The seed is fixed (``derandomize``). ``ASV_FUZZ_EXAMPLES`` sets the inputs of each of the two
tests (default 800 and 600); docs/harbours.md records a full run.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import Counter

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

# The mutations, the per-input check and the settings are the harbour fuzzer's (pytest puts
# tests/ on the import path).
from test_fuzz_harbour import (
    FULL,
    MAX_BYTES,
    SETTINGS,
    SPLICES,
    _memory_cap,
    _mutate,
    refused_or_drawn,
)

from asv.conditions import PRESETS, ROBUSTNESS, Condition, conditions_from_data, load_conditions
from asv.harbour import make_scenario
from asv.sim import Plant

DICT_EXAMPLES = int(FULL) if FULL else 800
TEXT_EXAMPLES = int(FULL) if FULL else 600
SCENARIO = make_scenario(0)


def _table(condition: Condition) -> dict:
    """A condition as a ``[[condition]]`` table (None fields left out, tuples as arrays)."""
    table = {k: v for k, v in dataclasses.asdict(condition).items() if v is not None}
    table["gust_std"] = list(table["gust_std"])
    return table


COMBINED = """
[[condition]]
name = "current-0.10+lag-0.3"
current_speed = 0.10
thrust_time_constant = 0.3

[[condition]]
name = "east-gusty"
current_speed = 0.05
current_direction_deg = 0.0
gust_std = [0.3, 0.2, 0.1]
mass_scale = 1.3
position_noise = 0.02
"""
BASES = [
    {"condition": [_table(c) for c in ROBUSTNESS]},
    {"condition": [_table(c) for c in PRESETS.values()]},
    {"condition": [{"name": "a", "current_speed": 0.1}]},
]


def built(conditions: tuple[Condition, ...], which: int) -> None:
    """Every condition's plant config; the plant of condition ``which`` stepped for 1 s."""
    configs = [c.plant_config(seed=3, max_time=10.0) for c in conditions]
    plant = Plant(configs[which % len(configs)])
    plant.reset(SCENARIO)
    for _ in range(10):
        plant.step(np.array([2.0, 1.5, 1.5]))
    assert np.isfinite(plant.state).all(), plant.state


def test_mutated_conditions_are_refused_in_one_line_or_built():
    counts: Counter = Counter()

    @settings(SETTINGS, max_examples=DICT_EXAMPLES)
    @given(st.data())
    def run(data):
        conditions = copy.deepcopy(data.draw(st.sampled_from(BASES)))
        for _ in range(data.draw(st.integers(1, 4))):
            conditions = _mutate(conditions, data.draw)
        which = data.draw(st.integers(0, 20))
        where = "fuzz.toml"
        refused_or_drawn(
            lambda: built(conditions_from_data(conditions, where), which), where, counts
        )

    with _memory_cap(MAX_BYTES):
        run()
    print(f"conditions dicts: {dict(counts)}")  # shown with pytest -s
    total = counts["drawn"] + counts["refused"]
    assert total >= DICT_EXAMPLES
    assert counts["drawn"] >= 0.05 * total and counts["refused"] >= 0.3 * total, counts


KEYS = st.sampled_from(["condition", *(f.name for f in dataclasses.fields(Condition))])
LITERALS = [
    "nan", "inf", "-inf", "1e308", "-1e308", "5e-324", "9223372036854775807", "9" * 40, "0",
    "-1", "0.1", "0.3", "1.3", '"calm"', '"a"', '"a/b"', '"' + "n" * 65 + '"', "true",
    "[0.3, 0.2, 0.1]", "[1e308, 0, 0]", "[0.1]", "{a = 1}", "[" * 40 + "]" * 40,
    '"' + "a" * 300 + '"',
]  # fmt: skip
LINES = st.one_of(
    st.sampled_from(["[[condition]]", "[condition]", "[[condition]", "", "#"]),
    st.builds(
        "{} = {}".format,
        KEYS,
        st.sampled_from(LITERALS) | st.floats(-3, 3).map(repr) | st.integers().map(str),
    ),
)


def _spliced(splices) -> str:
    text = COMBINED
    for at, cut, new in splices:
        at %= len(COMBINED)  # SPLICES positions are the harbour example's
        text = text[:at] + new + text[at + cut :]
    return text


# Named tables of key lines: files that parse, so that many reach the fields' checks.
PLAUSIBLE = st.sampled_from(["0.0", "0.1", "0.3", "1.0", "1.3", "90.0", "[0.3, 0.2, 0.1]"])
FIELDS = st.dictionaries(  # distinct keys: a repeated key is not TOML
    st.sampled_from([f.name for f in dataclasses.fields(Condition)][1:]),
    st.one_of(PLAUSIBLE, PLAUSIBLE, PLAUSIBLE, st.sampled_from(LITERALS)),
    max_size=3,
)
TABLES = st.lists(FIELDS, min_size=1, max_size=3).map(
    lambda tables: "".join(
        f'[[condition]]\nname = "c{k}"\n' + "".join(f"{f} = {v}\n" for f, v in fields.items())
        for k, fields in enumerate(tables)
    )
)
TEXTS = st.one_of(
    st.lists(LINES, max_size=30).map("\n".join),
    TABLES,
    SPLICES.map(_spliced),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=200),
    st.binary(max_size=200),
)


def test_random_conditions_files_are_refused_in_one_line_or_built(tmp_path):
    counts: Counter = Counter()
    path = tmp_path / "fuzz.toml"

    @settings(SETTINGS, max_examples=TEXT_EXAMPLES)
    @given(TEXTS, st.integers(0, 20))
    def run(text, which):
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        refused_or_drawn(lambda: built(load_conditions(path), which), str(path), counts)

    with _memory_cap(MAX_BYTES):
        run()
    print(f"conditions files: {dict(counts)}")  # shown with pytest -s
    assert counts["drawn"] + counts["refused"] >= TEXT_EXAMPLES
    assert counts["drawn"] >= 0.05 * TEXT_EXAMPLES, counts
