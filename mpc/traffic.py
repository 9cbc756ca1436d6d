"""The NMPC's moving-obstacle constraint: keep the hull clear of the predicted traffic.

Each traffic vessel's hull lies inside its ``length x beam`` rectangle (the bow's taper is
inside it), so a traffic vessel is a box that moves. At every control step the controller's
tracks (:class:`asv.traffic_tracker.TrafficTracker`: velocities estimated from the observed
positions, never taken from the simulator) predict each box at the time of every stage
``t + k dt``, k = 1..N, at constant velocity. For each of the hull's covering discs at the
reference state of stage k (the shifted previous plan) and each predicted box, the half-plane
through the box point nearest to the disc (:func:`mpc.constraints.separating_halfplanes`)
gives one linear row, ``n . c_j(x_k) >= n . q + radius + margin_k``, as the static collision
rows do. The margin grows along the horizon, ``margin_k = margin + growth (t_k - t)``, for the
error of a constant-velocity guess that grows with the lead time.

``mode="soft"`` adds one slack per stage (the largest violation, m) with the collision's L1
and quadratic penalties: traffic that moves into the plan must not make the NLP infeasible.
``mode="hard"`` (the real-time form, whose stage-wise OCP has no slack) has none.

The rows cover ``slots`` vessels (the nearest to the reference when more are tracked);
empty slots hold a box far away (:data:`mpc.constraints.FAR_BOX`), whose rows are inactive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from asv.errors import ConfigurationError
from asv.rules_of_the_road import keep_out_boxes
from mpc.constraints import (
    FAR_BOX,
    CollisionAvoidance,
    disc_centres_numpy,
    halfplane_rows,
    plane_rows,
    separating_halfplanes,
)
from mpc.problem import BuildContext, Param, StageSymbols, StepInputs

#: Most traffic vessels one NLP keeps apart from (each adds n_discs rows per stage).
MAX_SLOTS = 8


@dataclass
class TrafficAvoidance(CollisionAvoidance):
    """Hull discs stay on the free side of half-planes to the predicted traffic boxes: the
    collision rows (their mode, slack and penalties) against boxes that move.

    Parameters
    ----------
    mode, slack_l1, slack_l2
        As :class:`mpc.constraints.CollisionAvoidance`.
    slots : int
        Traffic vessels kept apart from (1..:data:`MAX_SLOTS`).
    margin : float
        Clearance kept between the discs and a traffic box at the first stage, m.
    growth : float
        How fast the margin grows along the horizon, m/s of lead time.
    """

    slots: int = 3
    margin: float = 0.3
    growth: float = 0.05
    name: ClassVar[str] = "traffic"

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.slots, bool) or not isinstance(self.slots, int):
            raise ConfigurationError(f"traffic slots must be an integer, got {self.slots!r}")
        if not 1 <= self.slots <= MAX_SLOTS:
            raise ConfigurationError(f"traffic slots must be in 1..{MAX_SLOTS}, got {self.slots}")
        for key in ("margin", "growth"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigurationError(f"traffic {key} must be >= 0, got {value!r}")

    def parameters(self, context: BuildContext) -> tuple[Param, ...]:
        n = 3 * context.horizon * len(context.disc_offsets) * self.slots
        return (Param("traffic_planes", n),)

    def stage(self, s: StageSymbols, slack: Any) -> Any:
        if s.k == 0:
            return None  # x_0 is measured, not decided
        ctx = s.context
        planes = halfplane_rows(s.params["traffic_planes"], s.k, ctx, self.slots)
        return plane_rows(planes, s.x, ctx.disc_offsets, self.slots, slack)

    def values(self, inputs: StepInputs) -> dict[str, np.ndarray]:
        return {"traffic_planes": self.planes(inputs).reshape(-1)}

    def planes(self, inputs: StepInputs) -> np.ndarray:
        """The half-planes (N, n_discs, slots, 3) of this step (``[nx, ny, b]``)."""
        ctx, ref = inputs.context, inputs.reference
        n = ctx.horizon
        lead = ctx.dt * np.arange(1, n + 1)
        boxes = self.boxes(inputs, lead)  # (N, slots, 5)
        centres = disc_centres_numpy(ref[1:], ctx.disc_offsets)  # (N, discs, 2)
        # One call for the whole horizon, each stage's discs against its own boxes.
        out = separating_halfplanes(boxes, centres, 0.0)  # (N, discs, slots, 3)
        out[..., 2] += (ctx.disc_radius + self.margin + self.growth * lead)[:, None, None]
        return out

    def boxes(self, inputs: StepInputs, lead: np.ndarray) -> np.ndarray:
        """Predicted traffic boxes (N, slots, 5) at ``t + lead``: the ``slots`` tracks nearest
        to the reference, the other slots far away."""
        out = np.tile(FAR_BOX, (len(lead), self.slots, 1))
        tracker = inputs.traffic
        if tracker is None or not tracker.tracks:
            return out
        # Each vessel's box, grown by the water the rules of the road keep the vessel out of;
        # the vessel's course is its reference's over the next second (what it intends), and
        # its plan the reference's positions: a vessel met head-on whose lane the plan keeps
        # clear of, by the rows' clearance, is kept out of ahead of its bow.
        ref = np.asarray(inputs.reference, float)
        ahead = min(len(ref) - 1, max(1, int(round(1.0 / inputs.context.dt))))
        course = (ref[ahead, :2] - ref[0, :2]) / (ahead * inputs.context.dt)
        predicted = keep_out_boxes(
            tracker,
            ref[0, :2],
            course,
            inputs.t + lead,
            plan=ref[1:, :2],
            clearance=inputs.context.disc_radius + self.margin,
        )  # (N, K, 5)
        if predicted.shape[1] > self.slots:
            gap = np.linalg.norm(predicted[:, :, :2] - ref[1:, None, :2], axis=-1).min(axis=0)
            predicted = predicted[:, np.argsort(gap, kind="stable")[: self.slots]]
        out[:, : predicted.shape[1]] = predicted
        return out
