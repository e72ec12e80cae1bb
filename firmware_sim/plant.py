"""The robot's true pose from the actual wheel speeds: the plant the drives move.

pose' = R(theta) FK(wheels) (eq. 4w), integrated with the heading at mid-step and the mean of
the wheel speeds at the ends of the step, as the axes integrate their angles: the pose stays the
one the encoder angles imply. The true pose is recorded for the trace and never sent to the
controller.
"""

from __future__ import annotations

import math

from mecanum.kinematics import Geometry, forward


class Plant:
    """True pose (x [m], y [m], theta [rad]) of the robot."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose
        self._last = (0.0, 0.0, 0.0, 0.0)

    def advance(self, wheels: tuple[float, float, float, float], dt: float) -> None:
        """Move by the twist of ``wheels`` [rad/s] (their speeds at the end of the step) over dt."""
        (a, b, c, d), self._last = self._last, wheels
        vx, vy, wz = forward(
            self.geometry,
            0.5 * (a + wheels[0]),
            0.5 * (b + wheels[1]),
            0.5 * (c + wheels[2]),
            0.5 * (d + wheels[3]),
        )
        heading = self.theta + 0.5 * wz * dt
        c, s = math.cos(heading), math.sin(heading)
        self.x += (vx * c - vy * s) * dt
        self.y += (vx * s + vy * c) * dt
        self.theta += wz * dt

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
