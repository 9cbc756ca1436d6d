"""How much a demonstration shows correction: does the vessel's velocity predict its next move?

In a demonstration that never leaves its reference, the velocity always points where the
expert goes next, and a reward learned from it can learn "keep going". The measure here is the
angle, at sample states, between the vessel's velocity over ground and the direction of the
next ``lookahead`` metres of the trajectory it actually flew (the chord from the sample's
position to the first later position that is ``lookahead`` of arc length further on, or to the
last position when the trajectory ends sooner). Samples are taken every ``every_s`` seconds,
as :mod:`irl.samples` cuts them.

A state at rest has no velocity direction: samples slower than ``min_speed`` are counted apart
(``at_rest``) and left out of the angles, as are samples whose remaining path is shorter than
``min_chord`` (already at the target).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv.errors import ConfigurationError


@dataclass(frozen=True)
class TurnStats:
    """Angles between velocity and the next move over a set of samples."""

    angles_deg: np.ndarray  # (S,) one per moving sample, in [0, 180]
    at_rest: int  # samples slower than min_speed (no direction)
    samples: int  # all samples taken, at_rest and too-short ones included

    def share_above(self, threshold_deg: float = 45.0) -> float:
        """Share of the moving samples whose angle exceeds ``threshold_deg``; NaN if none."""
        if len(self.angles_deg) == 0:
            return math.nan
        return float(np.mean(self.angles_deg > threshold_deg))


def velocity_turn_angles(
    eta: np.ndarray,
    nu: np.ndarray,
    dt: float,
    every_s: float = 3.0,
    lookahead: float = 1.0,
    min_speed: float = 0.02,
    min_chord: float = 0.05,
) -> TurnStats:
    """Angles (deg) between the velocity over ground and the next ``lookahead`` m of path.

    Parameters
    ----------
    eta : (N+1, 3) array
        Poses x, y (m), psi (rad) every ``dt``.
    nu : (N+1, 3) array
        Body velocities u, v (m/s), r (rad/s).
    dt : float
        Time step, s.
    every_s : float
        Seconds between samples (from step 0), as :class:`irl.samples.SampleConfig`.
    lookahead : float
        Arc length of the next move, m.
    min_speed : float
        Speed (m/s) below which a sample is at rest and has no direction.
    min_chord : float
        Samples whose remaining displacement is shorter than this (m) are left out.
    """
    eta, nu = np.asarray(eta, dtype=float), np.asarray(nu, dtype=float)
    if eta.shape != nu.shape or eta.ndim != 2 or eta.shape[1] != 3:
        raise ConfigurationError(f"eta {eta.shape} and nu {nu.shape} must both be (N+1, 3)")
    if dt <= 0 or every_s <= 0 or lookahead <= 0:
        raise ConfigurationError(
            f"dt, every_s, lookahead must be > 0: {dt}, {every_s}, {lookahead}"
        )
    xy = eta[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    c, sn = np.cos(eta[:, 2]), np.sin(eta[:, 2])
    vel = np.stack([c * nu[:, 0] - sn * nu[:, 1], sn * nu[:, 0] + c * nu[:, 1]], axis=1)
    stride = max(1, round(every_s / dt))
    angles, at_rest, samples = [], 0, 0
    for k in range(0, len(eta) - 1, stride):
        samples += 1
        speed = float(np.hypot(*vel[k]))
        if speed < min_speed:
            at_rest += 1
            continue
        j = min(int(np.searchsorted(s, s[k] + lookahead)), len(s) - 1)
        chord = xy[j] - xy[k]
        if np.hypot(*chord) < min_chord:
            continue
        cos = float(vel[k] @ chord) / (speed * float(np.hypot(*chord)))
        angles.append(math.degrees(math.acos(min(1.0, max(-1.0, cos)))))
    return TurnStats(np.array(angles, dtype=float), at_rest, samples)


def pooled(stats: list[TurnStats]) -> TurnStats:
    """The samples of many demonstrations as one :class:`TurnStats`."""
    angles = [st.angles_deg for st in stats]
    return TurnStats(
        np.concatenate(angles) if angles else np.zeros(0),
        sum(st.at_rest for st in stats),
        sum(st.samples for st in stats),
    )
