"""Behaviour identity check: every `make bench` controller's trajectories, before and after.

A refactoring that must not change behaviour (issue 19) is checked by running the episodes of
``make bench`` (its controllers, the first ``--scenarios`` test-split scenarios of both
families, the calm plant) twice: ``record`` stores each episode's full ``t, eta, nu, tau``
arrays from the code as it is, ``compare`` reruns them with the code as it is now and reports,
per controller, whether every array is bit-identical, else the largest position difference
(m, over ``eta``'s x and y) and force difference (N, over ``tau``)::

    python -m benchmarks.identity_check record --out /tmp/identity_ref
    # ... change the code ...
    python -m benchmarks.identity_check compare --out /tmp/identity_ref

Episodes are built exactly as the benchmark builds them (:class:`benchmarks.config.
BenchConfig`, :func:`~benchmarks.config.scenario_of`, :func:`~benchmarks.config.plant_of`,
:func:`benchmarks.docking.build_row` with :func:`~benchmarks.docking.controller_options`,
:func:`asv.sim.run_episode`, torch on one thread), one episode per job on the benchmark's local
engine, so results do not depend on ``--workers``. ``compare`` exits 1 when any episode differs
by more than ``--tol`` (default 0: bit-identity) or is missing.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The rows of `make bench` (expert, oracle, the default NMPC rows, real-time iteration) and
#: their IPOPT references.
CONTROLLERS: tuple[str, ...] = (
    "expert",
    "oracle",
    "mpc-learned",
    "mpc-handcrafted",
    "mpc-learned-ipopt",
    "mpc-handcrafted-ipopt",
)
FAMILIES: tuple[str, ...] = ("paper", "varied")  # `make bench`'s two runs
ARRAYS: tuple[str, ...] = ("t", "eta", "nu", "tau")


@dataclass(frozen=True)
class Job:
    """One episode: scenario ``index`` of ``family`` under ``controller``."""

    family: str
    index: int
    controller: str

    @property
    def file(self) -> str:
        return f"{self.family}-{self.index:02d}-{self.controller}.npz"


def run_one(job: Job) -> dict[str, np.ndarray]:
    """The episode's ``t, eta, nu, tau`` (and its outcome), built as the benchmark does."""
    from asv.sim import run_episode
    from asv.threads import limit_torch_threads
    from benchmarks.config import BenchConfig, plant_of, scenario_of
    from benchmarks.docking import build_row, controller_options

    config = BenchConfig(scenarios=job.index + 1, family=job.family)
    scenario = scenario_of(config, job.index)
    plant = plant_of(config, scenario)
    options = controller_options(config, job.controller, plant.disturbance.current)
    controller = build_row(config, job.controller, options)
    limit_torch_threads(1)
    episode = run_episode(scenario, controller, plant)
    out = {name: np.asarray(getattr(episode, name), dtype=float) for name in ARRAYS}
    out["outcome"] = np.asarray(episode.outcome)
    return out


def _jobs(scenarios: int, controllers: tuple[str, ...]) -> list[Job]:
    # Slow rows first, so two workers stay busy to the end.
    order = sorted(controllers, key=lambda c: c in ("expert", "oracle"))
    return [Job(f, i, c) for c in order for f in FAMILIES for i in range(scenarios)]


def _run(jobs: list[Job], workers: int, on_result) -> None:
    from benchmarks.engines import LocalEngine

    with LocalEngine(workers) as engine:
        engine.run(run_one, jobs, lambda index, result: on_result(jobs[index], result))


def record(out: Path, jobs: list[Job], workers: int) -> None:
    """Run ``jobs`` and store each episode as ``out/<family>-<index>-<controller>.npz``."""
    out.mkdir(parents=True, exist_ok=True)

    def store(job: Job, result) -> None:
        if not isinstance(result, dict):
            print(f"{job.file}: worker died: {result}", file=sys.stderr)
            return
        np.savez(out / job.file, **result)
        print(f"recorded {job.file} ({result['outcome']}, {len(result['t'])} samples)")

    _run(jobs, workers, store)


def difference(ref: dict, new: dict) -> tuple[bool, float, float]:
    """(bit-identical, max |position diff| m, max |force diff| N) of two episodes.

    Episodes of different length differ by infinity (one stopped where the other went on).
    """
    same = all(
        ref[k].shape == new[k].shape and np.array_equal(ref[k], new[k], equal_nan=True)
        for k in ARRAYS
    ) and str(ref["outcome"]) == str(new["outcome"])
    if same:
        return True, 0.0, 0.0
    if ref["eta"].shape != new["eta"].shape or ref["tau"].shape != new["tau"].shape:
        return False, float("inf"), float("inf")
    pos = float(np.max(np.abs(ref["eta"][:, :2] - new["eta"][:, :2]), initial=0.0))
    force = float(np.max(np.abs(ref["tau"] - new["tau"]), initial=0.0))
    return False, pos, force


def compare(out: Path, jobs: list[Job], workers: int, tol: float) -> int:
    """Rerun ``jobs`` and compare each with its stored episode; 0 when all within ``tol``."""
    worst: dict[str, list] = {}  # controller -> [episodes, identical, max pos, max force]
    missing = [job for job in jobs if not (out / job.file).is_file()]
    for job in missing:
        print(f"{job.file}: no reference episode", file=sys.stderr)
    present = [job for job in jobs if job not in missing]

    def check(job: Job, result) -> None:
        row = worst.setdefault(job.controller, [0, 0, 0.0, 0.0])
        row[0] += 1
        if not isinstance(result, dict):
            row[2] = row[3] = float("inf")
            print(f"{job.file}: worker died: {result}", file=sys.stderr)
            return
        with np.load(out / job.file) as data:
            ref = {k: data[k] for k in data.files}
        same, pos, force = difference(ref, result)
        row[1] += same
        row[2], row[3] = max(row[2], pos), max(row[3], force)
        if not same:
            print(f"{job.file}: differs: position {pos:.3g} m, force {force:.3g} N")

    _run(present, workers, check)
    print(f"{'controller':<18} {'episodes':>8} {'identical':>9} {'max pos m':>10} {'max N':>10}")
    for name, (n, same, pos, force) in sorted(worst.items()):
        print(f"{name:<18} {n:>8} {same:>9} {pos:>10.3g} {force:>10.3g}")
    bad = missing or any(max(pos, force) > tol for _, _, pos, force in worst.values())
    print(
        "IDENTICAL"
        if not bad and all(r[0] == r[1] for r in worst.values())
        else ("WITHIN TOLERANCE" if not bad else "DIFFERENT")
    )
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.identity_check")
    parser.add_argument("action", choices=("record", "compare"))
    parser.add_argument("--out", required=True, help="folder of the reference episodes")
    parser.add_argument("--scenarios", type=int, default=10, help="first N per family (10)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tol", type=float, default=0.0, help="m and N (default: bit-identity)")
    args = parser.parse_args(argv)
    if not 1 <= args.scenarios <= 50 or not 1 <= args.workers <= 16:
        parser.error("--scenarios must be in 1..50 and --workers in 1..16")
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    jobs = _jobs(args.scenarios, controllers)
    if args.action == "record":
        record(Path(args.out), jobs, args.workers)
        return 0
    return compare(Path(args.out), jobs, args.workers, args.tol)


if __name__ == "__main__":
    sys.exit(main())
