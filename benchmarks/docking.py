"""The closed-loop docking benchmark: every controller on the same scenarios, plant and disturbance.

Scenarios are those of the expert dataset's split, rebuilt from the seed
(``make_scenario(scenario_seed(seed, split, i))``), so no dataset file is needed. The unit of
work is one episode, (scenario, controller):

1. the expert (RRT*+PD) runs first on every scenario: its trajectory is the reference of the
   similarity metrics and its planned path the oracle's warm start;
2. then the oracle (:mod:`benchmarks.oracle`) and every other controller.

Each finished episode is appended to ``OUT/episodes.jsonl`` at once (one JSON object per line,
flushed and fsynced), after a header line with the settings that determine the results; a
rerun with the same settings skips the episodes already there, so an interrupted run resumes
where it stopped (``fresh=True`` starts over). Episodes run in worker processes ('spawn'
context, results taken in order), each built from its job alone, so any worker count gives the
same results; only wall-time fields differ (:data:`TIMING_FIELDS`). An episode that raises
outside the simulator (which already turns controller errors into outcomes) is recorded as
``runner_error`` with its message, and the run goes on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv.errors import ConfigurationError
from benchmarks import metrics
from benchmarks.oracle import OracleConfig
from benchmarks.settings import DEFAULT_CONTROLLERS, DISTURBANCES  # noqa: F401 (re-exported)

SCHEMA_VERSION = 1
MAGIC = "asv-docking-benchmark"
EXPERT = "expert"
ORACLE = "oracle"

#: Outcome of a row -> status category used for the rates. Rows add two outcomes to the
#: simulator's: ``oracle_failed`` (the oracle's OCP did not converge) and ``runner_error``
#: (the episode raised outside the simulator).
STATUS_OF_OUTCOME = {
    "docked": "docked",
    "collision": "collision",
    "timeout": "timeout",
    "planner_failure": "error",
    "solver_failure": "error",
    "controller_error": "error",
    "invalid_state": "error",
    "oracle_failed": "error",
    "runner_error": "error",
}

#: Fields measured with a wall clock: they vary between runs and worker counts, so they are
#: left out when comparing results for determinism.
TIMING_FIELDS = (
    "reset_s",
    "ocp_solve_s",
    "step_ms_median",
    "step_ms_p95",
    "step_ms_max",
    "solve_ms_median",
    "solve_ms_p95",
    "solve_ms_max",
    "wall_s",
    "step_ms",
    "solve_ms",
)

#: Array fields kept in episodes.jsonl but not in the CSV or the summary's rows.
ARRAY_FIELDS = ("trace", "path", "step_ms", "solve_ms")


@dataclass(frozen=True)
class BenchConfig:
    """What a benchmark run measures. Fields in :meth:`result_settings` determine results."""

    scenarios: int = 10  # the first N scenarios of the split
    seed: int = 0  # dataset seed the scenarios are rebuilt from
    split: str = "test"
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS  # besides the expert (always run)
    oracle: bool = True  # run the oracle row
    disturbance: str = "calm"  # a preset of asv.sim.Disturbance.named
    model: str | None = None  # reward checkpoint for learned controllers; None: shipped model
    max_time: float = 150.0  # s, episode time limit
    dt: float = 0.1  # s, control period
    sample_dt: float = 0.5  # s, trajectory sampling for similarity metrics and stored traces
    providers: tuple[str, ...] = ()  # extra modules that register controllers (imported first)
    oracle_config: OracleConfig = field(default_factory=OracleConfig)

    def __post_init__(self) -> None:
        from asv.dataset import SPLIT_IDS

        if self.scenarios < 1:
            raise ConfigurationError(f"--scenarios must be >= 1, got {self.scenarios}")
        if self.split not in SPLIT_IDS:
            raise ConfigurationError(f"unknown split {self.split!r}; known: {sorted(SPLIT_IDS)}")
        if self.disturbance not in DISTURBANCES:
            raise ConfigurationError(
                f"unknown disturbance {self.disturbance!r}; known: {', '.join(DISTURBANCES)}"
            )
        for name in ("max_time", "dt", "sample_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be positive, got {value}")
        if self.sample_dt < self.dt:
            raise ConfigurationError(f"sample_dt {self.sample_dt} must be >= dt {self.dt}")
        bad = [c for c in self.controllers if c in (EXPERT, ORACLE) or not c]
        if bad or len(set(self.controllers)) != len(self.controllers):
            raise ConfigurationError(
                f"controllers {list(self.controllers)} must be distinct names other than "
                f"{EXPERT!r} and {ORACLE!r} (those two rows are set by the runner)"
            )

    @property
    def rows(self) -> tuple[str, ...]:
        """Controllers in table order: expert, oracle (when on), then the others."""
        return (EXPERT, *((ORACLE,) if self.oracle else ()), *self.controllers)

    def result_settings(self) -> dict:
        """The settings an episode's result depends on (checked before resuming)."""
        return {
            "seed": self.seed,
            "split": self.split,
            "disturbance": self.disturbance,
            "model": self.model,
            "max_time": self.max_time,
            "dt": self.dt,
            "sample_dt": self.sample_dt,
            "oracle_config": json.loads(json.dumps(dataclasses.asdict(self.oracle_config))),
        }


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """One row of the benchmark: an episode of one controller on one scenario (SI units)."""

    scenario: int  # index in the split
    controller: str
    scenario_seed: int
    goal_bay: int
    outcome: str  # asv.sim outcome, or oracle_failed / runner_error
    status: str  # docked / collision / timeout / error
    message: str  # why an error outcome happened
    n_steps: int  # control steps run
    duration_s: float  # episode length, s
    time_to_dock_s: float | None  # duration when docked, else None
    path_length_m: float | None  # length of the executed xy trajectory
    energy: float | None  # integral of |tau|^2 dt of the applied force, N^2 s
    final_pos_err_m: float | None  # final distance of the hull centre to the docking target
    final_heading_err_deg: float | None  # final |heading - target heading|, degrees
    min_clearance_m: float | None  # least footprint-to-obstacle distance over the episode
    solver_failures: int  # steps whose diagnostics flag a solver failure
    frechet_to_expert_m: float | None  # discrete Frechet distance to the expert's trajectory
    dtw_to_expert_m: float | None  # mean matched distance on the DTW path to the expert's
    ocp_time_s: float | None = None  # oracle only: duration of the OCP solution, s
    ocp_iterations: int | None = None  # oracle only: IPOPT iterations
    ocp_status: str | None = None  # oracle only: IPOPT return status
    # Wall-clock fields (TIMING_FIELDS): compute per step in ms, reset (planning, solver
    # build, OCP solve) in s. solve_ms is the controller's reported 'solve_ms' diagnostic when
    # it has one, else the act() time (step_ms).
    reset_s: float = 0.0
    ocp_solve_s: float | None = None
    step_ms_median: float | None = None
    step_ms_p95: float | None = None
    step_ms_max: float | None = None
    solve_ms_median: float | None = None
    solve_ms_p95: float | None = None
    solve_ms_max: float | None = None
    wall_s: float = 0.0
    # Arrays (episodes.jsonl only).
    trace: np.ndarray | None = None  # (M, 4) t s, x m, y m, psi rad every sample_dt
    path: np.ndarray | None = None  # (P, 2) the controller's planned path, m
    step_ms: np.ndarray | None = None  # (N,) act() wall time per step, ms
    solve_ms: np.ndarray | None = None  # (N,) reported 'solve_ms' per step; None when absent

    @property
    def key(self) -> tuple[int, str]:
        return self.scenario, self.controller

    def to_dict(self) -> dict:
        """JSON-ready dict: arrays as lists, non-finite floats as None."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                # Timings to 0.1 us: finer digits are noise and would triple the file.
                timing = f.name in ("step_ms", "solve_ms")
                value = np.round(value, 4).tolist() if timing else value.tolist()
            elif isinstance(value, float) and not math.isfinite(value):
                value = None
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict) -> EpisodeRecord:
        names = {f.name for f in dataclasses.fields(cls)}
        missing = names - set(data) - {f.name for f in dataclasses.fields(cls) if _has_default(f)}
        if missing:
            raise ConfigurationError(f"episode row lacks {sorted(missing)}")
        values = {k: v for k, v in data.items() if k in names}
        for name in ARRAY_FIELDS:
            if values.get(name) is not None:
                values[name] = np.asarray(values[name], dtype=float)
        return cls(**values)

    def scalars(self) -> dict:
        """The row without its arrays (CSV and summary)."""
        data = self.to_dict()
        return {k: v for k, v in data.items() if k not in ARRAY_FIELDS}


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def comparable(record: EpisodeRecord) -> dict:
    """The row without wall-clock fields: equal for equal settings, whatever the worker count."""
    return {k: v for k, v in record.to_dict().items() if k not in TIMING_FIELDS}


# --------------------------------------------------------------------------------- episodes
@dataclass(frozen=True, eq=False)
class EpisodeJob:
    """Everything a worker needs to run one episode."""

    config: BenchConfig
    scenario: int
    controller: str
    expert_trace: np.ndarray | None = None  # (M, 4) expert's sampled trajectory
    expert_path: np.ndarray | None = None  # (P, 2) expert's planned path


def scenario_of(config: BenchConfig, index: int):
    """Scenario ``index`` of the configured split (the dataset's, attempt 0)."""
    from asv.dataset import scenario_seed
    from asv.harbour import make_scenario

    return make_scenario(scenario_seed(config.seed, config.split, index))


def plant_of(config: BenchConfig, scenario):
    """The plant of every episode on ``scenario``: the disturbance is seeded by the scenario,
    so every controller meets the same realisation."""
    from asv.sim import Disturbance, PlantConfig

    dist = Disturbance.named(config.disturbance, seed=scenario.seed)
    return PlantConfig(dt=config.dt, max_time=config.max_time, disturbance=dist)


def load_providers(modules: Iterable[str]) -> None:
    """Import modules that register controllers (for controllers outside the known providers)."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigurationError(f"cannot import provider module {module!r}: {exc}") from exc


def _build_controller(job: EpisodeJob, plant):
    if job.controller == ORACLE:
        from benchmarks.oracle import OracleController

        return OracleController(
            job.config.oracle_config,
            current=plant.disturbance.current,
            warm_path=job.expert_path,
        )
    from asv import controllers

    return controllers.build(job.controller, model=job.config.model)


def _single_threaded_torch() -> None:
    """Run a controller's network on one thread, whatever the worker count.

    Results then do not depend on --workers (a thread count can change the order of float
    reductions), and W workers on W cores do not oversubscribe them. Only when the controller
    imported torch: the expert does not need it.
    """
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def run_job(job: EpisodeJob) -> EpisodeRecord:
    """Run one episode and measure it; never raises (errors become ``runner_error`` rows)."""
    start = time.perf_counter()
    seed, goal = -1, -1
    try:
        load_providers(job.config.providers)
        from asv.sim import run_episode

        scenario = scenario_of(job.config, job.scenario)
        seed, goal = scenario.seed, scenario.goal_bay
        plant = plant_of(job.config, scenario)
        controller = _build_controller(job, plant)
        _single_threaded_torch()
        episode = run_episode(scenario, controller, plant)
        return _record(job, scenario, controller, episode, time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - one failed episode must not stop the run
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" at {Path(last.filename).name}:{last.lineno}" if last else ""
        return EpisodeRecord(
            scenario=job.scenario,
            controller=job.controller,
            scenario_seed=seed,
            goal_bay=goal,
            outcome="runner_error",
            status="error",
            message=f"{type(exc).__name__}: {exc}{where}",
            n_steps=0,
            duration_s=0.0,
            time_to_dock_s=None,
            path_length_m=None,
            energy=None,
            final_pos_err_m=None,
            final_heading_err_deg=None,
            min_clearance_m=None,
            solver_failures=0,
            frechet_to_expert_m=None,
            dtw_to_expert_m=None,
            wall_s=time.perf_counter() - start,
        )


def _record(job: EpisodeJob, scenario, controller, episode, wall_s: float) -> EpisodeRecord:
    config = job.config
    outcome, message = episode.outcome, episode.message
    ocp = {}
    if job.controller == ORACLE:
        solution = getattr(controller, "solution", None)
        if solution is None and outcome == "controller_error":
            outcome = "oracle_failed"
        elif solution is not None:
            ocp = {
                "ocp_time_s": solution.duration,
                "ocp_iterations": solution.iterations,
                "ocp_status": solution.status,
                "ocp_solve_s": solution.solve_seconds,
            }
    t_sub, eta_sub = metrics.subsample(episode.t, episode.eta, config.sample_dt)
    trace = np.column_stack([t_sub, eta_sub])
    if job.controller == EXPERT:
        frechet = dtw = 0.0
    elif job.expert_trace is not None and len(job.expert_trace) and len(trace):
        frechet = metrics.frechet_distance(trace[:, 1:3], job.expert_trace[:, 1:3])
        dtw = metrics.dtw_distance(trace[:, 1:3], job.expert_trace[:, 1:3])
    else:
        frechet = dtw = None
    pos_err, heading_err = scenario.target_errors(episode.eta[-1])
    step_ms = np.asarray(episode.step_seconds, dtype=float) * 1e3
    solve = episode.diagnostics.get("solve_ms")
    solve_ms = np.asarray(solve, dtype=float) if solve is not None else None
    step_stats = metrics.percentiles(step_ms)
    solve_stats = metrics.percentiles(step_ms if solve_ms is None else solve_ms)
    docked = outcome == "docked"
    return EpisodeRecord(
        scenario=job.scenario,
        controller=job.controller,
        scenario_seed=scenario.seed,
        goal_bay=scenario.goal_bay,
        outcome=outcome,
        status=STATUS_OF_OUTCOME[outcome],
        message=message,
        n_steps=len(episode.tau),
        duration_s=episode.duration,
        time_to_dock_s=episode.duration if docked else None,
        path_length_m=metrics.path_length(episode.eta[:, :2]),
        energy=metrics.control_energy(episode.tau, config.dt),
        final_pos_err_m=pos_err,
        final_heading_err_deg=math.degrees(heading_err),
        min_clearance_m=metrics.min_clearance(scenario, episode.eta),
        solver_failures=metrics.count_solver_failures(episode.diagnostics),
        frechet_to_expert_m=frechet,
        dtw_to_expert_m=dtw,
        ocp_time_s=ocp.get("ocp_time_s"),
        ocp_iterations=ocp.get("ocp_iterations"),
        ocp_status=ocp.get("ocp_status"),
        reset_s=episode.reset_seconds,
        ocp_solve_s=ocp.get("ocp_solve_s"),
        step_ms_median=step_stats[0],
        step_ms_p95=step_stats[1],
        step_ms_max=step_stats[2],
        solve_ms_median=solve_stats[0],
        solve_ms_p95=solve_stats[1],
        solve_ms_max=solve_stats[2],
        wall_s=wall_s,
        trace=trace,
        path=None if episode.path is None else np.asarray(episode.path, dtype=float),
        step_ms=step_ms,
        solve_ms=solve_ms,
    )


# ------------------------------------------------------------------------------ result file
def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("asv-docking", "casadi", "numpy", "torch", "similaritymeasures", "ompl"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


#: Packages whose code determines results; their sources and shipped models are fingerprinted.
CODE_PACKAGES = ("asv", "irl", "mpc", "benchmarks")


def code_fingerprint(model: str | None = None) -> str:
    """A short hash of the code and models that produce results.

    Covers every ``.py`` file of :data:`CODE_PACKAGES`, the files under ``irl/models`` (the
    shipped reward models) and, when given, the ``model`` checkpoint file. Results of other code
    are never mixed with new ones (see :class:`EpisodeStore`).
    """
    digest = hashlib.sha256()
    for name in CODE_PACKAGES:
        try:
            package = importlib.import_module(name)
        except ImportError:
            continue
        root = Path(package.__file__).parent
        files = sorted(root.rglob("*.py"))
        if name == "irl":
            files += sorted(f for f in (root / "models").glob("*") if f.is_file())
        for file in files:
            if "__pycache__" in file.parts:
                continue
            digest.update(f"{name}/{file.relative_to(root).as_posix()}\0".encode())
            digest.update(file.read_bytes())
    if model and Path(model).is_file():
        digest.update(Path(model).read_bytes())
    return digest.hexdigest()[:16]


class EpisodeStore:
    """``episodes.jsonl``: a header line, then one line per finished episode (append-only).

    Opening an existing file checks its header: other result settings are refused (the user
    asked for something else); other code (:func:`code_fingerprint`) means the rows are stale,
    so the file is moved aside to ``episodes.<old code>.jsonl`` and the run starts afresh. A
    torn last line (a run killed mid-write) is dropped; a malformed line elsewhere is an error.
    """

    def __init__(self, path: Path, settings: dict, code: str, fresh: bool = False) -> None:
        self.path = path
        self.records: dict[tuple[int, str], EpisodeRecord] = {}
        self.moved_stale_to: Path | None = None
        path.parent.mkdir(parents=True, exist_ok=True)
        if not fresh and path.exists() and path.stat().st_size > 0:
            old_code = self._load(settings)
            if old_code == code:
                return
            self.moved_stale_to = path.with_name(f"{path.stem}.{old_code}{path.suffix}")
            os.replace(path, self.moved_stale_to)
            self.records = {}
        header = {
            "type": "header",
            "magic": MAGIC,
            "schema_version": SCHEMA_VERSION,
            "settings": settings,
            "code": code,
            "versions": _versions(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        with open(path, "w") as f:
            f.write(json.dumps(header, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def _load(self, settings: dict) -> str:
        """Read the rows of an existing file; returns the code fingerprint of its header."""
        raw = self.path.read_bytes()
        end = raw.rfind(b"\n") + 1
        if end < len(raw):  # torn last line: the run stopped while writing it
            with open(self.path, "r+b") as f:
                f.truncate(end)
            raw = raw[:end]
        lines = raw.decode().splitlines()
        try:
            header = json.loads(lines[0]) if lines else None
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or header.get("magic") != MAGIC:
            raise ConfigurationError(
                f"{self.path}: not a benchmark results file; use another --out or --fresh"
            )
        if header.get("schema_version") != SCHEMA_VERSION:
            raise ConfigurationError(
                f"{self.path}: schema version {header.get('schema_version')!r} is not "
                f"{SCHEMA_VERSION}; use another --out or --fresh"
            )
        old = header.get("settings", {})
        differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        if differ:
            detail = ", ".join(f"{k}: {old.get(k)!r} -> {settings.get(k)!r}" for k in differ)
            raise ConfigurationError(
                f"{self.path} holds results of other settings ({detail}); use another --out "
                "or --fresh to start over"
            )
        for number, line in enumerate(lines[1:], start=2):
            try:
                record = EpisodeRecord.from_dict(json.loads(line))
            except (json.JSONDecodeError, TypeError, ConfigurationError) as exc:
                raise ConfigurationError(f"{self.path}:{number}: malformed row ({exc})") from exc
            self.records.setdefault(record.key, record)
        return str(header.get("code"))

    def append(self, record: EpisodeRecord) -> None:
        """Write one row and make it durable before the next episode is taken."""
        with open(self.path, "a") as f:
            f.write(json.dumps({"type": "episode", **record.to_dict()}, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records.setdefault(record.key, record)


# ------------------------------------------------------------------------------------- run
@dataclass(frozen=True)
class RunResult:
    """Records of the selected scenarios and controllers, and how this invocation went."""

    records: tuple[EpisodeRecord, ...]  # in (scenario, row order) order
    resumed: int  # episodes taken from an earlier run
    ran: int  # episodes run now
    wall_time_s: float
    code: str  # code_fingerprint of the code that produced the records
    moved_stale_to: str | None = None  # where results of older code were moved, if any


def _imap(jobs: list[EpisodeJob], pool) -> Iterator[EpisodeRecord]:
    if pool is None:
        return map(run_job, jobs)
    return pool.imap(run_job, jobs, chunksize=1)


def check_controllers(config: BenchConfig) -> None:
    """Fail before any episode runs when a controller name is unknown."""
    from asv import controllers

    load_providers(config.providers)
    known = controllers.names()
    unknown = [c for c in config.controllers if c not in known]
    if unknown:
        raise ConfigurationError(
            f"unknown controller(s) {', '.join(unknown)}; known: {', '.join(known)} "
            f"(plus {ORACLE!r}, set by --oracle/--no-oracle)"
        )


def run_episodes(
    config: BenchConfig,
    out_dir: str | Path,
    workers: int = 1,
    progress: bool = True,
    fresh: bool = False,
) -> RunResult:
    """Run (or resume) every episode of ``config``; rows go to ``out_dir/episodes.jsonl``.

    Parameters
    ----------
    config : BenchConfig
    out_dir : path
        Result directory; an ``episodes.jsonl`` there with the same settings is resumed.
    workers : int
        Worker processes (1: in this process). Results do not depend on it.
    progress : bool
        Progress bar over episodes (tqdm, stderr).
    fresh : bool
        Discard earlier results in ``out_dir`` instead of resuming.

    Raises
    ------
    ConfigurationError
        Unknown controller, bad worker count, or an ``episodes.jsonl`` of other settings.
    """
    from tqdm import tqdm

    if workers < 1:
        raise ConfigurationError(f"--workers must be >= 1, got {workers}")
    check_controllers(config)
    start = time.perf_counter()
    code = code_fingerprint(config.model)
    store = EpisodeStore(Path(out_dir) / "episodes.jsonl", config.result_settings(), code, fresh)
    indices = range(config.scenarios)
    wanted = [(i, c) for i in indices for c in config.rows]
    pending = [key for key in wanted if key not in store.records]
    resumed = len(wanted) - len(pending)
    bar = tqdm(
        total=len(wanted),
        initial=resumed,
        desc="bench episodes",
        unit="ep",
        disable=not progress,
        file=sys.stderr,
    )
    pool = None
    try:
        if workers > 1 and pending:
            import multiprocessing as mp

            pool = mp.get_context("spawn").Pool(workers)
        experts = [EpisodeJob(config, i, EXPERT) for i, c in pending if c == EXPERT]
        for record in _imap(experts, pool):
            store.append(record)
            bar.update()
        others = []
        for i, c in pending:
            if c == EXPERT:
                continue
            expert = store.records.get((i, EXPERT))
            others.append(
                EpisodeJob(
                    config,
                    i,
                    c,
                    expert_trace=None if expert is None else expert.trace,
                    expert_path=None if expert is None else expert.path,
                )
            )
        for record in _imap(others, pool):
            store.append(record)
            bar.update()
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    records = tuple(store.records[key] for key in wanted)
    return RunResult(
        records=records,
        resumed=resumed,
        ran=len(pending),
        wall_time_s=time.perf_counter() - start,
        code=code,
        moved_stale_to=None if store.moved_stale_to is None else str(store.moved_stale_to),
    )


def run_benchmark(
    config: BenchConfig,
    out_dir: str | Path = "out/bench",
    workers: int = 1,
    progress: bool = True,
    fresh: bool = False,
    figures: bool = True,
    gif: bool = True,
) -> dict:
    """Run or resume the benchmark, then write the summary, CSV, report and figures.

    Returns the summary (also written to ``out_dir/summary.json``); see ``docs/benchmark.md``.
    """
    from benchmarks import report

    result = run_episodes(config, out_dir, workers=workers, progress=progress, fresh=fresh)
    summary = report.summarise(result.records, config)
    summary["run"] = {
        "workers": workers,
        "episodes_run": result.ran,
        "episodes_resumed": result.resumed,
        "episodes_wall_time_s": round(result.wall_time_s, 3),
        "code": result.code,
        "moved_stale_results_to": result.moved_stale_to,
        **report.machine_info(),
    }
    report.write_outputs(Path(out_dir), summary, result.records, config, figures=figures, gif=gif)
    return summary
