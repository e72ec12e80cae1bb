"""The robot's true pose from the actual wheel speeds: the plant the drives move.

pose' = R(theta) FK(wheels) (eq. 4w), integrated with the heading at mid-step and the mean of
the wheel speeds at the ends of the step, as the axes integrate their angles: the pose stays the
one the encoder angles imply. The true pose is recorded for the trace and never sent to the
controller.
"""

from __future__ import annotations

from mecanum.kinematics import Geometry, advance_pose


class Plant:
    """True pose (x [m], y [m], theta [rad]) of the robot."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose
        self._last = (0.0, 0.0, 0.0, 0.0)

    def advance(self, wheels: tuple[float, float, float, float], dt: float) -> None:
        """Move by the twist of ``wheels`` [rad/s] (their speeds at the end of the step) over dt
        [s]: the wheels turn by their mean speed over the step, as the axes integrate them."""
        (a, b, c, d), self._last = self._last, wheels
        h = 0.5 * dt
        self.x, self.y, self.theta = advance_pose(
            self.geometry,
            (self.x, self.y, self.theta),
            (a + wheels[0]) * h,
            (b + wheels[1]) * h,
            (c + wheels[2]) * h,
            (d + wheels[3]) * h,
        )

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
