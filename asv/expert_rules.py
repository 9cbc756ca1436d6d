"""The harbour-master expert, ``expert-rules``: the paper's expert flown the way a skipper would.

It is :class:`asv.expert.RrtStarPdExpert` (OMPL RRT*, 10,000 iterations, PD tracking, the same
replanning) with each step of its plan changed by the harbour rules (:mod:`asv.rules`):

* **Planning**, still RRT*: the objective is path length plus ``lane_weight`` times the length
  run in the wrong half of the waterway where the lane applies (:class:`RulesObjective`, an
  OMPL :class:`~ompl.base.OptimizationObjective`), and the checker keeps the rules' clearance
  from vessels on top of the planner's margin (:attr:`asv.planner.PlannerConfig.vessel_margin`).
  RRT* ends at the rules' set-up point on the bay axis. A spawn already inside the clearance
  plans with the clearance it has; a harbour where the clearance or the set-up point leaves no
  way plans without them (both recorded in :class:`RulesDiagnostics`).
* **Reference**: :data:`RULES_REFERENCE` (limited on arcs by lateral acceleration and yaw rate,
  scaled down by the thrust check as before) capped in the slow zones at
  ``slow_zone_fraction`` of their limit, so that the PD's tracking error stays under it.

The paper's ``expert`` is unchanged and stays the default of every dataset.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import shapely
from ompl import base as ob

from asv.controllers import register
from asv.errors import ConfigurationError, PlanningFailure
from asv.expert import RrtStarPdExpert
from asv.harbour import Scenario
from asv.planner import (
    EdgeChecker,
    PlannedPath,
    PlannerConfig,
    make_edge_checker,
    plan_path,
    pre_docking_point,
)
from asv.reference import Reference, ReferenceConfig, build_reference
from asv.rules import (
    DEFAULT_RULES,
    HarbourRules,
    lane_applies,
    point_clearance_to_vessels,
    slow_zone,
)
from asv.vessel import CYBERSHIP_II, VesselParams

#: The rules expert's reference limits: the paper's, with a cruise speed of 0.4 m/s where the
#: path is straight (the paper's 0.3), setting off at once and turning to the path on the way
#: (the paper's turns on the spot first). Faster turns are out of reach: 0.2 rad/s on an arc
#: needs 1.4 times the sway force limit (Y_r r), and 0.05 m/s^2 of surge acceleration alone
#: uses 65 % of the surge limit, so the thrust check scales such a profile down below the
#: paper's (measured: 0.2 m/s cruise). The slow zones cap it further.
RULES_REFERENCE = ReferenceConfig(max_speed=0.4, turn_while_moving=True)


@dataclass(frozen=True)
class RulesPlanning:
    """How the rules enter the plan (the rules themselves are :class:`asv.rules.HarbourRules`)."""

    lane_weight: float = 5.0  # extra cost per m run in the wrong half where the lane applies
    lane_margin_m: float = 0.3  # m of the starboard half beside the centre line counted wrong
    resolution_m: float = 0.1  # m, lattice along the waterway of where the lane applies
    slow_zone_fraction: float = 0.85  # reference speed in a slow zone, share of its limit

    def __post_init__(self) -> None:
        checks = {
            "lane_weight": 0.0 <= self.lane_weight <= 100.0,
            "lane_margin_m": 0.0 <= self.lane_margin_m <= 10.0,
            "resolution_m": 0.01 <= self.resolution_m <= 1.0,
            "slow_zone_fraction": 0.0 < self.slow_zone_fraction <= 1.0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise ConfigurationError(f"RulesPlanning.{name} out of range: {value!r}")


class LaneCost:
    """The lane rule's cost density: 1 where a vessel bound for the goal is in the wrong half
    of the waterway (or within ``lane_margin_m`` of the centre line) and the lane applies
    (:func:`asv.rules.lane_applies`), else 0.

    The direction of travel at x is towards the goal (:func:`asv.rules.goal_direction`), so
    the density is a function of position alone, and RRT* can integrate it along an edge.
    Where it is 1 is a few boxes: for each side of the goal, the runs of x (on a lattice of
    ``resolution_m``) where the lane applies, times the wrong half's y range. An edge's
    integral is then its length inside the boxes, exact for the boxes (Liang-Barsky
    clipping), which is what makes a Python objective affordable at RRT*'s ~10^6 calls.
    """

    def __init__(self, scenario: Scenario, rules: HarbourRules, planning: RulesPlanning) -> None:
        x0, _, x1, _ = scenario.config.bounds
        res = planning.resolution_m
        half, margin = scenario.config.waterway_width / 2, planning.lane_margin_m
        xs = np.arange(x0, x1 + 0.5 * res, res)
        goal_x = scenario.target[0]
        boxes = []
        for direction, side in ((1.0, xs <= goal_x), (-1.0, xs > goal_x)):
            # The lane's own test at a point in the waterway's middle: it depends on x alone
            # there (the y test only bounds the waterway, which the boxes' y range does).
            applies = side & lane_applies(scenario, xs, np.zeros_like(xs), direction, rules.lane)
            y_lo, y_hi = (-margin, half) if direction > 0 else (-half, margin)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], applies.astype(int), [0]])))
            for start, stop in zip(edges[::2], edges[1::2], strict=True):
                lo = max(xs[start] - res / 2, x0)
                hi = min(xs[stop - 1] + res / 2, x1)
                boxes.append((float(lo), float(hi), float(y_lo), float(y_hi)))
        self.boxes = tuple(boxes)  # (x_lo, x_hi, y_lo, y_hi) m, where the density is 1

    def __call__(self, x: float, y: float) -> float:
        """The density at (x, y): 1 inside a box, else 0."""
        return float(any(a <= x <= b and c <= y <= d for a, b, c, d in self.boxes))

    def density(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The density at arrays of points (any shape, broadcast): 1 inside a box, else 0."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        inside = np.zeros(x.shape, dtype=bool)
        for a, b, c, d in self.boxes:
            inside |= (x >= a) & (x <= b) & (y >= c) & (y <= d)
        return inside.astype(float)

    def integral(self, ax: float, ay: float, bx: float, by: float) -> float:
        """Length (m) of the segment a-b inside the boxes: the density's integral along it."""
        # RRT*'s hot path (~10^6 calls a plan): a bounding-box test first, conditional
        # expressions rather than min/max calls.
        dx, dy = bx - ax, by - ay
        lo_x, hi_x = (ax, bx) if ax <= bx else (bx, ax)
        lo_y, hi_y = (ay, by) if ay <= by else (by, ay)
        total = 0.0
        for x_lo, x_hi, y_lo, y_hi in self.boxes:
            if hi_x < x_lo or lo_x > x_hi or hi_y < y_lo or lo_y > y_hi:
                continue
            t0, t1 = 0.0, 1.0
            if dx != 0.0:
                ta, tb = (x_lo - ax) / dx, (x_hi - ax) / dx
                if ta > tb:
                    ta, tb = tb, ta
                t0 = ta if ta > t0 else t0
                t1 = tb if tb < t1 else t1
            if dy != 0.0:
                ta, tb = (y_lo - ay) / dy, (y_hi - ay) / dy
                if ta > tb:
                    ta, tb = tb, ta
                t0 = ta if ta > t0 else t0
                t1 = tb if tb < t1 else t1
            if t1 > t0:
                total += t1 - t0
        return total * math.hypot(dx, dy)


class RulesObjective(ob.OptimizationObjective):
    """RRT*'s objective: path length plus ``weight`` times the lane cost's integral, m."""

    def __init__(self, si: ob.SpaceInformation, lane: LaneCost, weight: float) -> None:
        super().__init__(si)
        self._lane, self._weight = lane, weight
        self.setCostThreshold(ob.Cost(0.0))  # never satisfied early: run every iteration

    def stateCost(self, state) -> ob.Cost:  # noqa: N802 (OMPL's name)
        return ob.Cost(0.0)

    def motionCost(self, s1, s2) -> ob.Cost:  # noqa: N802 (OMPL's name)
        ax, ay, bx, by = s1[0], s1[1], s2[0], s2[1]
        length = math.hypot(bx - ax, by - ay)
        if self._weight == 0.0:
            return ob.Cost(length)
        return ob.Cost(length + self._weight * self._lane.integral(ax, ay, bx, by))


@dataclass
class RulesDiagnostics:
    """What the rules changed in the last plan (besides :class:`asv.expert.ExpertDiagnostics`)."""

    vessel_margin_m: float = 0.0  # m kept from vessels on top of the planner's margin
    # The rules the last plan gave up because they left no way: () or some of "approach"
    # (the set-up point), "clearance" (the vessel margin).
    relaxed: tuple[str, ...] = ()


class RulesExpert(RrtStarPdExpert):
    """``expert-rules``: RRT* with the rules' costs and clearance, a faster reference capped in
    the slow zones, PD tracking (see the module docstring)."""

    name = "expert-rules"

    def __init__(
        self,
        vessel: VesselParams = CYBERSHIP_II,
        planner: PlannerConfig | None = None,
        reference: ReferenceConfig | None = None,
        rules: HarbourRules = DEFAULT_RULES,
        planning: RulesPlanning | None = None,
        **options,
    ) -> None:
        planner = planner or PlannerConfig()
        if rules.approach.enabled:
            planner = dataclasses.replace(planner, approach_distance=rules.approach.setup_m)
        super().__init__(vessel, planner, reference or RULES_REFERENCE, **options)
        self.rules = rules
        self.planning = planning or RulesPlanning()
        self.rules_diagnostics = RulesDiagnostics()
        self._lane: LaneCost | None = None
        self._zone = None

    def _make_checker(self, scenario: Scenario) -> EdgeChecker:
        self._lane = LaneCost(scenario, self.rules, self.planning)
        self._zone = slow_zone(scenario, self.rules.slow_zone)
        if not self._zone.is_empty:
            shapely.prepare(self._zone)
        wanted = 0.0
        if self.rules.clearance.enabled:
            wanted = max(0.0, self.rules.clearance.vessels_m - self.planner_config.safety_margin)
        plain = make_edge_checker(scenario, self.planner_config)
        if wanted == 0.0:
            self.rules_diagnostics = RulesDiagnostics()
            return plain
        # A spawn closer to a vessel than the rule asks plans with the clearance it has (less
        # the lattice's lookup error), so that RRT* can start.
        config = dataclasses.replace(self.planner_config, vessel_margin=wanted)
        checker = make_edge_checker(scenario, config)
        x, y = scenario.spawn[0], scenario.spawn[1]
        if not checker.point_valid(x, y):
            have = point_clearance_to_vessels(scenario, x, y) - checker.required
            have -= checker.min_step + checker.field.lookup_error + 1e-3
            config = dataclasses.replace(config, vessel_margin=min(wanted, max(0.0, have)))
            checker = make_edge_checker(scenario, config)
        # Where the clearance closes the only way (a buoy chain beside an alongside vessel),
        # keep as much of it as the way allows: the largest of four steps down to none for
        # which spawn and set-up point are connected through free water (a lattice test, far
        # cheaper than an RRT* run that fails).
        margin = config.vessel_margin
        for step in (margin, 0.75 * margin, 0.5 * margin, 0.25 * margin):
            candidate = make_edge_checker(scenario, dataclasses.replace(config, vessel_margin=step))
            ends = self._approach_points(scenario)
            if any(_connected(candidate, scenario.spawn[:2], end) for end in ends):
                config, checker = dataclasses.replace(config, vessel_margin=step), candidate
                break
        else:
            config, checker = dataclasses.replace(config, vessel_margin=0.0), plain
        self.rules_diagnostics = RulesDiagnostics(vessel_margin_m=config.vessel_margin)
        self._plain_checker = plain
        return checker

    def _approach_points(self, scenario: Scenario) -> list[tuple[float, float]]:
        """Where RRT* may end: the rules' set-up point, and the paper's approach point that
        :meth:`_plan` falls back to when clutter blocks the set-up point."""
        distances = {self.planner_config.approach_distance, PlannerConfig().approach_distance}
        return [pre_docking_point(scenario, d) for d in sorted(distances, reverse=True)]

    def _objective(self, si: ob.SpaceInformation) -> RulesObjective:
        return RulesObjective(si, self._lane, self.planning.lane_weight)

    def _plan(self, scenario: Scenario, checker: EdgeChecker) -> PlannedPath:
        """RRT* with the rules; where they leave no way, with as few of them given up as can.

        Clutter may block the set-up point (the harbour families keep the paper's 1.3 m
        approach point free, not the rules' 1.5 m), and the clearance may close the only way.
        The plan gives up the set-up point first, then the clearance, then both (recorded in
        :attr:`RulesDiagnostics.relaxed`); the lane cost stays in the objective throughout.
        """
        paper_approach = dataclasses.replace(
            self.planner_config, approach_distance=PlannerConfig().approach_distance
        )
        plain = getattr(self, "_plain_checker", None) or checker
        attempts = [((), checker, self.planner_config)]
        if paper_approach != self.planner_config:
            attempts.append((("approach",), checker, paper_approach))
        if plain is not checker:
            attempts.append((("clearance",), plain, self.planner_config))
            if paper_approach != self.planner_config:
                attempts.append((("approach", "clearance"), plain, paper_approach))
        for k, (relaxed, use, config) in enumerate(attempts):
            try:
                plan = plan_path(scenario, config, use, self._objective)
            except PlanningFailure:
                if k == len(attempts) - 1:
                    raise
                continue
            self.rules_diagnostics = dataclasses.replace(self.rules_diagnostics, relaxed=relaxed)
            return dataclasses.replace(plan, points=self._shortcut(plan.points, use))
        raise AssertionError("unreachable: the last attempt raises")  # pragma: no cover

    def _edge_cost(self, a: np.ndarray, b: np.ndarray) -> float:
        """The objective's cost of the edge a-b (:class:`RulesObjective`'s motion cost), m."""
        length = float(np.hypot(*(b - a)))
        return length + self.planning.lane_weight * self._lane.integral(a[0], a[1], b[0], b[1])

    def _shortcut(self, points: np.ndarray, checker: EdgeChecker) -> np.ndarray:
        """Drop the RRT* path's vertices whose neighbours see each other at no higher cost.

        Greedy, from the start: vertex k goes when the edge from k - 1 to k + 1 is valid and
        costs no more than the two edges it replaces. Fewer, longer edges leave room for
        wider corner arcs, which the reference flies faster. OMPL's PathSimplifier does not
        do this here: its shortcuts ignored the lane cost (one path's cost rose 15 -> 55).
        The final approach (the last two points) is kept as it is.
        """
        kept = [points[0]]
        for k in range(1, len(points) - 2):
            a, b, c = kept[-1], points[k], points[k + 1]
            direct = self._edge_cost(a, c)
            if direct <= self._edge_cost(a, b) + self._edge_cost(b, c) + 1e-9 and (
                checker.edge_valid(a[0], a[1], c[0], c[1])
            ):
                continue
            kept.append(b)
        return np.array([*kept, *points[-2:]])

    def _speed_cap(self, points: np.ndarray) -> np.ndarray:
        """(K,) reference speed limit at ``points`` (K, 2): the slow zones', inf elsewhere."""
        cap = np.full(len(points), np.inf)
        if self._zone is not None and not self._zone.is_empty:
            inside = shapely.intersects_xy(self._zone, points[:, 0], points[:, 1])
            cap[inside] = self.planning.slow_zone_fraction * self.rules.slow_zone.speed_mps
        return cap

    def _reference(self, points: np.ndarray, heading: float, checker: EdgeChecker) -> Reference:
        """The faster of turning on the way and turning on the spot first.

        Turning on the way saves the on-the-spot turn, but where the first metres are a tight
        arc it asks for more sway force than the budget, and the thrust check then slows the
        whole reference (measured: to 0.1 m/s, twice as long); turning first keeps the rest
        fast. Both are built (a few tens of ms) and the shorter flown.
        """
        configs = [self.reference_config]
        if self.reference_config.turn_while_moving:
            configs.append(dataclasses.replace(self.reference_config, turn_while_moving=False))
        references = [
            build_reference(points, heading, self.model, checker, c, speed_cap=self._speed_cap)
            for c in configs
        ]
        return min(references, key=lambda r: r.duration)


def _connected(checker: EdgeChecker, a, b) -> bool:
    """Whether the points a and b lie in one 8-connected region of the checker's free lattice
    (the lattice points where :meth:`~asv.planner.EdgeChecker.point_valid` holds)."""
    from scipy.ndimage import label  # noqa: PLC0415

    field = checker.field
    free = field.values - checker.required >= checker.min_step
    regions, _ = label(free, structure=np.ones((3, 3), dtype=int))

    def region(p) -> int:
        i = int((p[1] - field.y0) / field.resolution + 0.5)
        j = int((p[0] - field.x0) / field.resolution + 0.5)
        if not (0 <= i < free.shape[0] and 0 <= j < free.shape[1]):
            return 0
        return int(regions[i, j])

    ra, rb = region(a), region(b)
    return ra != 0 and ra == rb


@register("expert-rules")
def _build_rules_expert(**options) -> RulesExpert:
    """The harbour-master expert: the paper's expert keeping :data:`asv.rules.DEFAULT_RULES`.

    Options go to :class:`RulesExpert` (``rules``, ``planning`` and the expert's own).
    """
    options.pop("model", None)  # the expert needs no reward model
    return RulesExpert(**options)
