"""The overhead of the Ray engine against the local process pool, on one small job set.

Run ``python -m benchmarks.engine_speed [--scenarios 4] [--workers 2] [--repeats 3]``. Each
repetition runs the same benchmark afresh into a temporary directory with each engine, as
``asvdock bench --fresh --no-figures`` does, and takes the wall time of the whole call
(``time.perf_counter``): for Ray that includes starting and stopping the local runtime, for the
pool starting the worker processes. Reported: the median over the repetitions of each, their
difference, the time to start and stop a local Ray runtime alone (no tasks), and the load
average before each run (the machine may be shared). The rows of the two engines are checked
equal (non-timing fields).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

from benchmarks.docking import BenchConfig, comparable, run_benchmark, run_episodes
from benchmarks.ray_engine import RayEngine


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=4)
    parser.add_argument("--controllers", default="mpc-handcrafted")
    parser.add_argument("--max-time", type=float, default=40.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)

    config = BenchConfig(
        scenarios=args.scenarios,
        controllers=tuple(c for c in args.controllers.split(",") if c),
        max_time=args.max_time,
    )
    walls: dict[str, list[float]] = {"local": [], "ray": []}
    load: dict[str, list[float]] = {"local": [], "ray": []}
    ray_start_stop: list[float] = []
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            for engine in ("local", "ray"):
                out = f"{tmp}/{engine}{repeat}"
                load[engine].append(os.getloadavg()[0])
                start = time.perf_counter()
                run_benchmark(
                    config,
                    out,
                    workers=args.workers,
                    progress=False,
                    fresh=True,
                    figures=False,
                    engine=engine,
                )
                walls[engine].append(time.perf_counter() - start)
                records = run_episodes(config, out, workers=1, progress=False).records
                rows.setdefault(engine, [comparable(r) for r in records])
                print(f"repeat {repeat} {engine}: {walls[engine][-1]:.1f} s", flush=True)
            start = time.perf_counter()
            with RayEngine(args.workers):
                pass
            ray_start_stop.append(time.perf_counter() - start)
    medians = {k: statistics.median(v) for k, v in walls.items()}
    result = {
        "scenarios": args.scenarios,
        "rows": list(config.rows),
        "episodes": len(rows["local"]),
        "workers": args.workers,
        "repeats": args.repeats,
        "wall_s": walls,
        "wall_s_median": medians,
        "ray_overhead_s": medians["ray"] - medians["local"],
        "ray_start_stop_s": ray_start_stop,
        "ray_start_stop_s_median": statistics.median(ray_start_stop),
        "load_average_1min_before": load,
        "same_rows": rows["local"] == rows["ray"],
    }
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
