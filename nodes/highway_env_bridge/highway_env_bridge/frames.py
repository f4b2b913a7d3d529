"""Frames: highway-env's road frame to REP 103 ``map`` and ``base_link``.

highway-env draws its road with screen axes: x along the road, y growing towards the
right-hand lanes (lane index 0 is the leftmost), headings positive clockwise as seen from
above. That frame is left-handed seen from above the road, so ``map`` (REP 103: x forward
along the road, y left, z up, yaw counter-clockwise) is its mirror image:
``X = x, Y = -y, yaw = -heading``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap(angle: float) -> float:
    """An angle in (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def to_map(x: float, y: float) -> tuple[float, float]:
    """A highway-env road point in ``map``."""
    return float(x), -float(y)


def heading_to_yaw(heading: float) -> float:
    """A highway-env heading as a ``map`` yaw."""
    return wrap(-float(heading))


def from_map(x: float, y: float) -> tuple[float, float]:
    """A ``map`` point in highway-env's road frame."""
    return float(x), -float(y)


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in ``map``: position and yaw (REP 103)."""

    x: float
    y: float
    yaw: float

    @staticmethod
    def of_vehicle(vehicle) -> "Pose2D":
        """The pose of a highway-env vehicle (anything with ``position`` and ``heading``)."""
        x, y = to_map(vehicle.position[0], vehicle.position[1])
        return Pose2D(x, y, heading_to_yaw(vehicle.heading))

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        """A ``map`` point in this pose's frame (``base_link`` when this is the ego)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.x, y - self.y
        return c * dx + s * dy, -s * dx + c * dy

    def to_world(self, x: float, y: float) -> tuple[float, float]:
        """A point of this pose's frame in ``map``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.x + c * x - s * y, self.y + s * x + c * y

    def local_yaw(self, yaw: float) -> float:
        """A ``map`` yaw relative to this pose."""
        return wrap(yaw - self.yaw)

    def points_to_world(self, pts: np.ndarray) -> np.ndarray:
        """Many local points (N x 2) in ``map``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return pts @ rot.T + np.array([self.x, self.y])


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw of a quaternion (rotation about z; roll and pitch ignored)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
