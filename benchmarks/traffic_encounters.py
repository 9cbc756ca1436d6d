"""Constructed crossing encounters: does an NMPC keep clear of a vessel that will not yield?

For each paper test scenario, the controller first docks without traffic, with its traffic
rows off. The vessel's position at 35 % of that episode's time marks the crossing point.
Then a 1.8 m x 0.7 m vessel that does not yield is sent east along that point's y at
0.3 m/s, timed to be there at that moment. The scenario is flown twice, with the traffic
rows off and on. Per run the script prints the outcome, the duration and the least hull
distance to the vessel (docs/traffic.md, "Measured").

    python -m benchmarks.traffic_encounters --controller mpc-handcrafted --scenarios 6
"""

from __future__ import annotations

import argparse
import dataclasses

from asv.dataset import scenario_seed
from asv.harbour import make_scenario
from asv.metrics import min_traffic_distance
from asv.sim import PlantConfig, run_episode
from asv.traffic import TrafficVessel
from mpc.controller import make_controller

SPEED = 0.3  # m/s of the crossing vessel
AT = 0.35  # share of the traffic-free episode's time where the ways cross


def crossing(scenario, episode) -> TrafficVessel:
    """The vessel that crosses ``episode``'s way at :data:`AT` of its time."""
    k = int(AT * len(episode.t))
    t_star, (px, py) = float(episode.t[k]), episode.eta[k, :2]
    x0 = max(px - SPEED * t_star, scenario.config.bounds[0] + 1.5)
    x1 = min(scenario.config.bounds[2] - 1.5, px + 6.0)
    start = max(0.0, t_star - (px - x0) / SPEED)
    return TrafficVessel(
        "transit", ((x0, py), (x1, py)), SPEED, length=1.8, beam=0.7, yields=False, start_s=start
    )


def rows_off(controller):
    """A controller of ``controller``'s variant with its traffic rows off."""
    cfg = controller.spec.mpc
    constraints = dataclasses.replace(cfg.constraints, traffic="off")
    return make_controller(
        dataclasses.replace(controller.spec, mpc=dataclasses.replace(cfg, constraints=constraints))
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="mpc-handcrafted")
    p.add_argument("--scenarios", type=int, default=6, help="first N paper test scenarios")
    p.add_argument("--max-time", type=float, default=80.0)
    args = p.parse_args(argv)
    on = make_controller(args.controller)
    off = rows_off(on)
    plant = PlantConfig(max_time=args.max_time)
    for index in range(args.scenarios):
        scenario = make_scenario(scenario_seed(0, "test", index))
        free = run_episode(scenario, off, plant)
        busy = dataclasses.replace(scenario, traffic=(crossing(scenario, free),))
        cells = []
        for label, controller in (("rows off", off), ("rows on", on)):
            ep = run_episode(busy, controller, plant)
            d = min_traffic_distance(busy, ep)
            cells.append(f"{label}: {ep.outcome} {ep.duration:.1f} s, least {d:.2f} m")
        print(
            f"scenario {index} (free: {free.outcome} {free.duration:.1f} s) | " + " | ".join(cells)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
