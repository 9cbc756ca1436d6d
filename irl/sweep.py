"""Seed sweeps of MEDIRL training settings (``asvdock sweep``): a grid of settings x seeds,
each trained and evaluated, then the mean over seeds with its 95 % interval per setting and
the paired differences against a reference setting.

One training seed moves a model's rollout fit by more than the gap between two settings
(docs/irl.md), so a question about *settings* needs results over seeds. A sweep is:

* a :class:`Grid`: named :class:`Setting` s (the options of ``asvdock train``) and seeds,
  from the command line or a TOML grid file (:func:`read_grid`, bounded: at most
  :data:`MAX_SETTINGS` settings and :data:`MAX_SEEDS` seeds);
* one job per (setting, seed): train on the training split as ``asvdock train`` does, score
  every test sample with :func:`irl.train.sample_scores` (:func:`run_job`); the jobs run on any
  engine with ``run(fn, jobs, on_result)`` (the benchmark's local pool or Ray tasks, passed in
  by the caller);
* ``OUT/sweep.jsonl`` (:class:`SweepStore`): a header (what the rows depend on besides their
  setting: the dataset, the test family, rollouts, the code fingerprint), then one row per
  finished (setting, seed) with its per-sample scores, written and synced as each job ends. A
  rerun resumes: it runs only the (setting, seed) pairs without a row of today's definition;
  other code moves the file aside and starts afresh (as the benchmark's ``episodes.jsonl``);
* the table (:func:`summarise`): per setting and score the mean over seeds with a Student t
  95 % interval over seeds; per other setting the paired difference from the reference (the
  same seed, the same test samples), with two intervals: over seeds (t on the per-seed
  differences: how much the *setting* matters beyond the seed) and over test demonstrations
  (:func:`irl.metrics.paired_difference` on the seeds' samples pooled: how well the test
  split tells the two apart).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asv.errors import ConfigurationError
from asv.results_file import ResultsFile
from asv.results_file import short as _short

MAGIC = "asv-docking-sweep"
SCHEMA_VERSION = 1
RESULTS_NAME = "sweep.jsonl"
TABLE_NAME = "table.md"
MODELS_DIR = "models"
MAX_SETTINGS = 32
"""Most settings in one sweep: each is a training per seed (minutes to hours each)."""
MAX_SEEDS = 100
"""Most seeds in one sweep (``--seeds`` or a grid file's ``seeds``)."""
MAX_STORE_BYTES = 512 * 1024**2
"""Largest ``sweep.jsonl`` read: 32 x 100 rows of some 100 kB of per-sample scores each."""
MAX_SAMPLES = 1_000_000
"""Most test samples a stored row may hold (the 100 test demonstrations of the mixed data
give about 3,000)."""
SETTING_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,39}")
"""A setting's name: part of its checkpoints' file names (``models/NAME-seedS.pt``)."""
LEVEL = 0.95
SCORES = ("nll_per_step", "hausdorff_m", "modified_hausdorff_m")  # irl.train.SCORES
#: What a setting may set: ``asvdock train``'s options (TOML key -> type), None = the default.
OPTION_TYPES: dict[str, type] = {
    "variant": str,
    "epochs": int,
    "demos": int,
    "kinematic_frame": str,
    "rotate_velocity_p": float,
    "drop_kinematics_p": float,
    "drop_env_p": float,
}


@dataclass(frozen=True)
class Setting:
    """One training setting: ``asvdock train``'s options (None: :class:`TrainConfig`'s)."""

    name: str
    variant: str = "two-stage"
    epochs: int | None = None  # None: TrainConfig's (4)
    demos: int | None = None  # the first N training demonstrations; None: all
    kinematic_frame: str = "world"
    rotate_velocity_p: float = 0.0
    drop_kinematics_p: float = 0.0
    drop_env_p: float | None = None  # None: TrainConfig's (0.3)

    def __post_init__(self) -> None:
        from asv.cli import MAX_COUNT  # noqa: PLC0415 - the CLI's count limit, the same

        if not isinstance(self.name, str) or not SETTING_NAME.fullmatch(self.name):
            raise ConfigurationError(
                f"setting name {self.name!r:.50}: 1-40 letters, digits, '_', '.' or '-', "
                "starting with a letter or digit"
            )
        for key in ("epochs", "demos"):
            value = getattr(self, key)
            if value is not None and not (_is_int(value) and 1 <= value <= MAX_COUNT):
                raise ConfigurationError(
                    f"setting {self.name}: {key} must be an integer from 1 to {MAX_COUNT}, got "
                    f"{value!r:.40}"
                )
        for key in ("rotate_velocity_p", "drop_kinematics_p", "drop_env_p"):
            value = getattr(self, key)
            if value is None and key == "drop_env_p":
                continue
            if not (_is_number(value) and 0.0 <= value <= 1.0):
                raise ConfigurationError(
                    f"setting {self.name}: {key} must be a probability from 0 to 1, got "
                    f"{value!r:.40}"
                )
            object.__setattr__(self, key, float(value))
        for key in ("variant", "kinematic_frame"):
            if not isinstance(getattr(self, key), str):
                raise ConfigurationError(f"setting {self.name}: {key} must be a string")

    def options(self) -> dict[str, Any]:
        """The training options (everything but the name), for the definition and the table."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "name"}

    def train_config(self, seed: int):
        """The :class:`irl.train.TrainConfig` of this setting and ``seed``, as ``asvdock
        train`` builds it (raises ConfigurationError on an unknown variant or frame)."""
        from irl.train import TrainConfig

        base = TrainConfig()
        return dataclasses.replace(
            base,
            network=dataclasses.replace(base.network, variant=self.variant),
            epochs=base.epochs if self.epochs is None else self.epochs,
            seed=seed,
            kinematic_frame=self.kinematic_frame,
            rotate_velocity_p=self.rotate_velocity_p,
            drop_kinematics_p=self.drop_kinematics_p,
            drop_env_p=base.drop_env_p if self.drop_env_p is None else self.drop_env_p,
        )

    def definition(self) -> str:
        """A short hash of the options: a stored row of another definition is stale."""
        text = json.dumps(self.options(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def command(self, seed: int) -> str:
        """The ``asvdock train`` command line of this setting and ``seed`` (defaults left out)."""
        parts = [f"asvdock train --data DATA --out {self.checkpoint(seed)}"]
        parts.append(f"--variant {self.variant} --seed {seed}")
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for key, value in self.options().items():
            if key == "variant" or value is None or value == defaults[key]:
                continue
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            parts.append(f"--{key.replace('_', '-')} {shown}")
        return " ".join(parts)

    def checkpoint(self, seed: int) -> str:
        """The checkpoint's path relative to the sweep's directory."""
        return f"{MODELS_DIR}/{self.name}-seed{seed}.pt"


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


@dataclass(frozen=True)
class Grid:
    """Settings x seeds, and the reference setting of the paired differences."""

    settings: tuple[Setting, ...]
    seeds: tuple[int, ...]
    reference: str

    def __post_init__(self) -> None:
        from asv.cli import MAX_SEED  # noqa: PLC0415

        if not 1 <= len(self.settings) <= MAX_SETTINGS:
            raise ConfigurationError(
                f"a sweep needs 1 to {MAX_SETTINGS} settings, got {len(self.settings)}"
            )
        if not 1 <= len(self.seeds) <= MAX_SEEDS:
            raise ConfigurationError(f"a sweep needs 1 to {MAX_SEEDS} seeds, got {len(self.seeds)}")
        names = [s.name for s in self.settings]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"setting names must differ, got {names}")
        for seed in self.seeds:
            if not (_is_int(seed) and 0 <= seed <= MAX_SEED):
                raise ConfigurationError(
                    f"seeds must be integers from 0 to {MAX_SEED}, got {seed!r:.40}"
                )
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigurationError(f"seeds must differ, got {list(self.seeds)}")
        if self.reference not in names:
            raise ConfigurationError(
                f"reference setting {self.reference!r:.50} is not in the grid ({', '.join(names)})"
            )

    def setting(self, name: str) -> Setting:
        return next(s for s in self.settings if s.name == name)

    def check(self) -> None:
        """Build every setting's training config once (unknown variants and frames raise)."""
        for setting in self.settings:
            try:
                setting.train_config(self.seeds[0])
            except ConfigurationError as exc:
                raise ConfigurationError(f"setting {setting.name}: {exc}") from None


def make_grid(
    settings: Sequence[Setting],
    seeds: Sequence[int],
    reference: str | None = None,
    epochs: int | None = None,
    demos: int | None = None,
) -> Grid:
    """A :class:`Grid`; ``epochs``/``demos`` (when given) replace those of every setting (a
    reduced run of the same grid); ``reference`` None: the first setting."""
    changes = {k: v for k, v in (("epochs", epochs), ("demos", demos)) if v is not None}
    settings = tuple(dataclasses.replace(s, **changes) for s in settings)
    ref = reference if reference is not None else (settings[0].name if settings else "")
    return Grid(settings, tuple(seeds), ref)


def read_grid(path: str | Path) -> tuple[list[Setting], list[int] | None, str | None]:
    """The settings, seeds and reference of a TOML grid file (read with
    :func:`asv.untrusted.read_toml`; see docs/irl.md)::

        seeds = 3                     # or a list: [0, 1, 2]
        reference = "env-only"        # optional: the first setting
        [common]                      # optional: options every setting starts from
        demos = 150
        [settings.two-stage]
        variant = "two-stage"
        rotate_velocity_p = 0.5
        [settings.env-only]
        variant = "env-only"

    Raises
    ------
    ConfigurationError
        One line naming the file: unknown keys, wrong types, too many settings or seeds.
    """
    from asv.untrusted import read_toml

    data = read_toml(path, "sweep grid file")
    unknown = sorted(set(data) - {"seeds", "reference", "common", "settings"})
    if unknown:
        raise ConfigurationError(
            f"{path}: unknown key(s) {unknown}; known: seeds, reference, common, settings"
        )
    common = data.get("common", {})
    table = data.get("settings")
    if not isinstance(common, dict):
        raise ConfigurationError(f"{path}: [common] must be a table of training options")
    if not isinstance(table, dict) or not table:
        raise ConfigurationError(f"{path}: needs a [settings.NAME] table for each setting")
    if len(table) > MAX_SETTINGS:
        raise ConfigurationError(f"{path}: {len(table)} settings, at most {MAX_SETTINGS}")
    _check_options(common, f"{path} [common]")
    settings = []
    for name, options in table.items():
        if not isinstance(options, dict):
            raise ConfigurationError(f"{path}: settings.{name:.40} must be a table")
        _check_options(options, f"{path} [settings.{name:.40}]")
        try:
            settings.append(Setting(name=name, **(common | options)))
        except ConfigurationError as exc:
            raise ConfigurationError(f"{path}: {exc}") from None
    seeds = data.get("seeds")
    if seeds is not None:
        seeds = _seeds_of(seeds, path)
    reference = data.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise ConfigurationError(f"{path}: reference must be a setting's name")
    return settings, seeds, reference


def _check_options(options: dict, where: str) -> None:
    unknown = sorted(set(options) - set(OPTION_TYPES))
    if unknown:
        raise ConfigurationError(
            f"{where}: unknown option(s) {[u[:40] for u in unknown[:5]]}; known: "
            f"{', '.join(OPTION_TYPES)}"
        )
    for key, value in options.items():
        want = OPTION_TYPES[key]
        ok = (
            isinstance(value, str)
            if want is str
            else (_is_int(value) if want is int else _is_number(value))
        )
        if not ok:
            raise ConfigurationError(
                f"{where}: {key} must be {want.__name__}, got {type(value).__name__} {value!r:.40}"
            )


def _seeds_of(value: object, path: str | Path) -> list[int]:
    if _is_int(value):
        if not 1 <= value <= MAX_SEEDS:
            raise ConfigurationError(f"{path}: seeds = {value}: a count from 1 to {MAX_SEEDS}")
        return list(range(value))
    if isinstance(value, list) and all(_is_int(v) for v in value):
        if not 1 <= len(value) <= MAX_SEEDS:
            raise ConfigurationError(f"{path}: {len(value)} seeds, 1 to {MAX_SEEDS} allowed")
        return list(value)
    raise ConfigurationError(f"{path}: seeds must be a count or a list of integers")


# --------------------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class SweepJob:
    """What a worker needs to train and score one (setting, seed); picklable."""

    data: str  # dataset directory, absolute (a path every worker node can read)
    setting: Setting
    seed: int
    family: str | None  # score only the test demonstrations of this family (None: all)
    rollouts: int
    threads: int


def run_job(job: SweepJob) -> dict:
    """Train ``job.setting`` with ``job.seed`` and score the test samples; the row (a dict of
    JSON types) with the checkpoint's bytes under ``"checkpoint_bytes"``.

    As ``asvdock train``: the first ``demos`` training demonstrations, split into fit and
    validation parts by the seed, the best-on-validation checkpoint kept. Then
    :func:`irl.train.sample_scores` on every test sample (of ``family``) with ``rollouts``
    rollouts and evaluation seed 0, so every row of a sweep scores the same samples.
    """
    import torch

    previous = torch.get_num_threads()  # a local engine of one worker runs jobs in-process
    torch.set_num_threads(job.threads)
    try:
        return _train_and_score(job)
    finally:
        torch.set_num_threads(previous)


def _train_and_score(job: SweepJob) -> dict:
    from irl.model import save_checkpoint
    from irl.train import EvalConfig, sample_scores, train

    config = job.setting.train_config(job.seed)
    t0 = time.perf_counter()
    fit, val = _fit_and_validation(job.data, job.setting.demos, config)
    model, info = train(fit, val, config, progress=False)
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    test = _test_samples(job.data, job.family, config.grid, config.samples)
    scores = sample_scores(model, test, EvalConfig(rollouts=job.rollouts))
    eval_s = time.perf_counter() - t1
    model.info = info | {
        "command": job.setting.command(job.seed),
        "sweep_setting": job.setting.name,
    }
    with tempfile.TemporaryDirectory() as tmp:  # the driver writes it, wherever this runs
        path = Path(tmp) / "model.pt"
        save_checkpoint(path, model)
        blob = path.read_bytes()
    return {
        "setting": job.setting.name,
        "seed": job.seed,
        "definition": job.setting.definition(),
        "options": job.setting.options(),
        "command": job.setting.command(job.seed),
        "checkpoint": job.setting.checkpoint(job.seed),
        "best_val_nll": float(info["best_val_nll"]),
        "n_fit_samples": len(fit),
        "n_val_samples": len(val),
        "train_seconds": train_s,
        "eval_seconds": eval_s,
        "means": {s: float(np.mean(scores[s])) for s in SCORES},
        "scores": {s: scores[s].tolist() for s in SCORES},
        "demo_index": test.demo_index.astype(int).tolist(),
        "checkpoint_bytes": blob,
    }


_CACHE: dict[str, tuple] = {}  # one entry per kind: the last training and test samples


def _cached(kind: str, key: tuple, build: Callable[[], Any]) -> Any:
    """``build()``, kept for the next job of this worker with the same ``key`` (the jobs of
    one sweep share their samples: features take a good part of a short training)."""
    if kind in _CACHE and _CACHE[kind][0] == key:
        return _CACHE[kind][1]
    _CACHE.pop(kind, None)  # free the old one before building the new
    value = build()
    _CACHE[kind] = (key, value)
    return value


def _fit_and_validation(data: str, demos: int | None, config) -> tuple:
    from asv.dataset import load
    from irl.samples import samples_from_demos
    from irl.train import split_by_demo

    key = (data, _mtime(data, "train"), demos, config.grid, config.samples)
    samples = _cached(
        "train",
        key,
        lambda: samples_from_demos(load(data, "train")[:demos], config.grid, config.samples),
    )
    return split_by_demo(samples, config.val_fraction, config.seed)


def _test_samples(data: str, family: str | None, grid, sample_config):
    from irl.samples import samples_from_demos

    def build():
        demos = scored_test_demos(data, family)
        return samples_from_demos(demos, grid, sample_config)

    return _cached("test", (data, _mtime(data, "test"), family, grid, sample_config), build)


def _mtime(data: str, split: str) -> int:
    return os.stat(Path(data) / f"{split}.npz").st_mtime_ns


def scored_test_demos(data: str | Path, family: str | None) -> list:
    """The test demonstrations of ``data`` (of ``family`` only when given)."""
    from asv.dataset import load

    demos = load(data, "test")
    if family is not None:
        demos = [d for d in demos if d.scenario.family == family]
        if not demos:
            raise ConfigurationError(f"{data}: no {family} demonstrations in the test split")
    return demos


# -------------------------------------------------------------------------------- store
class SweepStore:
    """``OUT/sweep.jsonl``: a header line, then one row per finished (setting, seed).

    The rules of :class:`asv.results_file.ResultsFile` (shared with the benchmark's
    ``episodes.jsonl``): other header settings are refused (another sweep: another ``--out``
    or ``--fresh``); other code moves the file aside to ``sweep.<code>.jsonl`` and the run
    starts afresh; a torn last line is dropped; a malformed row elsewhere is an error naming
    its line. A row is resumed only while its setting's definition is today's
    (``definitions``: setting name -> :meth:`Setting.definition`); rows of settings not in
    today's grid stay in the file, unused.
    """

    def __init__(
        self,
        path: Path,
        settings: dict,
        code: str,
        definitions: dict[str, str],
        fresh: bool = False,
    ) -> None:
        self.path = Path(path)
        self.definitions = definitions
        self.rows: dict[tuple[str, int], dict] = {}
        self.file = ResultsFile(
            self.path,
            magic=MAGIC,
            what="sweep results",
            schema_version=SCHEMA_VERSION,
            settings=settings,
            code=code,
            fresh=fresh,
            max_bytes=MAX_STORE_BYTES,
        )
        self.moved_stale_to = self.file.moved_stale_to
        for number, raw in self.file.rows:
            try:
                row = check_row(raw)
            except ConfigurationError as exc:
                raise self.file.malformed(number, exc) from None
            if self.definitions.get(row["setting"]) == row["definition"]:
                self.rows[(row["setting"], row["seed"])] = row  # a later row supersedes

    def append(self, row: dict) -> None:
        """Write one row and make it durable before the next result is taken."""
        check_row(row)
        self.file.append("row", row)
        self.rows[(row["setting"], row["seed"])] = row


def check_row(row: object) -> dict:
    """``row`` if it is a well-formed sweep row (types, finite scores of equal lengths), else
    a ConfigurationError saying what is wrong. Rows come from a file a user may pass in."""
    if not isinstance(row, dict):
        raise ConfigurationError("a row must be a JSON object")
    name, seed = row.get("setting"), row.get("seed")
    if not (isinstance(name, str) and SETTING_NAME.fullmatch(name)):
        raise ConfigurationError(f"setting {_short(name)} is not a setting name")
    if not (_is_int(seed) and seed >= 0):
        raise ConfigurationError(f"seed {_short(seed)} is not a seed")
    if not isinstance(row.get("definition"), str):
        raise ConfigurationError("no definition")
    index = row.get("demo_index")
    if not (isinstance(index, list) and 0 < len(index) <= MAX_SAMPLES):
        raise ConfigurationError(f"demo_index must be a list of 1 to {MAX_SAMPLES} integers")
    if not all(_is_int(i) for i in index):
        raise ConfigurationError("demo_index must hold integers")
    scores = row.get("scores")
    if not isinstance(scores, dict) or set(scores) != set(SCORES):
        raise ConfigurationError(f"scores must have exactly {', '.join(SCORES)}")
    for key in SCORES:
        values = scores[key]
        if not (isinstance(values, list) and len(values) == len(index)):
            raise ConfigurationError(f"scores.{key} must be a list as long as demo_index")
        if not all(_is_number(v) for v in values):
            raise ConfigurationError(f"scores.{key} must hold finite numbers")
    for key in ("train_seconds", "eval_seconds"):
        if not _is_number(row.get(key)):
            raise ConfigurationError(f"{key} must be a finite number")
    return row


# ---------------------------------------------------------------------------------- run
@dataclass(frozen=True)
class SweepResult:
    grid: Grid
    rows: dict  # (setting, seed) -> row, the grid's only
    ran: int  # jobs run now (the others were resumed)
    resumed: int
    wall_seconds: float  # of this run
    summary: dict  # :func:`summarise`
    moved_stale_to: Path | None


def header_settings(data: str | Path, family: str | None, rollouts: int) -> dict:
    """What every row of a sweep depends on besides its setting and seed: the dataset (by its
    seed and configuration fingerprint, so a moved copy resumes), the scored test family and
    the rollouts."""
    from asv.dataset import load_manifest

    manifest = load_manifest(data)
    return {
        "dataset_seed": manifest.get("seed"),
        "dataset_config_sha256": manifest.get("config_sha256"),
        "dataset_family": manifest.get("family"),
        "test_family": family,
        "rollouts": rollouts,
        "eval_seed": 0,
    }


def run_sweep(
    grid: Grid,
    data: str | Path,
    out: str | Path,
    engine: Any,
    code: str,
    family: str | None = None,
    rollouts: int = 20,
    threads: int = 1,
    fresh: bool = False,
    progress: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run the jobs of ``grid`` that ``OUT/sweep.jsonl`` has no row of, on ``engine``.

    Parameters
    ----------
    grid : Grid
    data : path
        Dataset directory; loaded (and so checked) here before any job starts.
    out : path
        The sweep's directory: ``sweep.jsonl``, ``models/NAME-seedS.pt``, ``table.md``.
    engine : object
        Entered already; ``engine.run(fn, jobs, on_result)`` (:mod:`benchmarks.engines`).
    code : str
        Fingerprint of the code that produces rows (:func:`benchmarks.store.code_fingerprint`).
    family : {None, "paper", "varied"}
        Score only that family's test demonstrations.
    rollouts, threads : int
        Rollouts per test sample; torch threads per job.
    fresh : bool
        Discard the stored rows.
    progress : callable, optional
        Called with one line per finished job.
    """
    from asv.atomic import atomic_write
    from asv.parallel import WorkerDied

    start = time.perf_counter()
    grid.check()
    data = os.path.abspath(data)
    from asv.dataset import load

    load(data, "train")  # checked now, not in a worker after minutes
    scored_test_demos(data, family)
    out = Path(out)
    definitions = {s.name: s.definition() for s in grid.settings}
    store = SweepStore(
        out / RESULTS_NAME, header_settings(data, family, rollouts), code, definitions, fresh
    )
    jobs = [
        SweepJob(data, setting, seed, family, rollouts, threads)
        for setting in grid.settings
        for seed in grid.seeds
        if (setting.name, seed) not in store.rows
    ]
    total = len(grid.settings) * len(grid.seeds)
    resumed = total - len(jobs)
    finished: list[int] = []

    def on_result(index: int, row: Any) -> None:
        job = jobs[index]
        if isinstance(row, WorkerDied):
            raise ConfigurationError(
                f"setting {job.setting.name} seed {job.seed}: {row.message}; the rows finished "
                "so far are kept"
            )
        blob = row.pop("checkpoint_bytes")
        atomic_write(out / job.setting.checkpoint(job.seed), lambda f: f.write(blob))
        store.append(row)
        if progress is not None:
            finished.append(index)
            progress(
                f"sweep: {job.setting.name} seed {job.seed}: trained in "
                f"{row['train_seconds']:.0f} s, scored in {row['eval_seconds']:.0f} s "
                f"({resumed + len(finished)}/{total})"
            )

    if jobs:
        engine.run(run_job, jobs, on_result)
    rows = {
        (s.name, seed): store.rows[(s.name, seed)] for s in grid.settings for seed in grid.seeds
    }
    summary = summarise(grid, rows)
    wall = time.perf_counter() - start
    text = table_text(summary)
    atomic_write(out / TABLE_NAME, lambda f: f.write(text.encode()))
    return SweepResult(grid, rows, len(jobs), resumed, wall, summary, store.moved_stale_to)


# -------------------------------------------------------------------------------- table
def t_interval(
    values: Sequence[float], level: float = LEVEL
) -> tuple[float, float | None, float | None]:
    """(mean, low, high) of ``values`` with the Student t interval of the mean; no interval
    (None, None) from a single value."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    mean = float(x.mean())
    if len(x) < 2:
        return mean, None, None
    half = float(stats.t.ppf((1 + level) / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return mean, mean - half, mean + half


def summarise(grid: Grid, rows: dict) -> dict:
    """The table: per setting and score the mean over seeds with its t interval, and per
    other setting the paired differences from the reference (other minus reference).

    Returns
    -------
    dict with ``reference``, ``seeds``, ``level``, ``settings`` (name -> ``options``,
    ``n_seeds``, per score ``{mean, low, high, per_seed}``, ``train_seconds``) and
    ``differences`` (name -> per score ``{mean, seeds: {low, high}, demos: {low, high},
    per_seed}``).
    """
    from irl.metrics import paired_difference

    table: dict[str, Any] = {
        "reference": grid.reference,
        "seeds": list(grid.seeds),
        "level": LEVEL,
        "settings": {},
        "differences": {},
    }
    for setting in grid.settings:
        own = [rows[(setting.name, s)] for s in grid.seeds]
        entry: dict[str, Any] = {"options": setting.options(), "n_seeds": len(own)}
        for score in SCORES:
            per_seed = [float(np.mean(r["scores"][score])) for r in own]
            mean, low, high = t_interval(per_seed)
            entry[score] = {"mean": mean, "low": low, "high": high, "per_seed": per_seed}
        entry["train_seconds"] = [float(r["train_seconds"]) for r in own]
        entry["eval_seconds"] = [float(r["eval_seconds"]) for r in own]
        table["settings"][setting.name] = entry
    ref = [rows[(grid.reference, s)] for s in grid.seeds]
    for setting in grid.settings:
        if setting.name == grid.reference:
            continue
        own = [rows[(setting.name, s)] for s in grid.seeds]
        for a, b in zip(own, ref, strict=True):
            if a["demo_index"] != b["demo_index"]:
                raise ConfigurationError(
                    f"setting {setting.name} seed {a['seed']} and the reference were scored on "
                    "other test samples; rerun the sweep with --fresh"
                )
        groups = np.concatenate([np.asarray(r["demo_index"]) for r in own])
        diffs: dict[str, Any] = {}
        for score in SCORES:
            per_seed = [
                float(np.mean(np.subtract(a["scores"][score], b["scores"][score])))
                for a, b in zip(own, ref, strict=True)
            ]
            mean, low, high = t_interval(per_seed)
            pooled_a = np.concatenate([r["scores"][score] for r in own])
            pooled_b = np.concatenate([r["scores"][score] for r in ref])
            demos = {"low": None, "high": None}
            if len(np.unique(groups)) >= 2:
                _, d_low, d_high = paired_difference(pooled_a, pooled_b, groups, level=LEVEL)
                demos = {"low": d_low, "high": d_high}
            diffs[score] = {
                "mean": mean,
                "seeds": {"low": low, "high": high},
                "demos": demos,
                "per_seed": per_seed,
            }
        table["differences"][setting.name] = diffs
    return table


_LABELS = {
    "nll_per_step": "NLL per step",
    "hausdorff_m": "Hausdorff (m)",
    "modified_hausdorff_m": "modified Hausdorff (m)",
}


def _cell(mean: float, low: float | None, high: float | None, signed: bool = False) -> str:
    fmt = "{:+.3f}" if signed else "{:.3f}"
    if low is None:
        return fmt.format(mean) + " (one seed)"
    return f"{fmt.format(mean)} ({fmt.format(low)} .. {fmt.format(high)})"


def table_text(summary: dict) -> str:
    """The summary as two Markdown tables: means over seeds, then paired differences."""
    seeds = summary["seeds"]
    lines = [
        f"Means over {len(seeds)} seeds ({', '.join(map(str, seeds))}) with their 95 % "
        "t interval over seeds:",
        "",
        "| setting | " + " | ".join(_LABELS[s] for s in SCORES) + " | train s (mean) |",
        "|---" * (len(SCORES) + 2) + "|",
    ]
    for name, entry in summary["settings"].items():
        cells = [_cell(entry[s]["mean"], entry[s]["low"], entry[s]["high"]) for s in SCORES]
        train_s = float(np.mean(entry["train_seconds"]))
        mark = " (reference)" if name == summary["reference"] else ""
        lines.append(f"| {name}{mark} | " + " | ".join(cells) + f" | {train_s:.0f} |")
    if summary["differences"]:
        lines += [
            "",
            f"Paired differences from {summary['reference']} (other minus reference, same seed, "
            "same test samples): mean, 95 % interval over seeds; 95 % interval over test "
            "demonstrations (cluster bootstrap, seeds pooled):",
            "",
            "| setting | " + " | ".join(_LABELS[s] for s in SCORES) + " |",
            "|---" * (len(SCORES) + 1) + "|",
        ]
        for name, diffs in summary["differences"].items():
            cells = []
            for s in SCORES:
                d = diffs[s]
                cell = _cell(d["mean"], d["seeds"]["low"], d["seeds"]["high"], signed=True)
                if d["demos"]["low"] is not None:
                    cell += f"; demos ({d['demos']['low']:+.3f} .. {d['demos']['high']:+.3f})"
                cells.append(cell)
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
