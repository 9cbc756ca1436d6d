"""Seeded traffic for a scenario: who moves where, drawn so that every plan is sailable.

:func:`with_traffic` gives a scenario ``n`` moving vessels (:mod:`asv.traffic`), all drawn
from ``numpy.random.default_rng((seed, TRAFFIC_STREAM))`` (``seed`` defaults to the scenario's
own), so the same scenario, count and seed always give the same traffic, and the scenario
records the seed beside the plans.

What is drawn, per vessel (kind probabilities 1/2, 1/4, 1/4; a kind the harbour cannot take is
redrawn):

* ``transit``: along the waterway east or west at 0.1-0.4 m/s on its own starboard half's
  centre line (right-hand traffic: going east, the south half), to the end of the basin, where
  it leaves the harbour. It sets off within 5 s from where it passes the goal bay's mouth
  4-25 s later (so that it meets the docking vessel on its way; from the start of its lane
  at the farthest); one in three stops for 5-20 s on the way.
* ``leave``: out of a free bay (bow out, not the goal bay) after 0-40 s, across to its lane and
  away; ``enter``: in from the end of the basin along its lane, into a free bay that is not the
  goal, where it stays.
* Hulls 1.4-2.2 m long (at most the bay depth less 0.4 m), beam 0.35-0.42 of the length.

A draw is kept only if it is sailable and fair: its hull, swept along the path every 0.1 m,
stays :data:`STATIC_CLEARANCE_M` clear of every obstacle and inside the basin; over the first
:data:`SPAWN_WINDOW_S` it stays :data:`SPAWN_CLEARANCE_M` from the docking vessel's spawn
footprint; and, moving on its plan, it never comes within :data:`TRAFFIC_CLEARANCE_M` of a
vessel drawn before it (checked every 0.5 s). After :data:`MAX_TRIES` rejected draws the
vessel is left out: a cluttered harbour may get fewer vessels than asked (the scenario holds
those it got).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.traffic import MAX_TRAFFIC, TrafficVessel

TRAFFIC_STREAM = 4
MAX_TRIES = 40
STATIC_CLEARANCE_M = 0.05
SPAWN_CLEARANCE_M = 2.0
SPAWN_WINDOW_S = 6.0
TRAFFIC_CLEARANCE_M = 0.3
#: s, how long the pairwise check between drawn vessels looks ahead.
CHECK_HORIZON_S = 200.0


def with_traffic(scenario: Scenario, n: int, seed: int | None = None) -> Scenario:
    """``scenario`` with ``n`` drawn traffic vessels (fewer where the harbour has no room),
    after those it already has (a harbour file's ``[[traffic]]``).

    Parameters
    ----------
    scenario : Scenario
    n : int
        0..:data:`asv.traffic.MAX_TRAFFIC`; 0 returns the scenario unchanged.
    seed : int, optional
        Traffic seed; the scenario's own seed when omitted.

    Raises
    ------
    ConfigurationError
        ``n`` or ``seed`` out of range.
    """
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= MAX_TRAFFIC:
        raise ConfigurationError(f"traffic must be an integer in 0..{MAX_TRAFFIC}, got {n!r}")
    if n == 0:
        return scenario
    seed = scenario.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigurationError(f"a traffic seed must be an integer >= 0, got {seed!r}")
    if len(scenario.traffic) + n > MAX_TRAFFIC:
        raise ConfigurationError(
            f"{len(scenario.traffic)} vessels of the harbour and {n} drawn exceed {MAX_TRAFFIC}"
        )
    rng = np.random.default_rng((seed, TRAFFIC_STREAM))
    drawer = _Drawer(scenario)
    # A harbour file's own vessels come first; the drawn ones keep clear of them.
    vessels: list[TrafficVessel] = list(scenario.traffic)
    for _ in range(n):
        for _ in range(MAX_TRIES):
            vessel = drawer.draw(rng)
            if vessel is not None and drawer.fair(vessel, vessels):
                vessels.append(vessel)
                break
    return dataclasses.replace(scenario, traffic=tuple(vessels), traffic_seed=int(seed))


class _Drawer:
    """The geometry a scenario's draws share: lanes, ends, free bays, the spawn footprint."""

    def __init__(self, scenario: Scenario) -> None:
        cfg = scenario.config
        self.scenario = scenario
        self.half = cfg.waterway_width / 2
        x_lo, _, x_hi, _ = cfg.bounds
        self.x_ends = (x_lo + cfg.wall_thickness, x_hi - cfg.wall_thickness)
        self.bays = [
            b
            for b in scenario.bays
            if b.index not in scenario.occupied and b.index != scenario.goal_bay
        ]
        self.spawn = scenario.footprint(scenario.spawn)
        self.basin = shapely.box(*cfg.bounds)
        self.max_length = min(2.2, cfg.bay_depth - 0.4, cfg.bay_width * 2)

    def lane_y(self, direction: int) -> float:
        """Centre line of the starboard half for travel ``direction`` (+1 east)."""
        return -direction * self.half / 2

    def end_x(self, direction: int, length: float) -> float:
        """Where a vessel going ``direction`` reaches the end of the basin (bow short of it)."""
        return self.x_ends[direction > 0] - direction * (0.5 * length + 0.3)

    def draw(self, rng: np.random.Generator) -> TrafficVessel | None:
        """One vessel of a drawn kind, or None where that draw does not sail."""
        kind = str(rng.choice(("transit", "transit", "leave", "enter")))
        length = float(rng.uniform(1.4, max(1.4, self.max_length)))
        size = {"length": length, "beam": length * float(rng.uniform(0.35, 0.42))}
        speed = float(rng.uniform(0.1, 0.4))
        direction = int(rng.choice((-1, 1)))
        if kind == "transit":
            vessel = self._transit(rng, direction, speed, size)
        elif not self.bays:
            return None
        else:
            bay = self.bays[int(rng.integers(len(self.bays)))]
            vessel = self._bay(kind, rng, bay, direction, speed, size)
        return vessel if self.sailable(vessel) else None

    def _transit(self, rng, direction: int, speed: float, size: dict) -> TrafficVessel:
        y = self.lane_y(direction)
        x_end = self.end_x(direction, size["length"])
        x_start = self.end_x(-direction, size["length"])
        # Timed to pass the goal bay's mouth 4-25 s after it sets off (while the docking
        # vessel is on its way there), from no farther back than the start of its lane.
        x_goal = self.scenario.target[0]
        x0 = x_goal - direction * speed * float(rng.uniform(4.0, 25.0))
        if (x0 - x_start) * direction < 0:
            x0 = x_start
        if (x_end - x0) * direction < 2.0:
            x0 = x_end - direction * 2.0
        path = ((x0, y), (x_end, y))
        pause = None
        if rng.uniform() < 1 / 3:
            pause = float(rng.uniform(0.2, 0.8)) * abs(x_end - x0)
        pause_s = float(rng.uniform(5.0, 20.0)) if pause is not None else 0.0
        return TrafficVessel(
            "transit", path, speed, **size, start_s=float(rng.uniform(0.0, 5.0)),
            pause_at_m=pause, pause_s=pause_s, vanish=True,
        )  # fmt: skip

    def _bay(self, kind: str, rng, bay, direction: int, speed: float, size: dict) -> TrafficVessel:
        bx, by, _ = bay.target
        y_lane = self.lane_y(direction)
        mouth = (bx, bay.side * (self.half - 1.2))
        turn = (bx + direction * 1.5, y_lane)
        if kind == "leave":
            end = (self.end_x(direction, size["length"]), y_lane)
            path = ((bx, by), mouth, turn, end)
            start = float(rng.uniform(0.0, 40.0))
            return TrafficVessel("leave", path, speed, **size, start_s=start, vanish=True)
        start_x = self.end_x(-direction, size["length"])
        approach = (bx - direction * 1.5, y_lane)
        if (approach[0] - start_x) * direction <= 0.5:
            approach = (start_x + direction * 0.5, y_lane)
        path = ((start_x, y_lane), approach, mouth, (bx, by))
        start = float(rng.uniform(0.0, 20.0))
        return TrafficVessel("enter", path, speed, **size, start_s=start, vanish=False)

    def sailable(self, vessel: TrafficVessel) -> bool:
        """The hull swept along the whole path stays clear of the obstacles, in the basin."""
        union = self.scenario.obstacle_union
        steps = max(2, int(math.ceil(vessel.path_length / 0.1)) + 1)
        for s in np.linspace(0.0, vessel.path_length, steps):
            hull = vessel.hull(vessel.pose(s))
            if not self.basin.contains(hull) or union.distance(hull) < STATIC_CLEARANCE_M:
                return False
        return True

    def fair(self, vessel: TrafficVessel, others: list[TrafficVessel]) -> bool:
        """Clear of the spawn footprint at first, and of the vessels drawn before it."""
        for t in np.arange(0.0, SPAWN_WINDOW_S + 1e-9, 0.5):
            hull = vessel.hull(vessel.pose_at_time(t))
            if hull.distance(self.spawn) < SPAWN_CLEARANCE_M:
                return False
        for t in np.arange(0.0, CHECK_HORIZON_S, 0.5):
            if not vessel.present_at(t):
                break
            hull = vessel.hull(vessel.pose_at_time(t))
            for other in others:
                if other.present_at(t):
                    if hull.distance(other.hull(other.pose_at_time(t))) < TRAFFIC_CLEARANCE_M:
                        return False
        return True
