"""A sample log the project makes itself: expert demonstrations written as rosbag2.

No real docking log can be shipped, so :func:`write_sample_log` records expert demonstrations
(:func:`asv.dataset.generate`, in a harbour file) and writes each one as a rosbag2 the way a
vessel's logger would (:class:`LoggerModel`):

* ``nav_msgs/msg/Odometry`` on ``/odom`` at ``odometry_per_step`` messages per control period
  (20 Hz by default), in ROS's frames (REP 103/105: ``odom`` ENU, ``base_link`` FLU, the
  heading as a quaternion; :mod:`asv.logs.frames`), placed in the harbour by ``frame``. The
  states between two control instants are the vessel model integrated over the part of the
  step with the force of the step (for the default two per step, exactly the plant's own RK4
  sub-step in calm water);
* ``geometry_msgs/msg/WrenchStamped`` on ``/cmd_wrench``: the expert's commanded force once per
  control period;
* what a logger adds: Gaussian noise on the odometry (position, heading, velocity, yaw rate;
  the covariances say how much), each message dropped with probability ``drop``, header stamps
  jittered uniformly by up to ``jitter_s`` around the true time, the receive time a further
  ``latency_s`` later, and ``tail_s`` seconds after the docking with the thrusters idle (a
  recorder runs until someone stops it).

All randomness flows from ``seed`` (one stream per demonstration), so the same command writes
the same messages. The layout of ``OUT``::

    OUT/harbour.toml     the harbour (import it with --harbour OUT/harbour.toml)
    OUT/expert/          the demonstrations as recorded (a dataset: the ground truth)
    OUT/bags/demo_0000/  one rosbag2 per demonstration: metadata.yaml + demo_0000.mcap
    OUT/sample.json      the logger's settings and, per bag, its source and message counts

The training split comes first (``demo_0000`` ... ``demo_{n_train-1}``), then the test split,
so ``asvdock import OUT/bags/* --n-test N_TEST`` puts the test demonstrations in the test split.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv.errors import ConfigurationError
from asv.logs.frames import LogFrame
from asv.logs.rosbag_io import STORAGES, LogTopics, OdometryMessage, WrenchMessage, write_log
from asv.vessel import CYBERSHIP_II, VesselParams, vessel_model

#: The sample log's harbour: the paper's layout with four bays taken, the vessel starting at
#: rest anywhere along the rows of bays (as in the paper's scenarios).
SAMPLE_HARBOUR = """\
# The sample log's harbour (asvdock sample-log): the paper's layout, eight 3 m x 3 m bays on an
# 8 m waterway, bays 1, 2, 4 and 7 taken by moored vessels (north row 0-3 west to east, south
# row 4-7). Keys: docs/harbours.md; units m; world frame x east, y north.
name = "sample-harbour"
occupied = [1, 2, 4, 7]

[spawn]          # anywhere along the rows of bays, at rest
x = [1.0, 13.0]
y = [-2.5, 2.5]
"""
#: The entries of a sample log directory (anything else there makes the command refuse it).
SAMPLE_ENTRIES = ("harbour.toml", "expert", "bags", "sample.json")
#: 2026-06-01 08:00:00 UTC in ns: the first bag's start; each next one starts 10 min later.
START_NS = 1_780_300_800 * 1_000_000_000
BAG_SPACING_NS = 600 * 1_000_000_000
_STREAM = 25  # the logger's random stream (after the seed and the demonstration's number)


@dataclass(frozen=True)
class LoggerModel:
    """What a vessel's logger does to a trajectory (SI units; see the module docstring)."""

    odometry_per_step: int = 2  # odometry messages per control period (dt 0.1 s: 20 Hz)
    position_std: float = 0.01  # m
    heading_std: float = 0.005  # rad
    velocity_std: float = 0.005  # m/s, u and v
    yaw_rate_std: float = 0.005  # rad/s
    drop: float = 0.05  # probability that a message is lost
    jitter_s: float = 0.02  # header stamps uniform in [-jitter, jitter] around the true time
    latency_s: tuple[float, float] = (0.001, 0.005)  # receive time after the header stamp
    tail_s: float = 5.0  # logged after the docking, thrusters idle
    frame: LogFrame = field(default_factory=LogFrame)
    topics: LogTopics = field(default_factory=LogTopics)
    storage: str = "mcap"

    def __post_init__(self) -> None:
        if not (isinstance(self.odometry_per_step, int) and 1 <= self.odometry_per_step <= 20):
            raise ConfigurationError(
                f"odometry_per_step must be an integer 1-20, got {self.odometry_per_step!r}"
            )
        for name in ("position_std", "heading_std", "velocity_std", "yaw_rate_std", "tail_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 100):
                raise ConfigurationError(f"LoggerModel.{name} must be in [0, 100], got {value!r}")
        if not 0 <= self.drop < 1:
            raise ConfigurationError(f"LoggerModel.drop must be in [0, 1), got {self.drop!r}")
        lo, hi = self.latency_s
        if not (0 <= self.jitter_s <= 1 and 0 <= lo <= hi <= 1):
            raise ConfigurationError(
                f"jitter_s and latency_s must lie in [0, 1] s, got {self.jitter_s}, "
                f"{self.latency_s}"
            )
        if self.storage not in STORAGES:
            raise ConfigurationError(f"storage {self.storage!r}; known: {', '.join(STORAGES)}")

    @classmethod
    def clean(cls, **changes) -> LoggerModel:
        """A perfect logger: no noise, no loss, no jitter, no latency, no tail."""
        zero = dict(position_std=0.0, heading_std=0.0, velocity_std=0.0, yaw_rate_std=0.0)
        base = dict(drop=0.0, jitter_s=0.0, latency_s=(0.0, 0.0), tail_s=0.0, **zero)
        return cls(**{**base, **changes})

    @property
    def noise_std(self) -> np.ndarray:
        """Std (6,) of x, y, psi, u, v, r."""
        p, h, v, r = self.position_std, self.heading_std, self.velocity_std, self.yaw_rate_std
        return np.array([p, p, h, v, v, r])


def logged_trajectory(
    demo, logger: LoggerModel, dt: float, vessel: VesselParams = CYBERSHIP_II
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The true states at the odometry's rate and the commands at the control rate.

    Returns
    -------
    t_odo : (M,) s
    states : (M, 6) x, y, psi, u, v, r (project frames)
    t_cmd : (N,) s, the control instants
    tau_cmd : (N, 3) N, N, N m, the commands (zeros over the idle tail)
    """
    model = vessel_model(vessel)
    m = logger.odometry_per_step
    eta, nu = np.asarray(demo.eta, dtype=float), np.asarray(demo.nu, dtype=float)
    x = np.column_stack([eta, nu])
    tau = np.asarray(demo.tau, dtype=float).reshape(-1, 3)
    cmd = np.asarray(demo.tau_cmd if demo.tau_cmd is not None else demo.tau).reshape(-1, 3)
    n_tail = int(round(logger.tail_s / dt))
    # Idle after docking: the vessel coasts with no force (the model in calm water).
    for _ in range(n_tail):
        x = np.vstack([x, model.step(x[-1], np.zeros(3), dt, substeps=2)])
    tau = np.vstack([tau, np.zeros((n_tail, 3))])
    cmd = np.vstack([cmd, np.zeros((n_tail, 3))])
    states = [x[0]]
    for k in range(len(tau)):
        s = x[k]
        for _ in range(m - 1):  # the states inside step k, from the state at its start
            s = model.step(s, tau[k], dt / m, substeps=max(1, round(2 / m)))
            states.append(s)
        states.append(x[k + 1])
    t_odo = np.arange(len(states)) * (dt / m)
    return t_odo, np.array(states), dt * np.arange(len(cmd)), cmd


def export_demonstration(
    demo,
    path: str | Path,
    logger: LoggerModel,
    rng: np.random.Generator,
    start_ns: int = START_NS,
    dt: float = 0.1,
) -> dict:
    """Write one demonstration as the rosbag2 directory ``path`` (which must not exist).

    Returns what was written: ``start_ns`` (the true time of the demonstration's t = 0),
    odometry and wrench messages written and dropped.
    """
    t_odo, states, t_cmd, cmd = logged_trajectory(demo, logger, dt)
    noisy = states + rng.normal(0.0, 1.0, states.shape) * logger.noise_std
    pose = logger.frame.world_to_log(noisy[:, :3])
    twist = logger.frame.project_to_body(noisy[:, 3:])
    wrench = logger.frame.project_to_body(cmd)
    odo_stamps = _stamps(t_odo, logger, rng, start_ns)
    cmd_stamps = _stamps(t_cmd, logger, rng, start_ns)
    keep_odo = rng.uniform(size=len(t_odo)) >= logger.drop
    keep_cmd = rng.uniform(size=len(t_cmd)) >= logger.drop
    odometry = [
        OdometryMessage(int(log), int(head), *map(float, p), *map(float, v))
        for log, head, p, v, keep in zip(*odo_stamps, pose, twist, keep_odo, strict=True)
        if keep
    ]
    commands = [
        WrenchMessage(int(log), int(head), *map(float, w))
        for log, head, w, keep in zip(*cmd_stamps, wrench, keep_cmd, strict=True)
        if keep
    ]
    write_log(path, odometry, commands, logger.topics, logger.storage)
    return {
        "start_ns": int(start_ns),
        "odometry": len(odometry),
        "odometry_dropped": int((~keep_odo).sum()),
        "wrench": len(commands),
        "wrench_dropped": int((~keep_cmd).sum()),
    }


def _stamps(t: np.ndarray, logger: LoggerModel, rng, start_ns: int):
    """Receive and header stamps (ns) of messages whose true times are ``t`` (s)."""
    jitter = rng.uniform(-logger.jitter_s, logger.jitter_s, len(t)) if logger.jitter_s else 0.0
    header = start_ns + np.round((t + jitter) * 1e9).astype(np.int64)
    latency = rng.uniform(*logger.latency_s, len(t))
    return header + np.round(latency * 1e9).astype(np.int64), header


def check_sample_dir(out: str | Path) -> Path:
    """Check, before any work, that ``out`` can take a sample log: new, empty or an earlier
    sample log (only :data:`SAMPLE_ENTRIES`), in a writable parent."""
    from asv.atomic import check_output_dir  # noqa: PLC0415

    out = Path(os.path.abspath(out))
    check_output_dir(out, "--out")
    check_output_dir(out.parent, "--out's parent")
    if out == Path.cwd() or out in Path.cwd().parents:
        raise ConfigurationError(f"--out {out}: is the current directory or above it")
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in SAMPLE_ENTRIES)
        if others:
            raise ConfigurationError(
                f"--out {out}: holds files that are not a sample log's ({', '.join(others[:3])}); "
                "give a new or empty directory"
            )
    return out


def write_sample_log(
    out: str | Path,
    n_train: int = 200,
    n_test: int = 20,
    seed: int = 0,
    harbour_text: str = SAMPLE_HARBOUR,
    logger: LoggerModel | None = None,
    workers: int = 1,
    progress: bool = False,
    data: str | Path | None = None,
    max_time: float | None = None,
) -> dict:
    """Record (or take from ``data``) expert demonstrations and write them as bags in ``out``.

    Parameters
    ----------
    out : path
        New, empty or an earlier sample log; replaced as a whole once the new one is complete.
    n_train, n_test : int
        Demonstrations of each split to record (ignored with ``data``).
    seed : int
        The dataset's seed and the logger's.
    harbour_text : str
        The harbour file's text (TOML, :mod:`asv.harbour_file`), written as ``harbour.toml``.
    logger : LoggerModel, optional
    workers : int
        Processes recording the demonstrations.
    data : path, optional
        An existing dataset to write as bags instead of recording one (it is copied to
        ``expert/``; its harbour should be ``harbour_text``'s).
    max_time : float, optional
        Episode time limit, s (default: the harbour's, 300 s).

    Returns
    -------
    dict
        The contents of ``sample.json``.
    """
    from asv.atomic import atomic_write, temp_prefix  # noqa: PLC0415
    from asv.dataset import GenerationConfig, _move_into_place, generate, load  # noqa: PLC0415
    from asv.families import episode_time_limit  # noqa: PLC0415
    from asv.harbour_file import harbour_from_data  # noqa: PLC0415
    from asv.sim import PlantConfig  # noqa: PLC0415
    from asv.untrusted import parse_toml  # noqa: PLC0415

    logger = logger or LoggerModel()
    out = check_sample_dir(out)
    spec = harbour_from_data(parse_toml(harbour_text, "harbour"), "harbour", "sample-harbour")
    if data is not None:
        demos = load(data, "train") + load(data, "test")
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=temp_prefix(out.name), suffix=".tmp"))
    try:
        (tmp / "harbour.toml").write_text(harbour_text)
        if data is None:
            limit = episode_time_limit("paper", spec) if max_time is None else max_time
            config = GenerationConfig(
                n_train=n_train,
                n_test=n_test,
                seed=seed,
                harbour_spec=spec,
                plant=PlantConfig(max_time=limit),
            )
            generate(tmp / "expert", config, workers=workers, progress=progress)
            demos = load(tmp / "expert", "train") + load(tmp / "expert", "test")
        else:
            shutil.copytree(data, tmp / "expert")
        n_train_written = len(load(tmp / "expert", "train"))
        bags = []
        (tmp / "bags").mkdir()
        for k, demo in enumerate(demos):
            name = f"demo_{k:04d}"
            rng = np.random.default_rng((seed, k, _STREAM))
            start = START_NS + k * BAG_SPACING_NS
            info = export_demonstration(demo, tmp / "bags" / name, logger, rng, start)
            split = "train" if k < n_train_written else "test"
            index = k if split == "train" else k - n_train_written
            bags.append({"bag": f"bags/{name}", "split": split, "index": index, **info})
        sample = {
            "seed": seed,
            "logger": json.loads(json.dumps(dataclasses.asdict(logger))),
            "harbour": spec.name,
            "bags": bags,
            "n_train": n_train_written,
            "n_test": len(demos) - n_train_written,
        }
        text = json.dumps(sample, indent=2, sort_keys=True) + "\n"
        atomic_write(tmp / "sample.json", lambda f: f.write(text.encode()))
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sample
