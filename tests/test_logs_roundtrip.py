"""Demonstrations written as rosbag2 by the sample logger and imported back (asv.logs).

The references are the recorded demonstrations themselves: the imported state at each of its
grid times must equal the original trajectory at the same (absolute) time, within the
resampling tolerance of asv.logs.importer's docstring, and the imported force must be the
command the expert gave over that step (or a neighbour's, where the message was dropped).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from asv.dataset import GenerationConfig, generate, load
from asv.errors import DatasetError
from asv.harbour_file import harbour_from_data
from asv.logs.frames import LogFrame
from asv.logs.importer import ImportConfig, import_bags, import_log
from asv.logs.sample import SAMPLE_HARBOUR, START_NS, LoggerModel, export_demonstration
from asv.planner import PlannerConfig
from asv.untrusted import parse_toml
from asv.vessel import wrap_angle

DT = 0.1


@pytest.fixture(scope="module")
def harbour():
    return harbour_from_data(parse_toml(SAMPLE_HARBOUR, "sample"), "sample")


@pytest.fixture(scope="module")
def demos(tmp_path_factory, harbour):
    out = tmp_path_factory.mktemp("expert") / "ds"
    config = GenerationConfig(
        n_train=2, n_test=0, seed=3, harbour_spec=harbour, planner=PlannerConfig(iterations=1500)
    )
    generate(out, config, progress=False)
    demos = load(out, "train")
    assert all(d.outcome == "docked" for d in demos)
    return demos


def _export(demo, path, logger, seed=0):
    info = export_demonstration(demo, path, logger, np.random.default_rng(seed), START_NS)
    return info


def _compare(demo, imported, info):
    """Largest errors of the imported demonstration against the original at the same times."""
    d = imported.demonstration
    offset = (imported.start_ns - info["start_ns"]) * 1e-9
    t = d.t + offset
    inside = t <= demo.t[-1] + 1e-9
    t = t[inside]

    def at(a, c):
        return np.interp(t, demo.t, a[:, c])

    pos = np.hypot(d.eta[inside, 0] - at(demo.eta, 0), d.eta[inside, 1] - at(demo.eta, 1))
    psi = wrap_angle(d.eta[inside, 2] - np.interp(t, demo.t, np.unwrap(demo.eta[:, 2])))
    vel = np.abs(d.nu[inside] - np.column_stack([at(demo.nu, c) for c in range(3)]))
    # The step of the original whose command is in effect at the middle of each imported step.
    mid = d.t[:-1] + offset + DT / 2
    j = np.clip(np.floor(mid / DT + 1e-9).astype(int), 0, len(demo.tau_cmd) - 1)
    steps = mid <= demo.t[-1]
    same = np.all(np.isclose(d.tau_cmd[steps], demo.tau_cmd[j[steps]], atol=1e-12), axis=1)
    near = np.zeros(steps.sum(), dtype=bool)
    for shift in (-2, -1, 0, 1):
        jj = np.clip(j[steps] + shift, 0, len(demo.tau_cmd) - 1)
        near |= np.all(np.isclose(d.tau_cmd[steps], demo.tau_cmd[jj], atol=1e-12), axis=1)
    return {
        "pos": pos.max(),
        "psi": np.abs(psi).max(),
        "vel": vel.max(),
        "force_same": same.mean(),
        "force_near": near.all(),
        "offset": offset,
    }


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_clean_round_trip_is_exact(tmp_path, demos, harbour, storage):
    demo = demos[0]
    info = _export(demo, tmp_path / "bag", LoggerModel.clean(storage=storage))
    imported = import_log(tmp_path / "bag", harbour, ImportConfig())
    d = imported.demonstration
    assert imported.report.outcome == "docked" and imported.report.problems == ()
    assert d.scenario.goal_bay == demo.scenario.goal_bay
    assert imported.start_ns == info["start_ns"]
    # The same grid: every state and force as recorded (floats through CDR are exact; the
    # heading through a quaternion to 1e-12).
    n = min(len(d.t), len(demo.t))
    assert abs(len(d.t) - len(demo.t)) <= 1
    np.testing.assert_allclose(d.eta[:n, :2], demo.eta[:n, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(d.eta[:n, 2] - demo.eta[:n, 2]), 0, atol=1e-9)
    np.testing.assert_allclose(d.nu[:n], demo.nu[:n], atol=1e-9)
    np.testing.assert_array_equal(d.tau_cmd[: n - 1], demo.tau_cmd[: n - 1])
    np.testing.assert_allclose(d.scenario.spawn, demo.scenario.spawn, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_dropped_messages_and_jitter(tmp_path, demos, harbour, seed):
    # 5 % of the messages lost, stamps jittered by up to 20 ms, no noise: the resampling
    # tolerance alone (module docstring of asv.logs.importer). The log goes on 2 s after the
    # docking, as a recorder does (the docked state must be inside the log, not its edge).
    demo = demos[seed]
    logger = LoggerModel.clean(drop=0.05, jitter_s=0.02, latency_s=(0.001, 0.005), tail_s=2.0)
    info = _export(demo, tmp_path / "bag", logger, seed)
    assert info["odometry_dropped"] > 0 and info["wrench_dropped"] > 0
    imported = import_log(tmp_path / "bag", harbour, ImportConfig())
    errors = _compare(demo, imported, info)
    speed = np.hypot(demo.nu[:, 0], demo.nu[:, 1]).max()
    assert errors["pos"] <= speed * 0.02 + 0.005, errors
    assert errors["psi"] <= np.abs(demo.nu[:, 2]).max() * 0.02 + 0.005, errors
    assert errors["vel"] <= 0.01, errors
    assert errors["force_same"] >= 0.9 and errors["force_near"], errors
    assert imported.demonstration.scenario.goal_bay == demo.scenario.goal_bay
    assert abs(len(imported.demonstration.t) - len(demo.t)) <= 3


def test_real_logger_with_noise_and_tail(tmp_path, demos, harbour):
    # The default logger: noise, loss, jitter and 5 s of the vessel lying in its bay after
    # docking. The tail is cut at the docking; the noise stays within its 3 sigma.
    demo = demos[1]
    logger = LoggerModel()
    info = _export(demo, tmp_path / "bag", logger, 7)
    imported = import_log(tmp_path / "bag", harbour, ImportConfig())
    errors = _compare(demo, imported, info)
    assert imported.report.outcome == "docked"
    assert imported.demonstration.scenario.goal_bay == demo.scenario.goal_bay
    assert errors["pos"] <= 0.02 + 4 * logger.position_std * math.sqrt(2), errors
    assert errors["force_near"], errors
    # Docked within a few steps of where the expert docked, not 5 s later.
    assert abs(imported.demonstration.t[-1] - demo.t[-1]) <= 1.0


def test_frames_and_origin_round_trip(tmp_path, demos, harbour):
    # A NED logger whose world frame sits 20 m east and 5 m south of the harbour's, turned.
    demo = demos[0]
    frame = LogFrame("ned", origin=(20.0, -5.0, 0.7))
    logger = LoggerModel.clean(frame=frame)
    _export(demo, tmp_path / "bag", logger)
    imported = import_log(tmp_path / "bag", harbour, ImportConfig(frame=frame))
    n = min(len(imported.demonstration.t), len(demo.t))
    np.testing.assert_allclose(imported.demonstration.eta[:n, :2], demo.eta[:n, :2], atol=1e-9)
    np.testing.assert_allclose(imported.demonstration.nu[:n], demo.nu[:n], atol=1e-9)
    np.testing.assert_allclose(imported.demonstration.tau_cmd[: n - 1], demo.tau_cmd[: n - 1])
    # Read as if it were in the harbour frame, it is off the harbour: one line.
    with pytest.raises(DatasetError, match="outside the harbour"):
        import_log(tmp_path / "bag", harbour, ImportConfig())


def test_many_bags_one_dataset(tmp_path, demos, harbour):
    bags = []
    for k, demo in enumerate(demos):
        _export(demo, tmp_path / f"b{k}", LoggerModel(), k)
        bags.append(tmp_path / f"b{k}")
    manifest, reports = import_bags(bags, tmp_path / "ds", harbour, ImportConfig(), n_test=1)
    assert manifest["splits"]["train"]["count"] == 1 and manifest["splits"]["test"]["count"] == 1
    assert manifest["splits"]["test"]["bags"] == [str(bags[1])]
    train, test = load(tmp_path / "ds", "train"), load(tmp_path / "ds", "test")
    assert train[0].scenario.goal_bay == demos[0].scenario.goal_bay
    assert test[0].scenario.goal_bay == demos[1].scenario.goal_bay
    assert train[0].scenario.family == harbour.name
    assert train[0].tau.shape == train[0].tau_cmd.shape == (len(train[0].t) - 1, 3)
    assert all(r.outcome == "docked" for r in reports)
    # The same bags and settings give the same bytes (the fingerprint is the bags' content).
    again, _ = import_bags(bags, tmp_path / "ds2", harbour, ImportConfig(), n_test=1)
    assert again["config_sha256"] == manifest["config_sha256"]
    assert (tmp_path / "ds" / "train.npz").read_bytes() == (
        tmp_path / "ds2" / "train.npz"
    ).read_bytes()
    other = dataclasses.replace(ImportConfig(), max_gap_s=0.9)
    third, _ = import_bags(bags, tmp_path / "ds3", harbour, other, n_test=1)
    assert third["config_sha256"] != manifest["config_sha256"]


@pytest.mark.slow
def test_sample_log_command(tmp_path, demos, capsys):
    # The command of docs/logs.md, on the fixture's dataset (--data) instead of a new one.
    from asv.cli import main

    source = tmp_path / "src"
    generate(
        source,
        GenerationConfig(n_train=1, n_test=1, seed=3, planner=PlannerConfig(iterations=800)),
        progress=False,
    )
    out = tmp_path / "sample"
    argv = ["sample-log", "--out", str(out), "--data", str(source), "--no-progress"]
    assert main([*argv, "--json", str(tmp_path / "s.json")]) == 0
    sample = json.loads((tmp_path / "s.json").read_text())
    assert [b["split"] for b in sample["bags"]] == ["train", "test"]
    assert sorted(p.name for p in out.iterdir()) == [
        "bags",
        "expert",
        "harbour.toml",
        "sample.json",
    ]
    again = tmp_path / "again"
    assert main(["sample-log", "--out", str(again), "--data", str(source), "--no-progress"]) == 0
    for bag in ("demo_0000", "demo_0001"):  # the same seed writes the same bytes
        for f in (out / "bags" / bag).iterdir():
            assert f.read_bytes() == (again / "bags" / bag / f.name).read_bytes()
    capsys.readouterr()
    # The recorded dataset is the paper family's: import it in the paper harbour's layout with
    # the demonstrations' own occupancy, bag by bag.
    for k, split in enumerate(("train", "test")):
        demo = load(out / "expert", split)[0]
        harbour = tmp_path / f"h{k}.toml"
        harbour.write_text(f"name = 'h'\noccupied = {list(demo.scenario.occupied)}\n")
        bag = out / "bags" / f"demo_{k:04d}"
        argv = ["import", str(bag), "--harbour", str(harbour), "--out", str(tmp_path / f"d{k}")]
        assert main([*argv, "--no-progress"]) == 0
        imported = load(tmp_path / f"d{k}", "train")[0]
        assert imported.scenario.goal_bay == demo.scenario.goal_bay
    # An output directory that holds something else is refused in one line.
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("x")
    assert main(["sample-log", "--out", str(tmp_path / "busy"), "--data", str(source)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a sample log's (notes.txt)" in err[0]
