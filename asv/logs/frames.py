"""Frame conventions of logs against the project's: the one place they are stated.

The project (:mod:`asv.harbour`, :mod:`asv.vessel`):

* **world frame**: x east, y north, heading psi about the vertical from the x axis,
  counter-clockwise, rad, wrapped to (-pi, pi]; origin at the harbour's first pier (the
  harbour file's frame).
* **body frame**: u forward (surge), v to port (sway), r counter-clockwise seen from above
  (yaw rate); the force ``tau = [X, Y, N]`` is the body-frame surge and sway force (N) and yaw
  moment (N m), in the same axes.

ROS (REP 103, REP 105) uses exactly these axes: ``map``/``odom`` are ENU (x east, y north,
z up) and ``base_link`` is FLU (x forward, y left, z up), so a yaw about +z is the project's
psi and the twist of ``nav_msgs/Odometry`` (expressed in ``child_frame_id``, the body) and a
``geometry_msgs/Wrench`` in ``base_link`` are the project's nu and tau component for component.
What differs is only **where** the log's world frame lies: its ``odom`` origin and x axis are
wherever the vessel's localisation put them. :class:`LogFrame` carries that pose
(``origin``: the log frame's origin and x axis in the harbour frame).

Loggers that do not follow REP 103 (a marine autopilot's native NED world with an FRD body:
x north, y east, z down; x forward, y starboard, z down) are read with ``convention="ned"``:
positions swap x and y, the heading becomes ``pi/2 - psi``, and the body's y and z flip
(sway, yaw rate, sway force and yaw moment change sign).

Orientation in a log is a quaternion; only its yaw is used (the ZYX Euler angle, scipy's
:class:`~scipy.spatial.transform.Rotation`), roll and pitch being outside a 3-DOF model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from asv.errors import ConfigurationError
from asv.vessel import wrap_angle

#: The world conventions a log can have: ``enu`` (ROS, REP 103) or ``ned`` (marine/aviation).
CONVENTIONS = ("enu", "ned")
#: m, the farthest an origin may lie from the harbour's (the harbour's own extent bound).
MAX_ORIGIN_M = 1000.0


@dataclass(frozen=True)
class LogFrame:
    """How a log's world and body frames sit against the project's.

    Parameters
    ----------
    convention : str
        ``enu`` (ROS's ENU world and FLU body, REP 103/105) or ``ned`` (NED world, FRD body).
    origin : (x, y, yaw)
        Pose of the log's world frame in the harbour frame, after the convention's axes are
        turned into ENU: its origin (m) and the direction of its x axis (rad, counter-clockwise
        from east). ``(0, 0, 0)``: the log is in the harbour frame.
    """

    convention: str = "enu"
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise ConfigurationError(
                f"frame convention {self.convention!r} unknown; known: {', '.join(CONVENTIONS)}"
            )
        try:
            origin = tuple(float(v) for v in self.origin)
        except (TypeError, ValueError):
            raise ConfigurationError(
                f"origin must be 3 numbers x, y, yaw: {self.origin!r}"
            ) from None
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise ConfigurationError(f"origin must be 3 finite numbers x, y, yaw: {origin!r}")
        if max(abs(origin[0]), abs(origin[1])) > MAX_ORIGIN_M or abs(origin[2]) > 4 * math.pi:
            raise ConfigurationError(
                f"origin {origin}: |x|, |y| must be <= {MAX_ORIGIN_M:g} m and |yaw| <= 4 pi rad"
            )
        object.__setattr__(self, "origin", origin)

    @property
    def _flip(self) -> float:
        """-1 where the body's y and z axes point the other way (FRD), else 1."""
        return -1.0 if self.convention == "ned" else 1.0

    # ------------------------------------------------------------------ log -> project
    def pose_to_world(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Log poses (m, m, rad; arrays of one length) as project poses ``(N, 3)``."""
        x, y, yaw = (np.asarray(a, dtype=float) for a in (x, y, yaw))
        if self.convention == "ned":
            x, y, yaw = y, x, np.pi / 2 - yaw
        ox, oy, oyaw = self.origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        return np.column_stack([ox + c * x - s * y, oy + s * x + c * y, wrap_angle(yaw + oyaw)])

    def body_to_project(self, vector: np.ndarray) -> np.ndarray:
        """Body-frame ``(N, 3)`` rows (u, v, r) or (X, Y, N) of the log in the project's axes."""
        out = np.array(vector, dtype=float).reshape(-1, 3)
        out[:, 1:] *= self._flip
        return out

    # ------------------------------------------------------------------ project -> log
    def world_to_log(self, eta: np.ndarray) -> np.ndarray:
        """Project poses ``(N, 3)`` as the log writes them: ``(N, 3)`` x, y (m), yaw (rad)."""
        eta = np.asarray(eta, dtype=float).reshape(-1, 3)
        ox, oy, oyaw = self.origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        dx, dy = eta[:, 0] - ox, eta[:, 1] - oy
        x, y, yaw = c * dx + s * dy, -s * dx + c * dy, eta[:, 2] - oyaw
        if self.convention == "ned":
            x, y, yaw = y, x, np.pi / 2 - yaw
        return np.column_stack([x, y, wrap_angle(yaw)])

    def project_to_body(self, vector: np.ndarray) -> np.ndarray:
        """Project body-frame rows ``(N, 3)`` in the log's body axes (its own inverse)."""
        return self.body_to_project(vector)


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rad, about +z, the ZYX Euler angle) of quaternions ``(N, 4)`` ordered x, y, z, w.

    Quaternions need not be of unit length (scipy normalises them); a zero or non-finite one
    raises ``ValueError`` (the importer checks them first).
    """
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    if len(q) == 0:
        return np.zeros(0)
    return Rotation.from_quat(q).as_euler("ZYX")[:, 0]


def yaw_quaternion(yaw: np.ndarray) -> np.ndarray:
    """Quaternions ``(N, 4)`` (x, y, z, w) of pure yaw rotations ``yaw`` (rad)."""
    yaw = np.asarray(yaw, dtype=float).reshape(-1)
    if len(yaw) == 0:
        return np.zeros((0, 4))
    return Rotation.from_euler("z", yaw[:, None]).as_quat()
