"""Damaged and odd logs never crash the import: a result, or one DatasetError line.

Seeded (derandomized) and small: a few dozen bags of a few seconds, well under 20 s.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv.errors import DatasetError
from asv.harbour_file import harbour_from_data
from asv.logs.importer import ImportConfig, import_log
from asv.logs.rosbag_io import LogTopics, OdometryMessage, WrenchMessage, read_log, write_log
from asv.logs.sample import SAMPLE_HARBOUR, START_NS
from asv.untrusted import parse_toml

FUZZ = settings(
    derandomize=True,
    deadline=None,
    max_examples=20,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def harbour():
    return harbour_from_data(parse_toml(SAMPLE_HARBOUR, "sample"), "sample")


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """Three seconds of a vessel drifting into bay 0's mouth: a valid bag to damage."""
    path = tmp_path_factory.mktemp("fuzz") / "bag"
    t = np.arange(0.0, 3.0, 0.05)
    odo = [
        OdometryMessage(
            START_NS + int(s * 1e9) + 1000,
            START_NS + int(s * 1e9),
            1.9,
            3.0 + 0.1 * s,
            math.pi / 2,
            0.1,
            0,
            0,
        )
        for s in t
    ]
    cmd = [
        WrenchMessage(START_NS + int(s * 1e9), START_NS + int(s * 1e9), 0.5, 0, 0) for s in t[::2]
    ]
    write_log(path, odo, cmd, LogTopics(), "mcap")
    return path


@FUZZ
@given(
    where=st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=8),
    value=st.integers(0, 255),
    truncate=st.booleans(),
)
def test_damaged_mcap_is_read_or_refused(tmp_path, small_bag, where, value, truncate):
    bag = tmp_path / "bag"
    shutil.rmtree(bag, ignore_errors=True)
    shutil.copytree(small_bag, bag)
    storage = bag / "bag.mcap"
    data = bytearray(storage.read_bytes())
    for w in where:
        data[int(w * (len(data) - 1))] = value
    if truncate:
        data = data[: int(where[0] * len(data))]
    storage.write_bytes(bytes(data))
    try:
        raw = read_log(bag, "/odom", "/cmd_wrench")
    except DatasetError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(bag))
    else:
        assert len(raw.odometry) <= 60 and raw.odometry.values.shape[1] == 9


stamps = st.lists(st.integers(-(10**9), 10**10), min_size=2, max_size=40)
numbers = st.floats(allow_nan=True, allow_infinity=True, width=32)


@FUZZ
@given(odo_t=stamps, cmd_t=stamps, xs=st.lists(numbers, min_size=2, max_size=40), cut=st.booleans())
def test_odd_logs_import_or_refuse(tmp_path, harbour, odo_t, cmd_t, xs, cut):
    bag = tmp_path / "odd"
    shutil.rmtree(bag, ignore_errors=True)
    odo = [
        OdometryMessage(START_NS + abs(s), START_NS + s, xs[k % len(xs)], 3.0, 1.5, 0.0, 0.0, 0.0)
        for k, s in enumerate(odo_t)
    ]
    cmd = [WrenchMessage(START_NS + abs(s), START_NS + s, 0.1, 0.0, xs[0]) for s in cmd_t]
    write_log(bag, odo, cmd, LogTopics(), "mcap")
    config = ImportConfig(on_problem="cut" if cut else "refuse")
    try:
        result = import_log(bag, harbour, config)
    except DatasetError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(bag))
    else:
        demo = result.demonstration
        if demo is not None:
            assert np.isfinite(demo.eta).all() and np.isfinite(demo.tau_cmd).all()
            assert len(demo.tau_cmd) == len(demo.t) - 1
