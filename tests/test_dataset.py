"""Dataset generation, determinism and validation of files on load."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from asv.dataset import (
    SCHEMA_VERSION,
    GenerationConfig,
    generate,
    load,
    load_manifest,
    scenario_seed,
)
from asv.errors import DatasetError
from asv.vessel import CYBERSHIP_II

CONFIG = GenerationConfig(n_train=3, n_test=2, seed=11)


@pytest.fixture(scope="module")
def dataset_dirs(tmp_path_factory) -> tuple[Path, Path]:
    one = tmp_path_factory.mktemp("one")
    two = tmp_path_factory.mktemp("two")
    generate(one, CONFIG, workers=1, progress=False)
    generate(two, CONFIG, workers=2, progress=False)
    return one, two


@pytest.mark.slow
def test_same_bytes_whatever_the_worker_count(dataset_dirs):
    one, two = dataset_dirs
    for name in ("train.npz", "test.npz"):
        assert (one / name).read_bytes() == (two / name).read_bytes()
    m1, m2 = load_manifest(one), load_manifest(two)
    assert m1["splits"] == m2["splits"] and m1["workers"] == 1 and m2["workers"] == 2


@pytest.mark.slow
def test_every_demonstration_docked_and_collision_free(dataset_dirs):
    one, _ = dataset_dirs
    tau_max = np.array(CYBERSHIP_II.tau_max)
    for split, n in (("train", 3), ("test", 2)):
        demos = load(one, split)
        assert len(demos) == n
        for demo in demos:
            sc = demo.scenario
            assert demo.outcome == "docked"
            assert sc.is_docked(demo.eta[-1], demo.nu[-1])
            # Footprint against the obstacles at every recorded step, with shapely directly.
            union = sc.obstacle_union
            assert not any(sc.footprint(p).intersects(union) for p in demo.eta)
            assert np.all(np.abs(demo.tau) <= tau_max + 1e-12)
            assert len(demo.t) == len(demo.eta) == len(demo.nu) == len(demo.tau) + 1
            assert np.allclose(demo.path[0], sc.spawn[:2]) and np.allclose(
                demo.path[-1], sc.target[:2]
            )


@pytest.mark.slow
def test_manifest_counts_and_parameters(dataset_dirs):
    one, _ = dataset_dirs
    manifest = load_manifest(one)
    assert manifest["schema_version"] == SCHEMA_VERSION
    assert manifest["seed"] == 11
    assert manifest["planner"]["name"] == "RRTstar"
    assert manifest["planner"]["iterations"] == 10_000
    assert manifest["vessel"]["m"] == CYBERSHIP_II.m
    assert manifest["harbour"]["n_bays_per_side"] == 4
    assert manifest["splits"]["train"]["count"] == 3
    assert sum(manifest["splits"]["test"]["outcomes"].values()) == 2
    assert manifest["wall_time_s"] > 0


def test_scenario_seeds_are_distinct_and_stable():
    seeds = {
        scenario_seed(0, s, i, a) for s in ("train", "test") for i in range(50) for a in (0, 1)
    }
    assert len(seeds) == 200
    assert scenario_seed(0, "train", 3) == scenario_seed(0, "train", 3)
    with pytest.raises(DatasetError, match="unknown split"):
        scenario_seed(0, "validation", 0)


@pytest.fixture()
def good_copy(dataset_dirs, tmp_path) -> Path:
    one, _ = dataset_dirs
    for name in ("train.npz", "test.npz", "manifest.json"):
        (tmp_path / name).write_bytes((one / name).read_bytes())
    return tmp_path


@pytest.mark.slow
def test_truncated_file_is_rejected_naming_it(good_copy):
    path = good_copy / "train.npz"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="train.npz"):
        load(good_copy, "train")


@pytest.mark.slow
def test_foreign_zip_is_rejected(good_copy):
    path = good_copy / "test.npz"
    np.savez(path, x=np.arange(3))  # a valid npz, but not ours
    with pytest.raises(DatasetError, match=r"test.npz: not an asv-docking dataset"):
        load(good_copy, "test")


@pytest.mark.slow
def test_unknown_schema_version_is_rejected(good_copy):
    path = good_copy / "test.npz"
    with zipfile.ZipFile(path) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    header = json.loads(entries["header.json"])
    header["schema_version"] = SCHEMA_VERSION + 1
    entries["header.json"] = json.dumps(header).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    with pytest.raises(DatasetError, match="schema version"):
        load(good_copy, "test")


@pytest.mark.slow
def test_inconsistent_offsets_are_rejected(good_copy):
    path = good_copy / "test.npz"
    with zipfile.ZipFile(path) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    import io

    bad = io.BytesIO()
    np.lib.format.write_array(bad, np.array([0, 5, 3], dtype=np.int64))
    entries["eta_offsets.npy"] = bad.getvalue()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    with pytest.raises(DatasetError, match="offsets of 'eta'"):
        load(good_copy, "test")


def test_missing_file_and_bad_manifest(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset file"):
        load(tmp_path, "train")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="manifest.json"):
        load_manifest(tmp_path)
    with pytest.raises(DatasetError, match="unknown split"):
        load(tmp_path, "val")


def test_bad_generation_config():
    with pytest.raises(DatasetError):
        GenerationConfig(n_train=-1)


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    """An interrupted write leaves the previous file intact and no temporary behind."""
    from asv.atomic import atomic_write

    target = tmp_path / "manifest.json"
    target.write_text("old")

    def boom(f):
        f.write(b"partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, boom)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["manifest.json"]
