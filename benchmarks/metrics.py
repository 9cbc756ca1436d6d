"""Per-episode metrics of the docking benchmark: now :mod:`asv.metrics` (floor 1), re-exported.

They moved down so that ``asvdock dock`` (:mod:`mpc.cli`) measures an episode with the same
definitions as the benchmark without importing :mod:`benchmarks` (issue 19, point 3). Import
them from :mod:`asv.metrics` in new code.
"""

from __future__ import annotations

from asv.metrics import (
    COURSE_MIN_SPEED,
    SOLVER_FAILURE_KEYS,
    STALL_DISTANCE,
    STALL_MIN_S,
    STALL_SPEED,
    STALL_YAW_RATE,
    Separation,
    control_energy,
    count_solver_failures,
    dtw_distance,
    episode_metrics,
    frechet_distance,
    ground_velocity,
    heading_to_course,
    longest_stall,
    max_separation,
    median_or_none,
    min_clearance,
    path_length,
    percentiles,
    subsample,
)

__all__ = [
    "COURSE_MIN_SPEED",
    "SOLVER_FAILURE_KEYS",
    "STALL_DISTANCE",
    "STALL_MIN_S",
    "STALL_SPEED",
    "STALL_YAW_RATE",
    "Separation",
    "control_energy",
    "count_solver_failures",
    "dtw_distance",
    "episode_metrics",
    "frechet_distance",
    "ground_velocity",
    "heading_to_course",
    "longest_stall",
    "max_separation",
    "median_or_none",
    "min_clearance",
    "path_length",
    "percentiles",
    "subsample",
]
