"""Pose from the wheels' encoder positions: forward kinematics of the angle increments (as
mecanum.kinematics.advance_pose moves the plant), the heading from a gyroscope where it says.

Position increments (not velocities) are integrated, so a lost encoder frame loses no distance.
"""

from __future__ import annotations

import math

from mecanum_hil.mecanum.kinematics import Geometry, advance_pose, forward


class Odometry:
    """Dead-reckoned pose (x [m], y [m], theta [rad]) from wheel angles [rad]."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose
        self._last: tuple[float, float, float, float] | None = None

    def update(
        self, angles: tuple[float, float, float, float], turn: float | None = None
    ) -> tuple[float, float, float]:
        """Advance by the increments of the wheel angles (FL, FR, RR, RL) [rad] since last call;
        ``turn`` [rad], where given, is the heading's increment instead of the wheels' (a gyroscope
        while the wheels slip)."""
        last, self._last = self._last, angles
        if last is None:
            return self.pose
        dx, dy, dtheta = forward(
            self.geometry,
            angles[0] - last[0],
            angles[1] - last[1],
            angles[2] - last[2],
            angles[3] - last[3],
        )
        if turn is not None:
            dtheta = turn
        heading = self.theta + 0.5 * dtheta
        c, s = math.cos(heading), math.sin(heading)
        self.x, self.y = self.x + dx * c - dy * s, self.y + dx * s + dy * c
        self.theta += dtheta
        return self.pose

    def preview(self, angles: tuple[float, float, float, float]) -> tuple[float, float, float]:
        """The pose :meth:`update` would give for ``angles``, without advancing (--ros publishes
        the odometry of the periods the controller does not run: paused, stopping)."""
        last = self._last
        if last is None:
            return self.pose
        return advance_pose(
            self.geometry,
            (self.x, self.y, self.theta),
            angles[0] - last[0],
            angles[1] - last[1],
            angles[2] - last[2],
            angles[3] - last[3],
        )

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
