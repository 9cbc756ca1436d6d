"""Dataset generation, determinism and validation of files on load."""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

import asv.dataset
import asv.sim
from asv.dataset import (
    SCHEMA_VERSION,
    GenerationConfig,
    generate,
    load,
    load_manifest,
    scenario_seed,
)
from asv.dataset import _record_one as real_record_one
from asv.errors import ConfigurationError, DatasetError
from asv.expert import ReplanPolicy, RrtStarPdExpert
from asv.harbour import make_scenario
from asv.planner import PlannerConfig
from asv.sim import ForceNoise, PlantConfig, run_episode
from asv.vessel import CYBERSHIP_II

CONFIG = GenerationConfig(n_train=3, n_test=2, seed=11)
TAU_MAX = np.array(CYBERSHIP_II.tau_max)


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
            # What the expert COMMANDED, before the plant's saturation (the applied force is
            # saturated by the plant and would pass whatever the expert asked for).
            assert demo.tau_cmd.shape == demo.tau.shape
            assert np.all(np.abs(demo.tau_cmd) <= tau_max + 1e-12)
            assert np.array_equal(demo.tau, np.clip(demo.tau_cmd, -tau_max, tau_max))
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


# ----------------------------------------------------------- files that cannot be mixed or lost
def small(seed: int, **kwargs) -> GenerationConfig:
    """A dataset that takes a second: one or two demonstrations, a cheap planner."""
    planner = PlannerConfig(iterations=300)
    return GenerationConfig(**({"n_train": 2, "n_test": 1} | kwargs), seed=seed, planner=planner)


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("seeds")
    generate(base / "a", small(5), progress=False)
    generate(base / "b", small(6), progress=False)
    return base / "a", base / "b"


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in ("train.npz", "test.npz", "manifest.json"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _same(one, two) -> bool:
    return len(one) == len(two) and all(
        np.array_equal(a.eta, b.eta) and np.array_equal(a.tau_cmd, b.tau_cmd)
        for a, b in zip(one, two, strict=True)
    )


def test_a_split_of_another_seed_is_refused_naming_the_file(two_seeds, tmp_path):
    a, b = two_seeds
    mixed = _copy(a, tmp_path / "mixed")
    (mixed / "train.npz").write_bytes((b / "train.npz").read_bytes())
    with pytest.raises(DatasetError, match=r"train\.npz: belongs to another dataset.*seed 6"):
        load(mixed, "train")
    assert len(load(mixed, "test")) == 1  # the split that does belong still loads


def test_a_split_of_the_same_seed_but_other_settings_is_refused(two_seeds, tmp_path):
    a, _ = two_seeds
    other = tmp_path / "other"
    generate(other, small(5, n_train=1), progress=False)
    mixed = _copy(a, tmp_path / "mixed")
    (mixed / "test.npz").write_bytes((other / "test.npz").read_bytes())
    with pytest.raises(DatasetError, match=r"test\.npz: belongs to another dataset.*config_sha256"):
        load(mixed, "test")


@pytest.mark.parametrize("crash", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_a_crash_between_the_splits_leaves_the_old_dataset_whole(
    two_seeds, tmp_path, monkeypatch, crash
):
    """Regenerating over a dataset (seed 5) with another seed dies after train.npz: the
    directory must still be the seed-5 dataset, both splits, and no temporary left behind."""
    a, _ = two_seeds
    target = _copy(a, tmp_path / "data")
    real_write = asv.dataset._write_split

    def dies_on_test(path, split, records, config):
        if split == "test":
            raise crash
        real_write(path, split, records, config)

    monkeypatch.setattr(asv.dataset, "_write_split", dies_on_test)
    with pytest.raises(type(crash)):
        generate(target, small(6), progress=False)
    assert load_manifest(target)["seed"] == 5
    for split in ("train", "test"):
        assert _same(load(target, split), load(a, split))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_regenerating_replaces_the_whole_dataset(two_seeds, tmp_path):
    a, b = two_seeds
    target = _copy(a, tmp_path / "data")
    generate(target, small(6), progress=False)
    assert load_manifest(target)["seed"] == 6
    assert _same(load(target, "train"), load(b, "train"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_generate_refuses_a_directory_of_other_files_before_any_work(tmp_path, monkeypatch):
    (tmp_path / "notes.txt").write_text("mine")
    monkeypatch.setattr(asv.dataset, "_record_one", lambda job: pytest.fail("work started"))
    with pytest.raises(ConfigurationError, match="not a dataset"):
        generate(tmp_path, small(5), progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_flipped_bytes_are_refused_or_harmless(two_seeds, tmp_path):
    """A flipped byte anywhere in the first 600 bytes (zip headers, header.json's deflate
    stream) and at 150 random places after: DatasetError naming the file, or, where the byte
    does not matter (a zip timestamp), the same data. Never zlib.error or another crash."""
    a, _ = two_seeds
    data = _copy(a, tmp_path / "data")
    good = load(a, "train")
    original = (a / "train.npz").read_bytes()
    rng = np.random.default_rng(0)
    offsets = [*range(600), *rng.integers(600, len(original), 150)]
    refused = 0
    for offset in offsets:
        damaged = bytearray(original)
        damaged[offset] ^= 0xFF
        (data / "train.npz").write_bytes(bytes(damaged))
        try:
            demos = load(data, "train")
        except DatasetError as exc:
            assert "train.npz" in str(exc) and "\n" not in str(exc)
            refused += 1
            continue
        assert _same(demos, good), f"byte {offset} changed the data without an error"
    assert refused > len(offsets) // 2


def test_old_schema_is_refused_with_how_to_fix(two_seeds, tmp_path):
    a, _ = two_seeds
    data = _copy(a, tmp_path / "data")
    manifest = json.loads((data / "manifest.json").read_text())
    manifest["schema_version"] = 1
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="schema version 1 .*regenerate"):
        load(data, "train")


def test_negative_seed_is_refused():
    with pytest.raises(DatasetError, match="seed"):
        GenerationConfig(seed=-1)


def test_schema_2_is_refused_saying_what_it_lacks(two_seeds, tmp_path):
    """A dataset of the previous schema (no injected-noise records) is refused, for the
    manifest and for a split file, with the way to fix it."""
    a, _ = two_seeds
    data = _copy(a, tmp_path / "data")
    manifest = json.loads((data / "manifest.json").read_text())
    manifest["schema_version"] = 2
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"schema version 2 .*tau_injected.*regenerate"):
        load(data, "train")
    data = _copy(a, tmp_path / "data2")
    path = data / "train.npz"
    with zipfile.ZipFile(path) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    header = json.loads(entries["header.json"])
    header["schema_version"] = 2
    entries["header.json"] = json.dumps(header).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in entries.items():
            zf.writestr(name, blob)
    with pytest.raises(DatasetError, match=r"train\.npz: schema version 2 .*regenerate"):
        load(data, "train")


def test_default_dataset_records_no_noise_and_no_replans(two_seeds):
    a, _ = two_seeds
    manifest = load_manifest(a)
    assert manifest["schema_version"] == 3 == SCHEMA_VERSION
    assert manifest["plant"]["force_noise"]["fraction"] == 0.0
    for demo in load(a, "train"):
        assert demo.tau_injected.shape == demo.tau.shape and not demo.tau_injected.any()
        assert demo.noise_windows.shape == (0, 2) and demo.replan_t.shape == (0,)


# --------------------------------------------------------------- DART noise and replans
NOISY = GenerationConfig(
    n_train=2,
    n_test=1,
    seed=21,
    planner=PlannerConfig(iterations=300),
    plant=PlantConfig(max_time=25.0, force_noise=ForceNoise(fraction=1.0)),
)


class EagerReplanner(RrtStarPdExpert):
    """Replans at 2 cm of tracking error, so that replans happen in a short episode."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, replan=ReplanPolicy(distance=0.02), **kwargs)


def record_replanning_eagerly(job):
    # Runs in the 'spawn' workers, which import this module by name: the patch stays there.
    asv.dataset.EXPERTS["expert"] = EagerReplanner
    return real_record_one(job)


@pytest.fixture(scope="module")
def noisy_dirs(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("noisy")
    generate(base / "one", NOISY, workers=1, progress=False)
    generate(base / "two", NOISY, workers=2, progress=False)
    return base / "one", base / "two"


@pytest.mark.slow
def test_noisy_dataset_has_the_same_bytes_for_any_worker_count(noisy_dirs):
    one, two = noisy_dirs
    for name in ("train.npz", "test.npz"):
        assert (one / name).read_bytes() == (two / name).read_bytes()


@pytest.mark.slow
def test_noisy_dataset_records_what_was_injected(noisy_dirs):
    """The recorded noise is the scenario's schedule, the applied force is the saturated sum
    of the expert's command and that noise, and the noise is zero outside its windows."""
    one, _ = noisy_dirs
    noise = NOISY.plant.force_noise
    assert load_manifest(one)["plant"]["force_noise"]["fraction"] == 1.0
    noisy_s = clean_s = 0.0
    exceeded = False
    for split in ("train", "test"):
        for demo in load(one, split):
            n = len(demo.tau)
            expected, windows = asv.sim.force_noise_schedule(
                noise, demo.scenario.seed, 0.1, n, TAU_MAX
            )
            np.testing.assert_array_equal(demo.tau_injected, expected)
            np.testing.assert_allclose(demo.noise_windows, windows, atol=1e-9)
            np.testing.assert_array_equal(
                demo.tau, np.clip(demo.tau_cmd + demo.tau_injected, -TAU_MAX, TAU_MAX)
            )
            t = demo.t[:-1]
            inside = np.zeros(n, dtype=bool)
            for start, end in demo.noise_windows:
                assert 0 <= start < end <= demo.t[-1] + 1e-9
                inside |= (t >= start - 1e-9) & (t < end - 1e-9)
            assert not demo.tau_injected[~inside].any() and np.abs(demo.tau_injected[inside]).all()
            exceeded |= bool(np.any(np.abs(demo.tau_cmd + demo.tau_injected) > TAU_MAX))
            noisy_s += 0.1 * inside.sum()
            clean_s += 0.1 * (~inside).sum()
            # The command is the expert's own: within the limits, unlike the sum it is part of.
            assert np.all(np.abs(demo.tau_cmd) <= TAU_MAX + 1e-12)
    # Both kinds of stretch were recorded, and the noise did push the sum past the limits.
    assert noisy_s > 10.0 and clean_s > 10.0 and exceeded


@pytest.mark.slow
def test_replan_times_reach_the_dataset(tmp_path, monkeypatch):
    """With an expert that replans often, the dataset's replan_t is what the same expert
    does on the same scenario in this process, and the manifest counts them."""
    noise = ForceNoise(fraction=1.0, on_fraction=1.0)  # pushes it centimetres off
    config = small(9, n_train=1, plant=PlantConfig(max_time=12.0, force_noise=noise))
    monkeypatch.setattr(asv.dataset, "_record_one", record_replanning_eagerly)
    manifest = generate(tmp_path / "data", config, workers=2, progress=False)
    demos = load(tmp_path / "data", "train")
    total = 0
    for demo in demos:
        expert = EagerReplanner(planner=config.planner)
        run_episode(make_scenario(demo.scenario.seed), expert, config.plant)
        np.testing.assert_array_equal(demo.replan_t, expert.diagnostics.replan_times)
        total += len(demo.replan_t)
    assert total > 0
    assert manifest["splits"]["train"]["replans"] == total


def test_dart_noise_option_reaches_the_config_and_is_checked(tmp_path, monkeypatch, capsys):
    from asv import cli

    seen = {}

    def fake_generate(out, config, workers, progress):
        seen["config"] = config
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(asv.dataset, "generate", fake_generate)
    assert cli.main(["generate", "--out", str(tmp_path / "d"), "--dart-noise", "0.4"]) == 130
    assert seen["config"].plant.force_noise == ForceNoise(fraction=0.4)
    assert cli.main(["generate", "--out", str(tmp_path / "d"), "--dart-noise", "1.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "fraction" in err.splitlines()[-1]
    assert not (tmp_path / "d").exists()


def test_a_dataset_with_traffic_records_every_vessels_trajectory(tmp_path):
    import hashlib
    import json

    from asv.dataset import GenerationConfig, generate, load
    from asv.traffic_draw import with_traffic

    config = GenerationConfig(n_train=2, n_test=0, traffic=2)
    generate(tmp_path / "ds", config, progress=False)
    demos = load(tmp_path / "ds", "train")
    for demo in demos:
        assert demo.traffic.shape == (len(demo.t), len(demo.scenario.traffic), 3)
        # The recorded poses are the plans' where nothing held the vessels: at t = 0 exactly.
        for m, vessel in enumerate(demo.scenario.traffic):
            np.testing.assert_allclose(demo.traffic[0, m], vessel.pose_at_time(0.0))
        assert demo.scenario == with_traffic(dataclasses.replace(demo.scenario, traffic=()), 2)
    assert json.loads((tmp_path / "ds" / "manifest.json").read_text())["traffic"] == 2
    # Without traffic the configuration's fingerprint is what it was before traffic existed.
    plain = dataclasses.asdict(GenerationConfig())
    plain.pop("traffic")
    expected = hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()
    assert GenerationConfig().fingerprint() == expected
    with pytest.raises(Exception, match="traffic"):
        GenerationConfig(traffic=7)
