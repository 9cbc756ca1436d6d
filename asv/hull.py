"""The outline of a vessel's hull: the docking vessel's, a moored one's, or traffic's."""

from __future__ import annotations

import math

from shapely.geometry import Polygon

Pose = tuple[float, float, float]


def hull_polygon(length: float, beam: float, pose: Pose = (0.0, 0.0, 0.0)) -> Polygon:
    """Outline of a vessel: a box with a pointed bow, placed at ``pose``.

    Parameters
    ----------
    length, beam : float
        Overall length and beam, m. The bow tapers over the forward quarter of the length.
    pose : (x, y, psi)
        Position of the hull's reference point, the middle of its length (m), and heading
        (rad). (The polygon's centroid lies 5 L / 84 aft of it, because of the bow taper.)

    Returns
    -------
    shapely.Polygon
        Counter-clockwise outline in the world frame.
    """
    half_l, half_b = 0.5 * length, 0.5 * beam
    shoulder = half_l - 0.25 * length
    x, y, psi = pose
    c, s = math.cos(psi), math.sin(psi)
    # Rotation and translation written out: this runs at every simulation step.
    body = (
        (-half_l, -half_b),
        (shoulder, -half_b),
        (half_l, 0.0),
        (shoulder, half_b),
        (-half_l, half_b),
    )
    return Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])
