"""The robot's true pose from the actual wheel speeds: the plant the drives move.

pose' = R(theta) FK(wheels) (eq. 4w), integrated with the heading at mid-step. The true pose is
recorded for the trace and never sent to the controller.
"""

from __future__ import annotations

from mecanum.kinematics import Geometry, advance_pose


class Plant:
    """True pose (x [m], y [m], theta [rad]) of the robot."""

    def __init__(self, geometry: Geometry, pose: tuple[float, float, float]) -> None:
        self.geometry = geometry
        self.x, self.y, self.theta = pose

    def advance(self, wheels: tuple[float, float, float, float], dt: float) -> None:
        """Move by the twist of ``wheels`` [rad/s] over dt [s]."""
        fl, fr, rr, rl = wheels
        self.x, self.y, self.theta = advance_pose(
            self.geometry, (self.x, self.y, self.theta), fl * dt, fr * dt, rr * dt, rl * dt
        )

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta
