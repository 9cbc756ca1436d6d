"""`generate` when a worker process dies: the demonstration is recorded again in a fresh
worker (the same bytes as a run without deaths), and a demonstration that kills its worker
every time is an error, never a hang.

``asv.dataset._record_one`` is replaced by :func:`record_or_die`; the 'spawn' workers import
it from this module by name, and it calls the real one.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

import asv.dataset
from asv.dataset import GenerationConfig, generate
from asv.dataset import _record_one as real_record_one
from asv.errors import DatasetError
from asv.sim import PlantConfig

# Short episodes: what is tested is the pool, not the expert.
CONFIG = GenerationConfig(n_train=2, n_test=1, seed=5, plant=PlantConfig(max_time=5.0))
MARKERS = "ASV_TEST_DIE_MARKERS"  # directory: die while no marker is there; unset: always die


def record_or_die(job):
    _, split, index = job
    if (split, index) == ("train", 1):
        markers = os.environ.get(MARKERS)
        if markers is None or not (Path(markers) / "died").exists():
            if markers is not None:
                (Path(markers) / "died").touch()
            os.kill(os.getpid(), signal.SIGKILL)
    return real_record_one(job)


@pytest.mark.slow
def test_a_demonstration_whose_worker_died_once_is_recorded_again_identically(
    tmp_path, monkeypatch
):
    generate(tmp_path / "one", CONFIG, workers=1, progress=False)
    (tmp_path / "markers").mkdir()
    monkeypatch.setenv(MARKERS, str(tmp_path / "markers"))
    monkeypatch.setattr(asv.dataset, "_record_one", record_or_die)
    generate(tmp_path / "two", CONFIG, workers=2, progress=False)
    assert (tmp_path / "markers" / "died").exists()  # the worker did die once
    for name in ("train.npz", "test.npz"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()


@pytest.mark.slow
def test_a_demonstration_that_always_kills_its_worker_is_an_error(tmp_path, monkeypatch):
    monkeypatch.delenv(MARKERS, raising=False)
    monkeypatch.setattr(asv.dataset, "_record_one", record_or_die)
    with pytest.raises(DatasetError, match=r"train\[1\]: worker process died \(signal SIGKILL\)"):
        generate(tmp_path / "out", CONFIG, workers=2, progress=False)
    assert not (tmp_path / "out" / "train.npz").exists()
