"""Expert demonstration datasets: generation, atomic files, validated loading.

Layout of a dataset directory::

    DIR/train.npz      one file per split (a zip of .npy arrays plus a JSON header)
    DIR/test.npz
    DIR/manifest.json  schema version, seed, counts by outcome, planner, parameters, wall time

Each split file holds the trajectories concatenated along time with offsets (``t``, ``eta``,
``nu``, ``tau`` the applied force, ``tau_cmd`` the force the expert commanded before the
plant's saturation, ``tau_injected`` the force noise the plant added to it (DART-style,
:class:`asv.sim.ForceNoise`; zeros when off), ``path``; and per demonstration
``noise_windows`` (start, end in s of the noisy stretches) and ``replan_t`` (times of the
expert's replans, s)), and a JSON header (``header.json`` entry) with the file's magic,
schema version, split name, the dataset's seed and configuration fingerprint
(``config_sha256``) and, per demonstration, the full scenario geometry (so a demonstration can
be used without the code that drew it), outcome, attempt and seed.

Files that cannot be mixed: :func:`generate` writes the whole dataset into a fresh hidden
directory beside ``DIR`` and renames it into place, so a kill or a full disk leaves the old
dataset (or none), never splits of two runs; :func:`load` checks each split's header against
``manifest.json`` (schema, seed, fingerprint, count) and refuses a file from another dataset.

Seeds. Demonstration ``i`` of split ``s`` uses the scenario seed
``SeedSequence([seed, SPLIT_IDS[s], i, attempt])``; ``attempt`` starts at 0 and grows only when
the planner finds no path (then the scenario is resampled and the failure counted). Work items
are independent, so the bytes of the split files do not depend on ``--workers``; zip entries
carry a fixed timestamp. Only ``manifest.json`` records wall time and the worker count.

Schema versions: 2 added ``tau_cmd`` and the seed/fingerprint check; 3 added
``tau_injected``, ``noise_windows`` and ``replan_t``. Files of an older version are refused
with a message that says what they lack and to regenerate them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import shutil
import tempfile
import time
import zipfile
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asv.atomic import atomic_write, check_output_dir, remove_stale_temporaries, temp_prefix
from asv.errors import ConfigurationError, DatasetError
from asv.expert import RrtStarPdExpert
from asv.expert_rules import RulesExpert
from asv.families import DATASET_FAMILIES, HarbourSpec, scenario_for
from asv.harbour import HarbourConfig, Scenario, scenario_from_dict, scenario_to_dict
from asv.harbour_file import spec_to_dict
from asv.parallel import WorkerDied, run_jobs
from asv.planner import PlannerConfig
from asv.rules import DEFAULT_RULES, HarbourRules, rules_to_table
from asv.sim import Episode, PlantConfig, run_episode
from asv.traffic import MAX_DRAWN_TRAFFIC, drawn_count
from asv.traffic_draw import with_traffic
from asv.vessel import CYBERSHIP_II, VesselParams

SCHEMA_VERSION = 3
#: What a file of an older schema version lacks (said when it is refused).
_OLD_SCHEMAS = {
    1: "it has no commanded force (tau_cmd) and no seed check",
    2: "it has no record of injected force noise or replans (tau_injected, noise_windows, "
    "replan_t)",
}
MAGIC = "asv-docking-demonstrations"
SPLIT_IDS = {"train": 0, "test": 1}
#: The files of a dataset directory (anything else there makes :func:`generate` refuse it).
DATASET_FILES = ("train.npz", "test.npz", "manifest.json")
_ARRAYS = ("t", "eta", "nu", "tau", "tau_cmd", "tau_injected", "path", "noise_windows", "replan_t")
_WIDTH = {
    "t": 1,
    "eta": 3,
    "nu": 3,
    "tau": 3,
    "tau_cmd": 3,
    "tau_injected": 3,
    "path": 2,
    "noise_windows": 2,
    "replan_t": 1,
    "traffic": 3 * MAX_DRAWN_TRAFFIC,  # (N+1, slots x [x, y, psi]), NaN: no vessel or gone
}
#: Arrays a split file holds only when some demonstration has them (files without traffic
#: stay byte for byte what they were).
_OPTIONAL = ("traffic",)
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class Demonstration:
    """One recorded expert run with its environment."""

    scenario: Scenario
    t: np.ndarray  # (N+1,) s
    eta: np.ndarray  # (N+1, 3) x, y (m), psi (rad)
    nu: np.ndarray  # (N+1, 3) u, v (m/s), r (rad/s)
    tau: np.ndarray  # (N, 3) applied force, N and N m (after the plant's saturation)
    path: np.ndarray  # (P, 2) RRT* path with the final approach, m
    outcome: str
    index: int  # position in the split
    attempt: int  # how many planner failures were resampled before this one
    tau_cmd: np.ndarray | None = None  # (N, 3) force the expert commanded, before saturation
    # (N, 3) force noise the plant added to tau_cmd before saturation (zeros: none injected)
    tau_injected: np.ndarray | None = None
    noise_windows: np.ndarray | None = None  # (W, 2) start, end (s) of the noisy stretches
    replan_t: np.ndarray | None = None  # (R,) s, times at which the expert replanned
    # (N+1, M, 3) every traffic vessel's pose at each step, NaN once gone; None: no traffic
    traffic: np.ndarray | None = None


#: The experts a dataset can be flown by (``asvdock generate --expert``).
EXPERTS = {"expert": RrtStarPdExpert, "expert-rules": RulesExpert}


@dataclass(frozen=True)
class GenerationConfig:
    """What ``asvdock generate`` produces."""

    n_train: int = 500
    n_test: int = 50
    seed: int = 0
    max_attempts: int = 20  # planner failures tolerated per demonstration before giving up
    harbour: HarbourConfig = dataclasses.field(default_factory=HarbourConfig)
    planner: PlannerConfig = dataclasses.field(default_factory=PlannerConfig)
    plant: PlantConfig = dataclasses.field(default_factory=PlantConfig)
    vessel: VesselParams = CYBERSHIP_II
    # Where the scenarios come from (asv.families): paper | varied | mixed, or a user's harbour
    # (a HarbourSpec, from --harbour FILE), which then wins over the family.
    family: str = "paper"
    harbour_spec: HarbourSpec | None = None
    # Who flies the demonstrations: the paper's expert, or the harbour-master expert that
    # keeps the harbour rules (asv.expert_rules); EXPERTS names both.
    expert: str = "expert"
    # The rules the harbour-master keeps (a [rules] table, asv.rules); expert-rules only.
    rules: HarbourRules = DEFAULT_RULES
    # Moving vessels drawn into every scenario (asv.traffic_draw, seeded by it), 0..3; the
    # experts see them and give way (asv.expert.GiveWayPolicy).
    traffic: int = 0

    def __post_init__(self) -> None:
        try:
            drawn_count(self.traffic)
        except ConfigurationError as exc:
            raise DatasetError(str(exc)) from None
        if self.expert not in EXPERTS:
            raise DatasetError(f"unknown expert {self.expert!r}; known: {', '.join(EXPERTS)}")
        if self.rules != DEFAULT_RULES and self.expert != "expert-rules":
            raise DatasetError("harbour rules are kept by --expert expert-rules only")
        if self.family not in DATASET_FAMILIES:
            raise DatasetError(
                f"unknown harbour family {self.family!r}; known: {', '.join(DATASET_FAMILIES)}"
            )
        if self.n_train < 0 or self.n_test < 0 or self.max_attempts < 1:
            raise DatasetError(
                f"n_train={self.n_train}, n_test={self.n_test} must be >= 0 and "
                f"max_attempts={self.max_attempts} >= 1"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DatasetError(f"seed must be an integer >= 0, got {self.seed!r}")

    def fingerprint(self) -> str:
        """SHA-256 of everything the split files' contents depend on (not the worker count)."""
        fields = dataclasses.asdict(self)
        if not self.traffic:  # datasets without traffic keep the fingerprints they had
            fields.pop("traffic")
        data = json.dumps(fields, sort_keys=True, default=str)
        return hashlib.sha256(data.encode()).hexdigest()


def scenario_seed(seed: int, split: str, index: int, attempt: int = 0) -> int:
    """The scenario seed of demonstration ``index`` of ``split`` (see the module docstring)."""
    if split not in SPLIT_IDS:
        raise DatasetError(f"unknown split {split!r}; known: {sorted(SPLIT_IDS)}")
    seq = np.random.SeedSequence([int(seed), SPLIT_IDS[split], int(index), int(attempt)])
    return int(seq.generate_state(1, dtype=np.uint32)[0])


def _record_one(job: tuple[GenerationConfig, str, int]) -> tuple[dict, list[str]]:
    """Plan and fly demonstration ``index`` of ``split``; returns it and the failed outcomes."""
    config, split, index = job
    options = {"rules": config.rules} if config.expert == "expert-rules" else {}
    expert = EXPERTS[config.expert](config.vessel, config.planner, **options)
    failures: list[str] = []
    for attempt in range(config.max_attempts):
        seed = scenario_seed(config.seed, split, index, attempt)
        scenario = scenario_for(
            config.family, seed, index, config.harbour_spec, config.harbour, config.vessel
        )
        scenario = with_traffic(scenario, config.traffic)
        episode = run_episode(scenario, expert, config.plant, config.vessel)
        if episode.outcome == "planner_failure":
            failures.append(episode.outcome)
            continue
        replans = np.array(expert.diagnostics.replan_times, dtype=float)
        return pack_episode(episode, scenario, index, attempt, replans), failures
    raise DatasetError(
        f"{split}[{index}]: the planner failed {config.max_attempts} times in a row; "
        "check the harbour and planner configuration"
    )


def pack_episode(
    episode: Episode, scenario: Scenario, index: int, attempt: int, replan_t: np.ndarray
) -> dict:
    """One demonstration as a split file's record: its meta (index, attempt, outcome, the
    scenario as a dict) and arrays (see :func:`write_dataset`)."""
    record = {
        "meta": {
            "index": index,
            "attempt": attempt,
            "outcome": episode.outcome,
            "scenario": scenario_to_dict(scenario),
        },
        "t": episode.t,
        "eta": episode.eta,
        "nu": episode.nu,
        "tau": episode.tau,
        "tau_cmd": episode.tau_cmd,
        "tau_injected": episode.tau_injected,
        "path": episode.path if episode.path is not None else np.zeros((0, 2)),
        "noise_windows": episode.noise_windows,
        "replan_t": replan_t,
    }
    if episode.traffic is not None:
        if episode.traffic.shape[1] > MAX_DRAWN_TRAFFIC:
            raise DatasetError(
                f"{episode.traffic.shape[1]} traffic vessels; a dataset holds at most "
                f"{MAX_DRAWN_TRAFFIC}"
            )
        wide = np.full((len(episode.traffic), _WIDTH["traffic"]), np.nan)
        flat = episode.traffic.reshape(len(episode.traffic), -1)
        wide[:, : flat.shape[1]] = flat
        record["traffic"] = wide
    return record


def _write_split(path: Path, split: str, records: list[dict], config: Any) -> None:
    """``config``: what the file's header records (``seed``, ``fingerprint()``)."""
    arrays: dict[str, np.ndarray] = {}
    keys = [*_ARRAYS, *(k for k in _OPTIONAL if any(k in r for r in records))]
    for key in keys:
        parts = [
            np.asarray(r[key], dtype=np.float64)
            if key in r
            else np.full((0, _WIDTH[key]), np.nan)  # a demonstration without that array
            for r in records
        ]
        lengths = np.array([len(p) for p in parts], dtype=np.int64)
        arrays[f"{key}_offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        width = _WIDTH[key]
        shape = (0,) if width == 1 else (0, width)
        arrays[key] = np.concatenate(parts) if parts else np.zeros(shape)
    header = {
        "magic": MAGIC,
        "schema_version": SCHEMA_VERSION,
        "split": split,
        "count": len(records),
        "seed": config.seed,
        "config_sha256": config.fingerprint(),
        "demonstrations": [r["meta"] for r in records],
    }

    def write(f):
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            info = zipfile.ZipInfo("header.json", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, json.dumps(header, sort_keys=True))
            for key in sorted(arrays):
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]))
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, buf.getvalue())

    atomic_write(path, write)


def generate(
    out_dir: str | Path,
    config: GenerationConfig | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict:
    """Generate the expert dataset into ``out_dir``; returns the manifest.

    Parameters
    ----------
    out_dir : path
        Directory of the dataset (``train.npz``, ``test.npz``, ``manifest.json``): new, empty,
        or an earlier dataset, which is replaced as a whole once the new one is complete.
    config : GenerationConfig, optional
    workers : int
        Worker processes; the split files are byte-identical for any value. A demonstration
        whose worker process dies is recorded again in a fresh worker (same seed, same bytes);
        a second death is a :class:`~asv.errors.DatasetError` (:func:`asv.parallel.run_jobs`).
    progress : bool
        Show a progress bar (tqdm, on stderr).

    Raises
    ------
    ConfigurationError
        ``out_dir`` cannot take a dataset (see :func:`check_dataset_dir`); checked first.
    """
    from tqdm import tqdm

    config = config or GenerationConfig()
    if workers < 1:
        raise DatasetError(f"workers must be >= 1, got {workers}")
    out = check_dataset_dir(out_dir)
    # Half-assembled datasets of runs that were killed (their pid is in the name).
    remove_stale_temporaries(out.parent, out.name)
    start = time.perf_counter()
    jobs = [(config, "train", i) for i in range(config.n_train)]
    jobs += [(config, "test", i) for i in range(config.n_test)]
    done: dict[int, tuple[dict, list[str]]] = {}
    bar = tqdm(total=len(jobs), desc="expert demonstrations", unit="demo", disable=not progress)

    def collect(index: int, result) -> None:
        # A worker that died twice on the same demonstration (its seed does not change, so a
        # second death is no accident): a dataset with a hole would shift every index.
        if isinstance(result, WorkerDied):
            _, split, i = jobs[index]
            raise DatasetError(f"{split}[{i}]: {result.message} twice while recording it")
        done[index] = result
        bar.update()

    try:
        run_jobs(_record_one, jobs, workers, collect, retries=1)
    finally:
        bar.close()
    results = [done[i] for i in range(len(jobs))]

    split_info = {}
    records_by_split = {}
    for split, n in (("train", config.n_train), ("test", config.n_test)):
        part = results[:n] if split == "train" else results[config.n_train :]
        records = [r for r, _ in part]
        outcomes = Counter(r["meta"]["outcome"] for r in records)
        failures = Counter(f for _, fails in part for f in fails)
        records_by_split[split] = records
        split_info[split] = {
            "outcomes": dict(sorted(outcomes.items())),
            "planner_failures": int(failures.get("planner_failure", 0)),
            "resampled_scenarios": int(sum(len(f) for _, f in part)),
            "docked_fraction": (outcomes.get("docked", 0) / len(records)) if records else None,
            "replans": int(sum(len(r["replan_t"]) for r in records)),
        }
    manifest = {
        "seed": config.seed,
        "config_sha256": config.fingerprint(),
        "planner": {"name": "RRTstar", "library": "ompl", **dataclasses.asdict(config.planner)},
        "vessel": dataclasses.asdict(config.vessel),
        "harbour": dataclasses.asdict(config.harbour),
        "family": config.family,
        "expert": config.expert,
        "rules": rules_to_table(config.rules) if config.expert == "expert-rules" else None,
        **({"traffic": config.traffic} if config.traffic else {}),
        "harbour_file": None if config.harbour_spec is None else spec_to_dict(config.harbour_spec),
        "plant": dataclasses.asdict(config.plant),
        "workers": workers,
        "wall_time_s": round(time.perf_counter() - start, 3),
    }
    return write_dataset(out, records_by_split, manifest, config, split_info)


def write_dataset(
    out_dir: str | Path,
    records_by_split: dict[str, list[dict]],
    manifest: dict,
    fingerprint: Any,
    split_info: dict[str, dict] | None = None,
) -> dict:
    """Write a dataset: one ``SPLIT.npz`` per split and ``manifest.json``, atomically.

    The files are assembled in a hidden folder beside ``out_dir`` and moved into place as a
    whole, so a reader sees the old dataset or the new one, never a mix; a failure removes
    the folder. Used by :func:`generate` and by the rosbag2 importer (:mod:`asv.logs`).

    Parameters
    ----------
    out_dir : path
        A new directory, an empty one or an earlier dataset (:func:`check_dataset_dir`).
    records_by_split : dict
        Split name -> records of :func:`pack_episode`, in index order.
    manifest : dict
        The manifest's keys besides ``magic``, ``schema_version`` and ``splits`` (which this
        function sets).
    fingerprint : object
        Its ``seed`` and ``fingerprint()`` go into each split file's header (a
        :class:`GenerationConfig`, or a stand-in for data that was not generated).
    split_info : dict, optional
        Split name -> more keys of the manifest's entry for that split.

    Returns
    -------
    dict
        The manifest written.
    """
    out = check_dataset_dir(out_dir)  # again: the directory may have changed during the work
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=temp_prefix(out.name), suffix=".tmp"))
    try:
        splits = {}
        for split, records in records_by_split.items():
            _write_split(tmp / f"{split}.npz", split, records, fingerprint)
            info = (split_info or {}).get(split, {})
            splits[split] = {"file": f"{split}.npz", "count": len(records), **info}
        manifest = {
            "magic": MAGIC,
            "schema_version": SCHEMA_VERSION,
            **manifest,
            "splits": splits,
        }
        atomic_write(
            tmp / "manifest.json",
            lambda f: f.write(json.dumps(manifest, indent=2, sort_keys=True).encode()),
        )
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def check_dataset_dir(out_dir: str | Path) -> Path:
    """Check, before any work, that a dataset can be written to ``out_dir``; its absolute path.

    It must be a new directory, an empty one or an earlier dataset (only
    :data:`DATASET_FILES`), whose parent can be written (the new dataset is assembled beside
    it), and not the current directory or one above it (it is replaced as a whole).

    Raises
    ------
    ConfigurationError
        With the reason and what to give instead.
    """
    out = Path(os.path.abspath(out_dir))
    check_output_dir(out, "dataset directory")
    check_output_dir(out.parent, "dataset directory's parent")
    cwd = Path.cwd()
    if out == cwd or out in cwd.parents:
        raise ConfigurationError(
            f"dataset directory {out_dir}: is the current directory or above it; a dataset "
            "directory is replaced as a whole, so name a new one (for example data/demos)"
        )
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in DATASET_FILES)
        if others:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise ConfigurationError(
                f"dataset directory {out_dir}: holds files that are not a dataset's ({shown}); "
                "give a new or empty directory, or an earlier dataset to replace"
            )
    return out


def _move_into_place(tmp: Path, out: Path) -> None:
    """Rename the complete dataset ``tmp`` to ``out``, replacing an earlier dataset there.

    Each step is a rename, so ``out`` is at every moment the old dataset, nothing, or the new
    one; the old one is deleted only when the new one is in place.
    """
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private
    if out.is_dir() and any(out.iterdir()):
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=temp_prefix(out.name), suffix=".old"))
        os.replace(out, old)  # onto the empty directory just made
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)  # a missing or empty directory


def load(directory: str | Path, split: str) -> list[Demonstration]:
    """Load the demonstrations of ``split`` from a dataset directory.

    Raises
    ------
    DatasetError
        One line naming the file: missing, truncated, corrupt, foreign, of an unknown schema
        version, from another dataset than the directory's manifest, or with inconsistent
        contents.
    """
    if split not in SPLIT_IDS:
        raise DatasetError(f"unknown split {split!r}; known: {sorted(SPLIT_IDS)}")
    path = Path(directory) / f"{split}.npz"
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    manifest = load_manifest(directory)
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "header.json" not in names:
                raise DatasetError(f"{path}: not an asv-docking dataset (no header)")
            header = json.loads(zf.read("header.json"))
            if not isinstance(header, dict) or header.get("magic") != MAGIC:
                raise DatasetError(f"{path}: not an asv-docking dataset (wrong magic)")
            _check_schema(path, header.get("schema_version"))
            _check_against_manifest(path, header, manifest, split)
            arrays = {}
            keys = [*_ARRAYS, *(k for k in _OPTIONAL if f"{k}.npy" in names)]
            for key in keys:
                for name in (key, f"{key}_offsets"):
                    if f"{name}.npy" not in names:
                        raise DatasetError(f"{path}: missing array {name!r}")
                    arrays[name] = np.lib.format.read_array(
                        io.BytesIO(zf.read(f"{name}.npy")), allow_pickle=False
                    )
    except DatasetError:
        raise
    # What a damaged zip raises: a bad CRC or directory (BadZipFile), a damaged deflate
    # stream (zlib.error), a damaged compression-method field (NotImplementedError), a cut
    # file (EOFError, OSError), damaged .npy or JSON headers (ValueError and its subclasses).
    except (
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        EOFError,
        OSError,
        ValueError,
    ) as exc:
        raise DatasetError(
            f"{path}: corrupt or truncated ({type(exc).__name__}: {exc}); regenerate it"
        ) from exc
    metas = header.get("demonstrations", [])
    if header.get("split") != split or header.get("count") != len(metas):
        raise DatasetError(f"{path}: header does not match split {split!r} or its count")
    for key in keys:
        data, offsets = arrays[key], arrays[f"{key}_offsets"]
        shape = (-1,) if _WIDTH[key] == 1 else (-1, _WIDTH[key])
        if data.ndim != len(shape) or (len(shape) == 2 and data.shape[1] != shape[1]):
            raise DatasetError(f"{path}: array {key!r} has shape {data.shape}, not {shape}")
        if (
            offsets.ndim != 1
            or len(offsets) != len(metas) + 1
            or offsets[0] != 0
            or offsets[-1] != len(data)
            or np.any(np.diff(offsets) < 0)
        ):
            raise DatasetError(f"{path}: offsets of {key!r} do not match the data")
    demos = []
    try:
        for k, meta in enumerate(metas):
            part = {
                key: arrays[key][arrays[f"{key}_offsets"][k] : arrays[f"{key}_offsets"][k + 1]]
                for key in keys
            }
            scenario = scenario_from_dict(meta["scenario"])
            part["traffic"] = _traffic_part(path, part.get("traffic"), scenario, len(part["t"]))
            demos.append(
                Demonstration(
                    scenario=scenario,
                    outcome=str(meta["outcome"]),
                    index=int(meta["index"]),
                    attempt=int(meta["attempt"]),
                    **part,
                )
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: malformed demonstration record ({exc})") from exc
    return demos


def _traffic_part(path: Path, wide: np.ndarray | None, scenario: Scenario, steps: int):
    """A demonstration's traffic poses (N+1, M, 3) from its padded rows, or None."""
    m = len(scenario.traffic)
    if not m:
        return None
    if wide is None or wide.shape != (steps, _WIDTH["traffic"]) or m > MAX_DRAWN_TRAFFIC:
        raise DatasetError(f"{path}: a demonstration's traffic poses do not match its scenario")
    return wide[:, : 3 * m].reshape(steps, m, 3)


def _check_against_manifest(path: Path, header: dict, manifest: dict, split: str) -> None:
    """Refuse a split file that is not the one the directory's manifest describes."""
    for key in ("seed", "config_sha256"):
        if header.get(key) != manifest.get(key):
            raise DatasetError(
                f"{path}: belongs to another dataset than {path.parent / 'manifest.json'} "
                f"({key} {header.get(key)!r} in the file, {manifest.get(key)!r} in the "
                "manifest); regenerate the dataset"
            )
    expected = manifest.get("splits", {}).get(split, {}).get("count")
    if header.get("count") != expected:
        raise DatasetError(
            f"{path}: holds {header.get('count')!r} demonstrations, the manifest says "
            f"{expected!r}; regenerate the dataset"
        )


def load_manifest(directory: str | Path) -> dict:
    """Read and check ``manifest.json`` of a dataset directory."""
    path = Path(directory) / "manifest.json"
    try:
        manifest = json.loads(path.read_bytes())
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: no such file (not a dataset directory?)") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("magic") != MAGIC:
        raise DatasetError(f"{path}: not an asv-docking manifest")
    _check_schema(path, manifest.get("schema_version"))
    return manifest


def _check_schema(path: Path, version: object) -> None:
    """Refuse a file of another schema version, saying what an old one lacks."""
    if version == SCHEMA_VERSION:
        return
    lacks = _OLD_SCHEMAS.get(version) if type(version) is int else None
    why = f" ({lacks})" if lacks else ""
    raise DatasetError(
        f"{path}: schema version {version!r} is not supported{why}; this code reads version "
        f"{SCHEMA_VERSION}: regenerate the dataset with asvdock generate"
    )


# Demonstrations as transitions in the Gymnasium env's layout (kept in its own module).
from asv.transitions import Transitions, to_transitions  # noqa: E402, F401
