"""The closed-loop docking benchmark: every controller on the same scenarios, plant and disturbance.

Scenarios are those of the expert dataset's split, rebuilt from the seed and the harbour family
(``scenario_for(family, scenario_seed(seed, split, i), i, harbour)``, :mod:`asv.families`; the
paper family's is ``make_scenario(scenario_seed(seed, split, i))``), so no dataset file is
needed. The unit of work is one episode, (scenario, controller):

1. the expert (RRT*+PD) runs first on every scenario: its trajectory is the reference of the
   similarity metrics;
2. then the oracle (registered as ``oracle`` by :mod:`benchmarks.oracle`) and every other
   controller, each built by name through :func:`asv.controllers.build`.

Before any episode runs, the configuration is checked and every controller is built once
(an unknown name or a bad ``--model`` is an error, not a table of ``runner_error`` rows), the
output directory is checked and locked against a second run (:func:`benchmarks.store.
results_lock`). Each finished episode is appended to ``OUT/episodes.jsonl`` at once (one JSON
object per line, flushed and fsynced, in the order episodes finish), after a header line with
the settings that determine the results; a rerun with the same settings skips the episodes
already there, so an interrupted run resumes where it stopped (``fresh=True`` starts over).
Episodes run on an engine (:mod:`benchmarks.engines`: 'spawn' worker processes, or Ray tasks),
each built from its job alone, so any worker count or engine gives the same results; only
wall-time fields differ (:data:`TIMING_FIELDS`). An episode that raises outside the simulator
(which already turns controller errors into outcomes), or whose worker process dies twice, is
recorded as ``runner_error`` with its message, and the run goes on. Ctrl-C stops the run: the
episodes in flight are not recorded, so a resume runs them again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import sys
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asv.atomic import check_output_dir
from asv.errors import AsvError, ConfigurationError
from asv.metrics import RULE_METRIC_KEYS, TRAFFIC_METRIC_KEYS
from asv.parallel import WorkerDied
from asv.threads import limit_torch_threads
from benchmarks import metrics, report
from benchmarks.config import BenchConfig, plant_of, scenario_of
from benchmarks.definitions import row_definitions, row_settings, spec_of
from benchmarks.engines import make_engine
from benchmarks.records import (  # noqa: F401 (re-exported: existing users import them here)
    ARRAY_FIELDS,
    EXPERT,
    ORACLE,
    SCHEMA_VERSION,
    STATUS_OF_OUTCOME,
    TIMING_FIELDS,
    EpisodeRecord,
    comparable,
    error_record,
)
from benchmarks.settings import DEFAULT_CONTROLLERS, DISTURBANCES  # noqa: F401 (re-exported)
from benchmarks.store import MAGIC, EpisodeStore, code_fingerprint, results_lock  # noqa: F401


# --------------------------------------------------------------------------------- episodes
@dataclass(frozen=True, eq=False)
class EpisodeJob:
    """Everything a worker needs to run one episode."""

    config: BenchConfig
    scenario: int
    controller: str
    expert_trace: np.ndarray | None = None  # (M, 4) expert's sampled trajectory


def load_providers(modules: Iterable[str]) -> None:
    """Import modules that register controllers (for controllers outside the known providers)."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigurationError(f"cannot import provider module {module!r}: {exc}") from exc


def controller_options(
    config: BenchConfig,
    name: str,
    current: tuple[float, float] = (0.0, 0.0),
) -> dict:
    """The factory options of row ``name``: the oracle knows the plant's current (its corridor
    and warm start follow the exact shortest path); every other controller gets the reward
    model (``model=``)."""
    if name == ORACLE:
        return {"config": config.oracle_config, "current": current}
    return {"model": config.model}


def build_row(config: BenchConfig, name: str, options: dict):
    """Row ``name``'s controller: from its spec in ``config.specs`` (a variant file or a
    variant with ``--set`` overrides) when it has one, else by name from the registry."""
    if any(spec.name == name for spec in config.specs):
        from mpc.controller import make_controller  # noqa: PLC0415 - casadi-heavy

        return make_controller(spec_of(config, name), **options)  # the oracle has no spec
    from asv import controllers  # noqa: PLC0415

    return controllers.build(name, **options)


def _build_controller(job: EpisodeJob, plant):
    options = controller_options(job.config, job.controller, plant.disturbance.current)
    return build_row(job.config, job.controller, options)


def _single_threaded_torch() -> None:
    """Run a controller's network on one thread, whatever the worker count.

    Results then do not depend on --workers (a thread count can change the order of float
    reductions), and W workers on W cores do not oversubscribe them. Only when the controller
    imported torch: the expert does not need it.
    """
    limit_torch_threads(1)


def run_job(job: EpisodeJob) -> EpisodeRecord:
    """Run one episode and measure it.

    An exception (an ``Exception``: a failing factory or metric) becomes a ``runner_error``
    row and the run goes on; ``KeyboardInterrupt`` propagates, so Ctrl-C stops the run and the
    interrupted episode is not recorded (a resume runs it again).
    """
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
        message = f"{type(exc).__name__}: {exc}{where}"
        return error_record(
            job.scenario, job.controller, message, time.perf_counter() - start, seed, goal
        )


def episode_samples(scenario, episode, every: float) -> np.ndarray:
    """What report.html reads out along an episode, at each of its ``trace`` samples.

    Parameters
    ----------
    scenario : asv.harbour.Scenario
    episode : asv.sim.Episode
    every : float
        Sample spacing, s (the trace's: the same :func:`benchmarks.metrics.subsample`).

    Returns
    -------
    (M, 5) array
        Columns :data:`benchmarks.records.SAMPLE_COLUMNS`: speed through the water
        ``|(u, v)|`` m/s; ``|X|, |Y|, |N|`` of the applied force over the step that starts at
        the sample (the last step's at the final pose), each over the vessel's limit
        (``tau_max``: 1 is saturated); the footprint's clearance to the obstacles, m. Rounded
        to 4 decimals: rows stay small.
    """
    from asv.vessel import CYBERSHIP_II  # the plant's force limits (asv.sim.run_episode's)

    _, picked = metrics.subsample(episode.t, np.arange(len(episode.t)), every)
    nu = np.asarray(episode.nu, dtype=float)[picked]
    tau = np.asarray(episode.tau, dtype=float).reshape(-1, 3)
    force = np.zeros((len(picked), 3))
    if len(tau):
        force = np.abs(tau[np.minimum(picked, len(tau) - 1)]) / np.asarray(CYBERSHIP_II.tau_max)
    clearance = [scenario.clearance(pose) for pose in np.asarray(episode.eta)[picked]]
    columns = [np.hypot(nu[:, 0], nu[:, 1]), force, np.asarray(clearance, dtype=float)]
    return np.round(np.column_stack(columns).reshape(len(picked), 5), 4)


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
    if job.controller == EXPERT:  # the reference itself; none when it never docked
        frechet = dtw = 0.0 if outcome == "docked" else None
    elif job.expert_trace is not None and len(job.expert_trace) and len(trace):
        frechet = metrics.frechet_distance(trace[:, 1:3], job.expert_trace[:, 1:3])
        dtw = metrics.dtw_distance(trace[:, 1:3], job.expert_trace[:, 1:3])
    else:
        frechet = dtw = None
    # The measures dock reports too, by the same definitions (asv.metrics, floor 1).
    m = metrics.episode_metrics(scenario, episode, config.dt)
    shared = ("n_steps", "duration_s", "time_to_dock_s", "path_length_m", "energy")
    shared += ("final_pos_err_m", "final_heading_err_deg", "min_clearance_m", "solver_failures")
    shared += ("longest_stall_s", "step_ms", "solve_ms", *RULE_METRIC_KEYS)
    shared += TRAFFIC_METRIC_KEYS
    shared += tuple(f"{k}_ms_{s}" for k in ("step", "solve") for s in ("median", "p95", "max"))
    return EpisodeRecord(
        scenario=job.scenario,
        controller=job.controller,
        scenario_seed=scenario.seed,
        goal_bay=scenario.goal_bay,
        traffic_vessels=len(scenario.traffic),
        outcome=outcome,
        status=STATUS_OF_OUTCOME[outcome],
        message=message,
        **{key: m[key] for key in shared},
        frechet_to_expert_m=frechet,
        dtw_to_expert_m=dtw,
        ocp_time_s=ocp.get("ocp_time_s"),
        ocp_iterations=ocp.get("ocp_iterations"),
        ocp_status=ocp.get("ocp_status"),
        reset_s=episode.reset_seconds,
        ocp_solve_s=ocp.get("ocp_solve_s"),
        wall_s=wall_s,
        trace=trace,
        path=None if episode.path is None else np.asarray(episode.path, dtype=float),
        samples=episode_samples(scenario, episode, config.sample_dt),
    )


# ------------------------------------------------------------------------------------- run
@dataclass(frozen=True)
class RunResult:
    """Records of the selected scenarios and controllers, and how this invocation went."""

    records: tuple[EpisodeRecord, ...]  # in (scenario, row order) order
    resumed: int  # episodes taken from an earlier run
    ran: int  # episodes run now
    rerun_stale: int  # of those, episodes stored before whose definition had changed
    wall_time_s: float
    code: str  # code_fingerprint of the code that produced the records
    moved_stale_to: str | None = None  # where results of older code were moved, if any
    engine: str = "local"  # the engine the episodes ran on
    workers: int = 1  # parallel episodes asked for (fewer processes start for fewer jobs)


def check_controllers(config: BenchConfig) -> None:
    """Fail before any episode runs when a row cannot be built.

    Every row's controller is built once, here, with the options its episodes get (the oracle
    without its warm path): an unknown name, a missing or foreign ``--model`` or any other
    :class:`~asv.errors.AsvError` of a factory is then one error instead of a table of
    ``runner_error`` rows. The first scenario is built too (it checks the seed and split).

    Raises
    ------
    ConfigurationError
        Naming the row and what is wrong.
    """
    from asv import controllers

    load_providers(config.providers)
    known = [*controllers.names(), *(spec.name for spec in config.specs)]
    unknown = [c for c in config.rows if c not in known]
    if unknown:
        raise ConfigurationError(
            f"unknown controller(s) {', '.join(unknown)}; known: {', '.join(known)}"
        )
    try:
        scenario_of(config, 0)
    except AsvError as exc:
        raise ConfigurationError(
            f"cannot build the scenarios of seed {config.seed}: {exc}"
        ) from exc
    for name in config.rows:
        try:
            build_row(config, name, controller_options(config, name))
        except AsvError as exc:
            raise ConfigurationError(f"cannot build controller {name!r}: {exc}") from exc


def _row(job: EpisodeJob, result: EpisodeRecord | WorkerDied) -> EpisodeRecord:
    if isinstance(result, WorkerDied):
        return error_record(job.scenario, job.controller, result.message)
    return result


def _run_locked(
    config: BenchConfig, out_dir: Path, engine, progress: bool, fresh: bool
) -> RunResult:
    from tqdm import tqdm

    start = time.perf_counter()
    code = code_fingerprint()
    definitions = row_definitions(config)
    store = EpisodeStore(
        out_dir / "episodes.jsonl", config.result_settings(), code, fresh, definitions
    )
    wanted = [(i, c) for i in range(config.scenarios) for c in config.rows]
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

    def run(jobs: list[EpisodeJob]) -> None:
        def done(index: int, result) -> None:
            row = _row(jobs[index], result)
            store.append(dataclasses.replace(row, definition=definitions[row.controller]))
            bar.update()

        if jobs:
            engine.run(run_job, jobs, done)

    try:
        with contextlib.nullcontext() if not pending else engine:  # no Ray start for nothing
            run([EpisodeJob(config, i, EXPERT) for i, c in pending if c == EXPERT])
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
                        # A cut-off expert path is no reference: no similarity metrics.
                        expert_trace=None
                        if expert is None or expert.status != "docked"
                        else expert.trace,
                    )
                )
            run(others)
    finally:
        bar.close()
    return RunResult(
        records=tuple(store.records[key] for key in wanted),
        resumed=resumed,
        ran=len(pending),
        rerun_stale=len(store.stale & set(pending)),
        wall_time_s=time.perf_counter() - start,
        code=code,
        moved_stale_to=None if store.moved_stale_to is None else str(store.moved_stale_to),
        engine=engine.name,
        workers=engine.workers,
    )


def _prepare(config: BenchConfig, out_dir: str | Path, workers: int, engine: str, address):
    """Everything that can be checked before an episode runs; returns the engine."""
    runner = make_engine(engine, workers, address)
    check_output_dir(out_dir, "--out")
    check_controllers(config)
    return runner


def run_episodes(
    config: BenchConfig,
    out_dir: str | Path,
    workers: int = 1,
    progress: bool = True,
    fresh: bool = False,
    engine: str = "local",
    address: str | None = None,
) -> RunResult:
    """Run (or resume) every episode of ``config``; rows go to ``out_dir/episodes.jsonl``.

    Parameters
    ----------
    config : BenchConfig
    out_dir : path
        Result directory; an ``episodes.jsonl`` there with the same settings is resumed.
    workers : int
        Parallel episodes (1: in this process with the local engine). Results do not depend
        on it.
    progress : bool
        Progress bar over episodes (tqdm, stderr).
    fresh : bool
        Discard earlier results in ``out_dir`` instead of resuming.
    engine : {"local", "ray"}
        Where episodes run (:mod:`benchmarks.engines`); results do not depend on it.
    address : str, optional
        Ray cluster to join (``engine="ray"`` only); None starts a local Ray runtime.

    Raises
    ------
    ConfigurationError
        A row that cannot be built, bad worker count or engine, an output directory that
        cannot be written or that another run is writing, or an ``episodes.jsonl`` of other
        settings.
    KeyboardInterrupt
        Ctrl-C (or a controller that raised it): the rows written so far are kept.
    """
    runner = _prepare(config, out_dir, workers, engine, address)
    with results_lock(out_dir):
        return _run_locked(config, Path(out_dir), runner, progress, fresh)


def run_benchmark(
    config: BenchConfig,
    out_dir: str | Path = "out/bench",
    workers: int = 1,
    progress: bool = True,
    fresh: bool = False,
    figures: bool = True,
    gif: bool = True,
    engine: str = "local",
    address: str | None = None,
) -> dict:
    """Run or resume the benchmark, then write the summary, CSV, report and figures.

    Returns the summary (also written to ``out_dir/summary.json``); see ``docs/benchmark.md``.
    Parameters and errors as :func:`run_episodes`.
    """
    runner = _prepare(config, out_dir, workers, engine, address)
    out = Path(out_dir)
    with results_lock(out):
        result = _run_locked(config, out, runner, progress, fresh)
        summary = report.summarise(result.records, config)
        summary["run"] = report.run_info(result, result.moved_stale_to)
        summary["row_settings"] = row_settings(config)
        report.write_outputs(out, summary, result.records, config, figures=figures, gif=gif)
    return summary
