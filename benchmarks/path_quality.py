"""How hard are a family's demonstrations? RRT* against the exact shortest path, and the expert.

For scenarios ``0..n-1`` of the test split of dataset seed ``--seed`` (the scenarios
``asvdock generate --family F --seed S`` records, attempt 0), this measures:

* the share of scenarios whose **exact shortest path** (:mod:`asv.shortest_path`, the
  planner's configuration space) from the spawn to the pre-docking point bends (has at least one
  interior vertex): the demonstrations that teach a way round something;
* RRT*'s length ratio to that path (median, 90th percentile, max), RRT* run exactly as the
  expert runs it (10,000 iterations), and the bracket of the exact length (inner and outer
  corner polygons);
* the expert's outcomes when it flies the first ``--episodes`` scenarios (``run_episode``, calm
  water), within ``--max-time`` and within the 150 s default limit, and the duration of its
  reference.

Run ``python -m benchmarks.path_quality --family varied --n 50 --seed 11 --episodes 30``;
docs/harbours.md has the numbers.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter

import numpy as np

DEFAULT_LIMIT = 150.0  # s, the episode limit of asvdock generate and bench for the paper family


def measure(
    family: str,
    n: int,
    seed: int,
    episodes: int,
    max_time: float,
    harbour=None,
    progress: bool = True,
) -> dict:
    """The measurements of the module docstring, per scenario and summarised."""
    from asv.dataset import scenario_seed
    from asv.expert import RrtStarPdExpert
    from asv.families import draw_varied, family_of_index, scenario_for
    from asv.planner import PlannerConfig, plan_path, pre_docking_point
    from asv.shortest_path import planner_free_space
    from asv.sim import PlantConfig, run_episode

    planner = PlannerConfig()
    rows = []
    rejected: Counter = Counter()
    for i in range(n):
        s = scenario_seed(seed, "test", i)
        scenario = scenario_for(family, s, i, harbour)
        if harbour is None and family_of_index(family, i) == "varied":
            rejected.update(draw_varied(s).rejected)
        start, approach = scenario.spawn[:2], pre_docking_point(scenario, planner.approach_distance)
        exact = planner_free_space(scenario, planner).path(start, approach)
        lower = planner_free_space(scenario, planner, outer=False).path(start, approach).length
        row = {
            "index": i,
            "scenario_seed": s,
            "family": scenario.family,
            "exact_m": exact.length,
            "exact_lower_m": lower,
            "bends": exact.bends,
            "spawn_speed_mps": math.hypot(*scenario.spawn_velocity[:2]),
        }
        t0 = time.perf_counter()
        if i < episodes:
            expert = RrtStarPdExpert()
            episode = run_episode(scenario, expert, PlantConfig(max_time=max_time))
            plan = expert.diagnostics.plan
            row.update(
                outcome=episode.outcome,
                duration_s=episode.duration,
                reference_s=float(expert.diagnostics.reference.duration)
                if expert.diagnostics.reference is not None
                else None,
            )
        else:
            plan = plan_path(scenario, planner)
        row["rrt_m"] = plan.rrt_cost
        row["ratio"] = plan.rrt_cost / exact.length if exact.length > 0 else 1.0
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if progress:
            print(
                f"{i:3d} {scenario.family:8s} exact {exact.length:6.2f} m bends {exact.bends} "
                f"ratio {row['ratio']:.4f} {row.get('outcome', '')} "
                f"{row.get('duration_s', 0.0):.1f} s",
                file=sys.stderr,
                flush=True,
            )
    return {"rows": rows, "summary": summarise(rows, max_time), "rejected": dict(rejected)}


def summarise(rows: list[dict], max_time: float) -> dict:
    """Shares, ratio quantiles and the expert's outcomes over ``rows``."""
    ratio = np.array([r["ratio"] for r in rows])
    exact = np.array([r["exact_m"] for r in rows])
    gap = np.array(
        [(r["exact_m"] - r["exact_lower_m"]) / r["exact_m"] for r in rows if r["exact_m"]]
    )
    flown = [r for r in rows if "outcome" in r]
    outcomes = Counter(r["outcome"] for r in flown)
    within = sum(r["outcome"] == "docked" and r["duration_s"] <= DEFAULT_LIMIT for r in flown)
    refs = np.array([r["reference_s"] for r in flown if r.get("reference_s") is not None])
    return {
        "scenarios": len(rows),
        "bending_share": float(np.mean([r["bends"] > 0 for r in rows])),
        "exact_m": {
            "median": float(np.median(exact)),
            "p90": float(np.percentile(exact, 90)),
            "max": float(exact.max()),
        },
        "ratio": {
            "median": float(np.median(ratio)),
            "p90": float(np.percentile(ratio, 90)),
            "max": float(ratio.max()),
            "min": float(ratio.min()),
        },
        "outer_minus_inner_max": float(gap.max()) if len(gap) else 0.0,
        "episodes": len(flown),
        "outcomes": dict(sorted(outcomes.items())),
        "max_time_s": max_time,
        "docked_within_150s": int(within),
        "reference_s": {"median": float(np.median(refs)), "max": float(refs.max())}
        if len(refs)
        else None,
    }


def markdown(result: dict, family: str) -> str:
    s = result["summary"]
    r, e = s["ratio"], s["exact_m"]
    lines = [
        "| family | scenarios | bending share | exact length median / p90 / max (m) | "
        "RRT* / exact median / p90 / max | expert episodes | docked | docked within 150 s |",
        "|---|---|---|---|---|---|---|---|",
        f"| {family} | {s['scenarios']} | {s['bending_share']:.2f} | {e['median']:.1f} / "
        f"{e['p90']:.1f} / {e['max']:.1f} | {r['median']:.4f} / {r['p90']:.4f} / {r['max']:.4f} | "
        f"{s['episodes']} | {s['outcomes'].get('docked', 0)} | {s['docked_within_150s']} |",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from asv.cli import check_json_option, seed_arg, write_json
    from asv.errors import AsvError

    p = argparse.ArgumentParser(prog="python -m benchmarks.path_quality", description=__doc__)
    p.add_argument("--family", default="varied", choices=("paper", "varied", "mixed"))
    p.add_argument("--harbour", metavar="FILE", help="a TOML harbour instead of --family")
    p.add_argument("--n", type=int, default=50, help="scenarios (default: %(default)s)")
    p.add_argument("--seed", type=seed_arg, default=0, help="dataset seed (default: 0)")
    p.add_argument("--episodes", type=int, default=30, help="expert episodes (default: 30)")
    p.add_argument("--max-time", type=float, default=300.0, help="episode limit, s")
    p.add_argument("--json", help="write rows and summary here")
    args = p.parse_args(argv)
    try:
        check_json_option(args.json)
        harbour = None
        if args.harbour:
            from asv.harbour_file import load_harbour

            harbour = load_harbour(args.harbour)
        result = measure(args.family, args.n, args.seed, args.episodes, args.max_time, harbour)
    except AsvError as exc:
        print(f"path_quality: error: {exc}", file=sys.stderr)
        return 2
    name = harbour.name if harbour is not None else args.family
    print(markdown(result, name))
    print(f"rejected draws: {result['rejected']}; outcomes {result['summary']['outcomes']}")
    result["command"] = "python -m benchmarks.path_quality " + " ".join(argv or sys.argv[1:])
    write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
