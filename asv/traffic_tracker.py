"""What a controller knows of traffic: tracks estimated from observed poses alone.

Controllers are told where the other vessels are now (:class:`asv.traffic.TrafficObservation`),
never how fast they go or where they will be. :class:`TrafficTracker` keeps one track per
vessel: an alpha-beta filter on the position (the velocity is estimated from the measured
positions, as a radar tracker would), the last measured heading, and the hull size; and it
predicts at **constant velocity** (:meth:`TrafficTracker.predict`). A track that has been seen
once has no velocity yet (zero); from the second observation the velocity is the
finite difference, then the filter smooths it. A vessel no longer observed (it left the
harbour) is dropped.

The gains: ``alpha`` 0.5 and ``beta`` 0.3 for observations 0.1 s apart converge to within
1 % of a constant velocity in about 3 s (tests), and a stop (a vessel that pauses) is seen
within about 1.5 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv.errors import ConfigurationError


@dataclass
class Track:
    """One tracked vessel (m, m/s, rad, s)."""

    position: np.ndarray  # (2,)
    velocity: np.ndarray  # (2,) world frame
    heading: float
    size: np.ndarray  # (2,) length, beam
    t: float  # time of the last update
    updates: int = 1
    rule: str = ""  # the encounter kind fixed with this vessel (asv.rules_of_the_road)
    keeps_side: bool = False  # the docking vessel keeps to its side of it (head-on)


class TrafficTracker:
    """Constant-velocity tracks of the observed traffic.

    Parameters
    ----------
    alpha, beta : float
        Position and velocity gains of the alpha-beta filter, in (0, 1].
    """

    def __init__(self, alpha: float = 0.5, beta: float = 0.3) -> None:
        for name, value in (("alpha", alpha), ("beta", beta)):
            if not (isinstance(value, int | float) and 0 < value <= 1):
                raise ConfigurationError(f"tracker {name} must be in (0, 1], got {value!r}")
        self.alpha, self.beta = float(alpha), float(beta)
        self.tracks: dict[int, Track] = {}

    def reset(self) -> None:
        self.tracks.clear()

    def update(self, obs) -> None:
        """Take one :class:`asv.traffic.TrafficObservation` (its ``t``, ``ids``, ``poses``,
        ``sizes``); non-finite poses are ignored."""
        seen = set()
        for i, pose, size in zip(obs.ids, obs.poses, obs.sizes, strict=True):
            if not np.all(np.isfinite(pose)):
                continue
            key = int(i)
            seen.add(key)
            track = self.tracks.get(key)
            z = np.asarray(pose[:2], dtype=float)
            if track is None:
                self.tracks[key] = Track(
                    z.copy(), np.zeros(2), float(pose[2]), np.array(size), obs.t
                )
                continue
            dt = obs.t - track.t
            if dt <= 0:
                continue
            predicted = track.position + track.velocity * dt
            residual = z - predicted
            if track.updates == 1:  # the first difference is the best first velocity
                track.velocity = (z - track.position) / dt
                track.position = z.copy()
            else:
                track.position = predicted + self.alpha * residual
                track.velocity = track.velocity + (self.beta / dt) * residual
            track.heading = float(pose[2])
            track.size = np.array(size, dtype=float)
            track.t = obs.t
            track.updates += 1
        for key in set(self.tracks) - seen:
            del self.tracks[key]

    def predict(self, times: np.ndarray) -> np.ndarray:
        """Predicted boxes ``[cx, cy, half length, half beam, heading]`` (T, K, 5) of the K
        tracked vessels (ascending id) at ``times`` (T,) s, at constant velocity."""
        times = np.asarray(times, dtype=float).reshape(-1)
        tracks = [self.tracks[k] for k in sorted(self.tracks)]
        out = np.zeros((len(times), len(tracks), 5))
        for j, tr in enumerate(tracks):
            lead = (times - tr.t)[:, None]
            out[:, j, :2] = tr.position + lead * tr.velocity
            out[:, j, 2:4] = 0.5 * tr.size
            out[:, j, 4] = tr.heading
        return out

    def speeds(self) -> dict[int, float]:
        """Estimated speed (m/s) of each track, by id."""
        return {k: float(math.hypot(*tr.velocity)) for k, tr in self.tracks.items()}


def replayed_predictions(
    poses: np.ndarray,
    sizes: np.ndarray,
    t: np.ndarray,
    steps: np.ndarray,
    leads: tuple[float, ...],
) -> dict[int, np.ndarray]:
    """What a controller's tracker would have predicted along a recorded episode.

    A :class:`TrafficTracker` watches the recorded poses step by step, as a controller does
    (positions only), and at each of ``steps`` predicts the boxes ``leads`` seconds ahead:
    the traffic channels of a training sample (:mod:`irl.samples`) are those the NMPC sees.

    Parameters
    ----------
    poses : (N+1, M, 3) array
        Every traffic vessel's pose at each step, NaN once gone (``Episode.traffic``).
    sizes : (M, 2) array
        Hull length and beam of each vessel, m.
    t : (N+1,) array
        Time of each step, s.
    steps : (S,) int array
        The steps to predict at.
    leads : tuple of float
        Lead times, s.

    Returns
    -------
    dict
        Step -> (len(leads), K, 5) predicted boxes of the K vessels present then.
    """
    from asv.traffic import TrafficObservation  # noqa: PLC0415 - asv.traffic is heavier

    poses, sizes = np.asarray(poses, dtype=float), np.asarray(sizes, dtype=float)
    wanted = {int(k) for k in steps}
    tracker, out = TrafficTracker(), {}
    for k in range(max(wanted, default=-1) + 1):
        ids = np.flatnonzero(np.all(np.isfinite(poses[k]), axis=1))
        tracker.update(TrafficObservation(float(t[k]), ids, poses[k, ids], sizes[ids]))
        if k in wanted:
            out[k] = tracker.predict(float(t[k]) + np.asarray(leads, dtype=float))
    return out
