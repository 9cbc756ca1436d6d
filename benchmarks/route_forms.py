"""Which form of the learned route the NMPC should follow, measured against demonstrations.

For each demonstration of a dataset's split, three routes from its start to its target:

* ``geometric``: ``cost_to_go``'s shortest free-water path (:class:`mpc.cost_to_go.GeodesicMap`);
* ``learned``: the least-cost path under the learned route cost on the same fine lattice (the
  zero-temperature limit of the soft value: what ``cost_to_go``'s ``learned_route`` follows);
* ``soft``: the soft value's own route on the coarse training lattice
  (:func:`irl.route.greedy_route`, the MaxEnt policy's likeliest move at every cell).

Each is scored by its distance to the demonstrated path (modified Hausdorff, m, both resampled
every 5 cm; median over demonstrations) and by its lane share (of its length
where the lane applies, the share in the starboard half, :func:`asv.rules.lane_applies`; mean
over the demonstrations that meet the lane), beside the demonstration's own.

    python -m benchmarks.route_forms --data DIR --route irl/models/route-rules.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np
import shapely
import torch

from asv.dataset import load
from asv.rules import DEFAULT_RULES, goal_direction, in_starboard_half, lane_applies
from irl.metrics import modified_hausdorff
from irl.route import BasinMDP, greedy_route, load_route
from mpc.costs import CostToGo

FORMS = ("geometric", "learned", "soft")


def _resample(points: np.ndarray, step: float = 0.05) -> np.ndarray:
    line = shapely.LineString(points)
    n = max(2, int(line.length / step) + 1)
    return shapely.get_coordinates(
        shapely.line_interpolate_point(line, np.linspace(0, line.length, n))
    )


def path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Modified Hausdorff distance (m) between the paths a and b, each resampled every 5 cm
    (:func:`irl.metrics.modified_hausdorff`, the measure ``asvdock evaluate`` reports)."""
    pa, pb = (torch.as_tensor(_resample(p), dtype=torch.float64) for p in (a, b))
    return float(modified_hausdorff(pa, pb))


def lane_share(scenario, points: np.ndarray) -> float | None:
    """Share of the path's length where the lane applies that lies in the starboard half."""
    xy = _resample(points)
    direction = goal_direction(scenario, xy[:, 0])
    counted = lane_applies(scenario, xy[:, 0], xy[:, 1], direction, DEFAULT_RULES.lane)
    if not counted.any():
        return None
    return float(np.mean(in_starboard_half(xy[counted, 1], direction[counted])))


def measure(data: str, route: str, split: str = "test", limit: int | None = None) -> dict:
    """Per form over the split's docked demonstrations: median distance, mean lane share."""
    model = load_route(route)
    geometric, learned = CostToGo(), CostToGo(learned_route=route)
    rows: dict[str, dict[str, list[float]]] = {
        f: {"distance_m": [], "lane_share": []} for f in (*FORMS, "demonstration")
    }
    for demo in load(data, split)[:limit]:
        if demo.outcome != "docked":
            continue
        scenario = demo.scenario
        shown = demo.eta[:, :2]
        x, y = float(shown[0, 0]), float(shown[0, 1])
        mdp = BasinMDP.build(scenario, model.resolution)
        paths = {
            "geometric": geometric.geodesic_map(scenario).path(x, y),
            "learned": learned.geodesic_map(scenario).path(x, y),
            "soft": greedy_route(mdp, model.cost(mdp.features), mdp.cell(x, y)),
            "demonstration": shown,
        }
        for form, path in paths.items():
            rows[form]["distance_m"].append(path_distance(path, shown))
            share = lane_share(scenario, path)
            if share is not None:
                rows[form]["lane_share"].append(share)
    # The distance's median; the lane share's mean: most routes never meet the lane or keep it
    # whole, so its median says 1.0 of nearly any route.
    return {
        form: {
            "distance_m": round(statistics.median(cols["distance_m"]), 3),
            "lane_share": round(statistics.fmean(cols["lane_share"]), 3)
            if cols["lane_share"]
            else None,
            "n": len(cols["distance_m"]),
            "n_lane": len(cols["lane_share"]),
        }
        for form, cols in rows.items()
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    parser.add_argument("--route", required=True, help="route model (name or file)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--json", help="write the medians here")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    table = measure(args.data, args.route, args.split, args.limit)
    print("| route | distance to the demonstration (m, median) | lane share (mean) | n | n lane |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for form, row in table.items():
        print(
            f"| {form} | {row['distance_m']} | {row['lane_share']} | {row['n']} | {row['n_lane']} |"
        )
    print(f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(table, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
