"""The rows of the docking benchmark: one :class:`EpisodeRecord` per (scenario, controller).

Kept apart from the runner (:mod:`benchmarks.docking`) and the report (:mod:`benchmarks.report`)
so that both use the records without importing each other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from asv.errors import ConfigurationError

SCHEMA_VERSION = 1  # of the rows in episodes.jsonl and of the summary
EXPERT = "expert"  # the row every other row is compared with (always run, first)
ORACLE = "oracle"  # the minimum-time reference row (benchmarks.oracle)

#: Outcome of a row -> status category used for the rates. Rows add two outcomes to the
#: simulator's: ``oracle_failed`` (the oracle's OCP did not converge) and ``runner_error``
#: (the episode raised outside the simulator, or its worker process died).
STATUS_OF_OUTCOME = {
    "docked": "docked",
    "collision": "collision",
    "traffic_collision": "collision",  # counted on its own too: traffic_collisions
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
ARRAY_FIELDS = ("trace", "path", "step_ms", "solve_ms", "samples")

#: Columns of :attr:`EpisodeRecord.samples`, one row per ``trace`` sample (report.html's
#: readout; :func:`benchmarks.docking.episode_samples`).
SAMPLE_COLUMNS = ("speed_mps", "force_x", "force_y", "force_n", "clearance_m")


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
    longest_stall_s: float | None = None  # longest time still away from the target (metrics)
    # The harbour rules (asv.metrics.rule_metrics); None where there was nothing to measure,
    # and in rows written before they existed.
    lane_share: float | None = None  # share of the lane's time in the starboard half
    vessel_clearance_m: float | None = None  # least hull-to-hull distance to vessels, m
    slow_zone_speed_p95_mps: float | None = None  # 95th-percentile speed in slow zones, m/s
    slow_zone_share: float | None = None  # share of the slow zones' time within the limit
    mouth_heading_err_deg: float | None = None  # |heading - bay axis| at the bay's mouth
    # Traffic (asv.traffic): the scenario's moving vessels and the least hull-to-hull
    # distance to them (None without traffic); a collision with one is the outcome
    # traffic_collision (status collision).
    traffic_vessels: int = 0
    min_traffic_distance_m: float | None = None
    # The rules of the road (asv.metrics.give_way_metrics): vessels crossing from its
    # starboard and those it gave way to, vessels met head-on and those passed port to port,
    # and the time it stood still near traffic, s.
    give_way_encounters: int | None = None
    give_way_kept: int | None = None
    head_on_encounters: int | None = None
    head_on_kept: int | None = None
    give_way_s: float | None = None
    ocp_time_s: float | None = None  # oracle only: duration of the OCP solution, s
    ocp_iterations: int | None = None  # oracle only: IPOPT iterations
    ocp_status: str | None = None  # oracle only: IPOPT return status
    # What defined the episode (benchmarks.definitions.row_definitions): a row is resumed
    # only while its definition is unchanged. "" in rows written before definitions existed.
    definition: str = ""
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
    # (M, 5) at each trace sample, SAMPLE_COLUMNS: speed m/s, |force| / limit per axis (X, Y,
    # N), clearance m; None in rows written before it existed.
    samples: np.ndarray | None = None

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


def error_record(
    scenario: int,
    controller: str,
    message: str,
    wall_s: float = 0.0,
    seed: int = -1,
    goal: int = -1,
) -> EpisodeRecord:
    """A ``runner_error`` row: the episode raised outside the simulator or its worker died."""
    return EpisodeRecord(
        scenario=scenario,
        controller=controller,
        scenario_seed=seed,
        goal_bay=goal,
        outcome="runner_error",
        status="error",
        message=message,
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
        wall_s=wall_s,
    )
