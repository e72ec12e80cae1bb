"""The robot's true pose from the actual wheel speeds: the plant the drives move.

pose' = R(theta) FK(wheels) (eq. 4w), integrated with the heading at mid-step. The true pose is
recorded for the trace and never sent to the controller.
"""

from __future__ import annotations

import math

from mecanum.kinematics import Geometry, forward


class Plant:
    """True pose (x [m], y [m], theta [rad]) of the robot."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose

    def advance(self, wheels: tuple[float, float, float, float], dt: float) -> None:
        """Move by the twist of ``wheels`` [rad/s] over dt [s]."""
        vx, vy, wz = forward(self.geometry, *wheels)
        heading = self.theta + 0.5 * wz * dt
        c, s = math.cos(heading), math.sin(heading)
        self.x += (vx * c - vy * s) * dt
        self.y += (vx * s + vy * c) * dt
        self.theta += wz * dt

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
