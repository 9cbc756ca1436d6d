"""Demonstrations as a Minari dataset (``asvdock export --format minari``).

Minari (Farama's format for offline RL and imitation data) stores episodes of
``observations`` (N+1 of them: the reset observation and one after every step), ``actions``,
``rewards``, ``terminations`` and ``truncations`` (N each) and ``infos``, with the env spec of
the environment they came from, so that ``minari.load_dataset(NAME).recover_environment()``
rebuilds it. Here every episode is one expert demonstration, in the layout of
:func:`asv.transitions.to_transitions` (the env's flat observation, the commanded force
normalised by the thrust limits, the env's shaped reward), and the env spec is
``asv-docking/Dock-v0`` with the dataset's family, control period and time limit.

What the env cannot replay is said, not hidden: DART-style force noise of the generation
(``--dart-noise``) is in the recorded states but not in the env; a ``mixed`` dataset's env is
the ``varied`` family (whose observation space holds the paper harbour too), and only the
episodes whose harbour the env draws carry ``options={"scenario_seed": k}`` to reset it to
the same scenario. Datasets of a user's harbour file are refused (the env spec could only name
a file that may not exist where the dataset is loaded).

The dataset is assembled in a hidden temporary root beside the target and renamed into place,
so an interrupted export leaves no half-written dataset under the id.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asv.atomic import check_output_dir, remove_stale_temporaries, temp_prefix
from asv.errors import ConfigurationError, DatasetError
from asv.harbour import HarbourConfig
from asv.transitions import Transitions, to_transitions

#: What ``asvdock export --format`` takes.
EXPORT_FORMATS = ("minari",)
#: A Minari dataset id as this export accepts it: up to three namespace levels, a name and a
#: version (``asv-docking/mixed-v0``); ASCII letters, digits, ``_`` and ``-`` only, so that the
#: id cannot name a path outside the datasets root (no ``.``, no leading ``/``).
DATASET_ID = re.compile(r"(?:[A-Za-z0-9_-]{1,64}/){0,3}[A-Za-z0-9_-]{1,64}?-v[0-9]{1,6}")
MAX_DATASET_ID_CHARS = 200
#: Minari's own variable for the datasets root (its default: ``~/.minari/datasets``).
ROOT_VARIABLE = "MINARI_DATASETS_PATH"
#: The family of the env spec of each dataset family (a mixed dataset: the varied env, whose
#: observation space also holds the paper harbour's basin).
ENV_FAMILY = {"paper": "paper", "varied": "varied", "mixed": "varied"}


@dataclass(frozen=True)
class MinariExport:
    """What :func:`export_minari` wrote."""

    dataset_id: str
    path: Path  # ROOT/DATASET_ID, the dataset's directory
    episodes: int
    steps: int
    env_kwargs: dict  # the gym.make options of the env spec
    replayable_episodes: int  # episodes with options={"scenario_seed": k}


def check_dataset_id(name: str) -> str:
    """``name`` if it is a dataset id of :data:`DATASET_ID`, else a one-line error."""
    if len(name) > MAX_DATASET_ID_CHARS or not DATASET_ID.fullmatch(name):
        shown = name if len(name) <= 60 else name[:57] + "..."
        raise ConfigurationError(
            f"--out {shown!r}: not a Minari dataset id; give [NAMESPACE/]NAME-vVERSION with "
            "letters, digits, '_' and '-' (for example asv-docking/mixed-v0)"
        )
    return name


def datasets_root(root: str | Path | None = None) -> Path:
    """The Minari datasets root: ``root``, else ``$MINARI_DATASETS_PATH``, else Minari's
    default ``~/.minari/datasets`` (absolute)."""
    if root is None:
        root = os.environ.get(ROOT_VARIABLE) or Path.home() / ".minari" / "datasets"
    return Path(os.path.abspath(root))


def check_export_target(dataset_id: str, root: str | Path | None = None) -> Path:
    """Check, before any work, that ``dataset_id`` can be written under the root; its path.

    Raises
    ------
    ConfigurationError
        A malformed id, a root that cannot be written, or a dataset already there (Minari
        datasets are never overwritten: give a new version).
    """
    check_dataset_id(dataset_id)
    base = datasets_root(root)
    check_output_dir(base, "Minari datasets root")
    target = base / dataset_id
    check_output_dir(target.parent, "Minari dataset namespace")  # no file in the way
    if target.exists() or target.is_symlink():
        raise ConfigurationError(
            f"Minari dataset {dataset_id} already exists at {target}; datasets are not "
            "overwritten: give another name or version (-v1, -v2, ...)"
        )
    return target


def env_kwargs(manifest: dict) -> dict[str, Any]:
    """The ``gym.make("asv-docking/Dock-v0", **kwargs)`` options of a dataset's manifest.

    Raises
    ------
    DatasetError
        A dataset of a user's harbour file or of a paper layout other than the paper's own,
        which the env spec cannot name.
    """
    if manifest.get("harbour_file") is not None:
        raise DatasetError(
            "a dataset of a user's harbour file (asvdock generate --harbour) cannot be exported "
            "to Minari: its env spec would name a file the loader may not have"
        )
    family = manifest.get("family")
    if family not in ENV_FAMILY:
        raise DatasetError(f"dataset family {family!r:.40}: not one of {', '.join(ENV_FAMILY)}")
    harbour = manifest.get("harbour")
    if harbour is not None and harbour != _plain(dataclasses.asdict(HarbourConfig())):
        raise DatasetError(
            "the dataset's paper harbour layout is not the default one, which the env spec "
            "cannot name; export a dataset of the default layout"
        )
    plant = manifest.get("plant")
    if not isinstance(plant, dict):
        raise DatasetError("the dataset manifest has no plant settings")
    kwargs: dict[str, Any] = {"family": ENV_FAMILY[family]}
    for key in ("dt", "max_time", "thrust_time_constant"):
        value = plant.get(key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DatasetError(f"the dataset manifest's plant {key} is not a number: {value!r:.40}")
        kwargs[key] = float(value)
    return kwargs


def _plain(value: Any) -> Any:
    """``value`` as JSON gives it back (tuples as lists), for comparing with a manifest."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def episode_buffers(demos: Sequence[Any], transitions: Transitions, env_family: str) -> list:
    """One ``minari.data_collector.EpisodeBuffer`` per demonstration with steps.

    ``observations`` are the transitions' ``obs`` of the episode and its last ``next_obs``
    (N+1, 9); ``actions`` (N, 3) float32, the env's action dtype; ``infos`` as the env's
    (``t``, ``scenario_seed``, ``outcome``, ``distance_m``, ``heading_error_rad``,
    ``tau_applied``), N+1 entries each, the first that of the reset.
    """
    from minari.data_collector import EpisodeBuffer

    buffers = []
    ids = transitions.episode_ids
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], len(ids)]
    for number, (lo, hi) in enumerate(zip(starts, ends, strict=True)):
        demo = demos[int(ids[lo])]
        observations = np.vstack([transitions.obs[lo:hi], transitions.next_obs[hi - 1 : hi]])
        scenario = demo.scenario
        errors = np.array([scenario.target_errors(o[:3]) for o in observations])
        outcome = [str(info["outcome"]) for info in transitions.infos[lo:hi]]
        applied = np.asarray(demo.tau, dtype=float)[: hi - lo]
        infos = {
            "t": np.asarray(demo.t, dtype=float)[: hi - lo + 1],
            "scenario_seed": np.full(hi - lo + 1, scenario.seed, dtype=np.int64),
            "outcome": ["", *outcome],
            "distance_m": errors[:, 0],
            "heading_error_rad": errors[:, 1],
            "tau_applied": np.vstack([np.zeros((1, 3)), applied]),
        }
        replayable = scenario.family == env_family
        buffers.append(
            EpisodeBuffer(
                id=number,
                options={"scenario_seed": int(scenario.seed)} if replayable else None,
                observations=observations,
                actions=transitions.acts[lo:hi].astype(np.float32),
                rewards=transitions.rewards[lo:hi].tolist(),
                terminations=transitions.terminations[lo:hi].tolist(),
                truncations=transitions.truncations[lo:hi].tolist(),
                infos=infos,
            )
        )
    return buffers


def _check_in_space(observations: np.ndarray, space: Any, where: str) -> None:
    """Refuse observations outside the env's observation space (a target outside its basin)."""
    low, high = space.low, space.high
    outside = ~((observations >= low) & (observations <= high))
    if outside.any():
        row, col = np.argwhere(outside)[0]
        raise DatasetError(
            f"{where}: observation {row} component {col} = {observations[row, col]:g} lies "
            f"outside the env's observation space [{low[col]:g}, {high[col]:g}]"
        )


@contextlib.contextmanager
def _minari_root(path: Path) -> Iterator[None]:
    """Point Minari at ``path`` for the block (it reads :data:`ROOT_VARIABLE` on each call)."""
    previous = os.environ.get(ROOT_VARIABLE)
    os.environ[ROOT_VARIABLE] = str(path)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(ROOT_VARIABLE, None)
        else:
            os.environ[ROOT_VARIABLE] = previous


def export_minari(
    data_dir: str | Path,
    dataset_id: str,
    root: str | Path | None = None,
    split: str = "train",
) -> MinariExport:
    """Write the demonstrations of ``split`` as the Minari dataset ``dataset_id``.

    Parameters
    ----------
    data_dir : path
        Dataset directory (``asvdock generate``), checked as :func:`asv.dataset.load` does.
    dataset_id : str
        Minari id, ``[NAMESPACE/]NAME-vVERSION`` (:data:`DATASET_ID`); must be new.
    root : path, optional
        Minari datasets root (:func:`datasets_root`: default ``$MINARI_DATASETS_PATH`` or
        ``~/.minari/datasets``); the dataset lands in ``root/dataset_id``.
    split : {"train", "test"}

    Returns
    -------
    MinariExport

    Raises
    ------
    ConfigurationError
        A bad id or root, or a dataset of that id already there.
    DatasetError
        A dataset directory that does not load, one the env spec cannot name, or no steps.
    """
    import gymnasium as gym
    import minari

    import asv.envs  # noqa: F401 - registers asv-docking/Dock-v0
    from asv.dataset import load, load_manifest

    target = check_export_target(dataset_id, root)  # before the dataset is read
    manifest = load_manifest(data_dir)
    kwargs = env_kwargs(manifest)
    demos = load(data_dir, split)
    transitions = to_transitions(demos)  # raises when no demonstration has a step
    env = gym.make(asv.envs.ENV_ID, **kwargs)
    try:
        _check_in_space(transitions.obs, env.observation_space, f"{data_dir} ({split})")
        _check_in_space(transitions.next_obs, env.observation_space, f"{data_dir} ({split})")
        buffers = episode_buffers(demos, transitions, kwargs["family"])
        base = datasets_root(root)
        base.mkdir(parents=True, exist_ok=True)
        flat = dataset_id.replace("/", "_")
        remove_stale_temporaries(base, flat)
        tmp = Path(tempfile.mkdtemp(dir=base, prefix=temp_prefix(flat), suffix=".tmp"))
        try:
            with _minari_root(tmp), warnings.catch_warnings():
                # Minari warns about every metadata field left empty (author, e-mail, code
                # link, an evaluation env): none of them is known here.
                warnings.filterwarnings("ignore", category=UserWarning, module="minari")
                minari.create_dataset_from_buffers(
                    dataset_id=dataset_id,
                    buffer=buffers,
                    env=env.spec,
                    algorithm_name="RRT*+PD expert (asv-docking)",
                    description=_description(manifest, split),
                    requirements=["asv-docking"],
                )
            _move_into_place(tmp, base, dataset_id)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    finally:
        env.close()
    return MinariExport(
        dataset_id=dataset_id,
        path=target,
        episodes=len(buffers),
        steps=len(transitions),
        env_kwargs=kwargs,
        replayable_episodes=sum(b.options is not None for b in buffers),
    )


def _move_into_place(tmp: Path, base: Path, dataset_id: str) -> None:
    """Rename ``tmp/dataset_id`` to ``base/dataset_id``; namespace metadata Minari wrote in
    ``tmp`` goes beside it where ``base`` has none yet."""
    target = base / dataset_id
    if target.exists():  # appeared during the export
        raise ConfigurationError(f"Minari dataset {dataset_id} appeared at {target} meanwhile")
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp / dataset_id, target)
    for meta in tmp.rglob("namespace_metadata.json"):
        final = base / meta.relative_to(tmp)
        if not final.exists():
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(meta, final)


def _description(manifest: dict, split: str) -> str:
    count = manifest.get("splits", {}).get(split, {}).get("count")
    iterations = manifest.get("planner", {}).get("iterations")
    return (
        f"asv-docking expert demonstrations (RRT* with {iterations} "
        f"iterations + PD tracking), {split} split of {count}, family {manifest.get('family')}, "
        f"dataset seed {manifest.get('seed')}. Observations "
        "[x, y, psi, u, v, r, x_t, y_t, psi_t] (m, rad, m/s, rad/s); actions tau_cmd / "
        "tau_max clipped to [-1, 1]; rewards the env's shaped reward."
    )
