"""The rules of the road between the docking vessel and traffic, written once.

:func:`encounter_kind` says what kind of encounter two vessels are in, from their velocities
and where the other one is. :mod:`asv.metrics` measures with it whether the rule was kept.
:func:`keep_out_box` turns the rule into water to stay out of, so that the NMPC's traffic rows
(:mod:`mpc.traffic`) and the expert (:class:`asv.expert.GiveWayPolicy`) keep it by keeping
clear. Two cases bind the docking vessel:

* **crossing from starboard** (``crossing-give-way``): the other vessel has right of way, so
  the docking vessel passes astern of it. The water :data:`BOW_ZONE_M` ahead of its bow is
  kept out of.
* **head-on**: both turn to starboard and pass port to port. The other vessel's starboard
  side, :data:`HEAD_ON_SIDE_M` wide, is kept out of: that is where the docking vessel would be
  if it passed starboard to starboard.
* **head-on, keeping to its side** (``head-on-ahead``, a controller's kind: only with a plan,
  :func:`keep_out_boxes`): while the docking vessel's plan keeps clear of the other vessel's
  lane (as wide as its hull, ahead of its bow), its bow zone is kept out of instead, as for
  a crossing. Seen in varied test 2: the docking vessel, beside the lane of a vessel met
  head-on, turned away from it into its bay, and its stern swung through the water just
  ahead of the other's bow (the metric, which classifies at :data:`ENCOUNTER_M`, calls
  that a crossing). A plan that crosses the lane, or a lane nearer than the controller's
  clearance, keeps the starboard strip: the bow zone there would stand across the way the
  docking vessel has to go (tried: herded for 30 s ahead of the vessel in test 47, and in
  test 38 pushed out through the zone's side into the hull).

Classification, in the docking vessel's course frame (the bearing is positive to port):

* ``stopped``: either vessel slower than :data:`MOVING_MPS`;
* ``head-on``: courses within 30 deg of opposite, and the other vessel within 30 deg of dead
  ahead;
* ``overtaking``: courses within 30 deg of each other;
* ``crossing-stand-on``: otherwise, with the other vessel to port;
* ``crossing-give-way``: otherwise, with it to starboard.

A controller decides with less than the metric sees, and it has to decide early
(:func:`keep_out_boxes`):

* **Latching.** An encounter's kind is fixed once the other hull is within :data:`LATCH_M`
  of the vessel, and released beyond :data:`RELEASE_M`. Without it the kind fell to
  ``stopped`` as soon as either vessel stopped, the docking vessel to give way or the other
  because it yields, and the keep-out water vanished while they were closest (seen: varied
  test scenarios 36 and 38, passed starboard to starboard at 0.4-0.5 m).
"""

from __future__ import annotations

import math

import numpy as np
import shapely

#: m/s, slower than this a vessel is stopped (no crossing, no course).
MOVING_MPS = 0.02
#: m ahead of a right-of-way vessel's bow that a give-way vessel keeps out of.
BOW_ZONE_M = 3.0
#: m beside a head-on vessel's starboard side that the docking vessel keeps out of.
HEAD_ON_SIDE_M = 1.5
#: m, hull-to-hull distance within which a traffic vessel is met (an encounter).
ENCOUNTER_M = 3.0
#: m from the vessel's position to the other hull within which an encounter's kind is fixed.
LATCH_M = ENCOUNTER_M + 1.0
#: m beyond which a fixed kind is released (1 m of hysteresis).
RELEASE_M = LATCH_M + 1.0
#: The kinds that bind the docking vessel, and so grow the other vessel's box.
BINDING = ("crossing-give-way", "head-on", "head-on-ahead")
_COS30 = math.cos(math.radians(30.0))


def encounter_kind(mine: np.ndarray, relative: np.ndarray, theirs: np.ndarray) -> str:
    """The kind of encounter (module docstring).

    Parameters
    ----------
    mine, theirs : (2,) arrays
        World-frame velocities of the docking vessel and of the other, m/s.
    relative : (2,) array
        The other vessel's position minus the docking vessel's, m.
    """
    mine, theirs, relative = (np.asarray(a, dtype=float) for a in (mine, theirs, relative))
    speed, their_speed = float(np.hypot(*mine)), float(np.hypot(*theirs))
    if min(speed, their_speed) < MOVING_MPS:
        return "stopped"
    c = mine / speed
    bearing = math.atan2(c[0] * relative[1] - c[1] * relative[0], float(c @ relative))
    cos_courses = float(c @ theirs) / their_speed
    if cos_courses < -_COS30 and abs(bearing) < math.radians(30.0):
        return "head-on"
    if cos_courses > _COS30:
        return "overtaking"
    return "crossing-stand-on" if bearing >= 0 else "crossing-give-way"


def keep_out_box(box: np.ndarray, kind: str) -> np.ndarray:
    """The other vessel's box ``[cx, cy, half length, half beam, heading]`` (or boxes,
    (..., 5)) grown by the water the rule keeps the docking vessel out of (unchanged for the
    kinds that bind it to nothing)."""
    out = np.array(box, dtype=float)
    c, s = np.cos(out[..., 4]), np.sin(out[..., 4])
    if kind in ("crossing-give-way", "head-on-ahead"):  # ahead of the bow
        out[..., 0] += c * BOW_ZONE_M / 2
        out[..., 1] += s * BOW_ZONE_M / 2
        out[..., 2] += BOW_ZONE_M / 2
    elif kind == "head-on":  # its starboard side (body -y)
        out[..., 0] += s * HEAD_ON_SIDE_M / 2
        out[..., 1] -= c * HEAD_ON_SIDE_M / 2
        out[..., 3] += HEAD_ON_SIDE_M / 2
    return out


def box_polygon(box: np.ndarray) -> shapely.Polygon:
    """The rectangle of a box ``[cx, cy, half length, half width, heading]``."""
    cx, cy, hx, hy, psi = (float(v) for v in box)
    c, s = math.cos(psi), math.sin(psi)
    corners = ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
    return shapely.Polygon([(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners])


def keep_out_boxes(
    tracker,
    position: np.ndarray,
    course: np.ndarray,
    times: np.ndarray,
    latch: bool = True,
    plan: np.ndarray | None = None,
    clearance: float = 0.0,
) -> np.ndarray:
    """The tracked vessels' boxes predicted at ``times`` (T, K, 5), each grown by the rule of
    its encounter with the docking vessel at ``position`` (2,) on ``course`` (2,), the
    velocity it intends (m/s: its plan's, so that a vessel that stops to give way still
    knows whom it gives way to). ``latch``: the kind is held on the track
    (:func:`latched_kind`); else it is classified afresh. ``plan`` (T', 2), the docking
    vessel's planned positions, and ``clearance`` (m), the least gap its reference point
    keeps to a lane: with them, a vessel met head-on that the plan keeps to the side of is
    kept out of ahead of its bow (``head-on-ahead``, module docstring); the latch only."""
    boxes = tracker.predict(times)
    if not boxes.shape[1] or not np.all(np.isfinite(position)) or not np.all(np.isfinite(course)):
        return boxes
    for j, key in enumerate(sorted(tracker.tracks)):
        track = tracker.tracks[key]
        if latch:
            kind = latched_kind(track, position, course, plan, clearance)
        else:
            kind = encounter_kind(course, track.position - position, track.velocity)
        if kind in BINDING:
            boxes[:, j] = keep_out_box(boxes[:, j], kind)
    return boxes


def latched_kind(
    track,
    position: np.ndarray,
    course: np.ndarray,
    plan: np.ndarray | None = None,
    clearance: float = 0.0,
) -> str:
    """The encounter's kind with one track (:class:`asv.traffic_tracker.Track`), fixed on the
    track (its ``rule``) from the moment its hull comes within :data:`LATCH_M` of
    ``position`` in a kind that binds, until it is beyond :data:`RELEASE_M` (module
    docstring, "Latching"). With a ``plan``, a head-on meeting whose lane the plan keeps
    clear of by ``clearance`` is ``head-on-ahead`` (:func:`keep_out_boxes`)."""
    # The point's distance to the hull's box, in the box's frame.
    along, lateral = _in_its_frame(track, np.asarray(position, dtype=float)[None, :2])
    gap = np.maximum(np.abs([along[0], lateral[0]]) - 0.5 * track.size, 0.0)
    distance = float(np.hypot(*gap))
    if track.rule and distance > RELEASE_M:
        track.rule = ""
    if track.rule:
        return track.rule
    kind = encounter_kind(course, track.position - position, track.velocity)
    track.keeps_side = (
        kind == "head-on"
        and plan is not None
        and _keeps_to_its_side(track, position, plan, clearance)
    )
    if track.keeps_side:
        kind = "head-on-ahead"
    if kind in BINDING and distance <= LATCH_M:
        track.rule = kind
    return kind


def _keeps_to_its_side(track, position: np.ndarray, plan: np.ndarray, clearance: float) -> bool:
    """Whether the docking vessel, at ``position`` and planning ``plan`` (T, 2), keeps to its
    side of a vessel met head-on: the vessel's lane (as wide as its hull, along its course)
    is at least ``clearance`` m away (more than 0 once it keeps to its side: the track's
    ``keeps_side``), and no planned position ahead of the bow enters or crosses the lane."""
    pts = np.vstack([np.asarray(position, float)[None, :2], np.asarray(plan, float)[:, :2]])
    if not np.all(np.isfinite(pts)):
        return False
    along, lateral = _in_its_frame(track, pts)
    half_beam = 0.5 * float(track.size[1])
    if abs(lateral[0]) - half_beam < (0.0 if track.keeps_side else clearance):
        return False
    ahead = along > 0.5 * float(track.size[0])
    return not np.any(ahead & (lateral * np.sign(lateral[0]) <= half_beam))


def _in_its_frame(track, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``points`` (n, 2) in the track's frame: along its heading and to its port side (m)."""
    c, s = math.cos(track.heading), math.sin(track.heading)
    dx, dy = (points - track.position).T
    return c * dx + s * dy, -s * dx + c * dy
