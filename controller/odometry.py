"""Pose from the wheels' encoder positions: forward kinematics of the angle increments.

Position increments (not velocities) are integrated, so a lost encoder frame loses no distance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from mecanum.kinematics import WHEELS, Geometry, Wheel, forward


class Odometry:
    """Dead-reckoned pose (x [m], y [m], theta [rad]) from wheel angles [rad]."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose
        self._last: dict[Wheel, float] | None = None

    def update(self, angles: Mapping[Wheel, float]) -> tuple[float, float, float]:
        """Advance by the wheel angle increments since the previous call."""
        if self._last is None:
            self._last = dict(angles)
            return self.pose
        increments = [angles[w] - self._last[w] for w in WHEELS]
        self._last = dict(angles)
        dx, dy, dtheta = forward(self.geometry, *increments)
        heading = self.theta + 0.5 * dtheta
        c, s = math.cos(heading), math.sin(heading)
        self.x += dx * c - dy * s
        self.y += dx * s + dy * c
        self.theta += dtheta
        return self.pose

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
