"""The law's yaw rate kept within what the drives' setpoint ramp follows in a period.

In the Mecanum form (controller/models.py) v1 and v2 are states and cannot jump; the yaw rate
u3 is an input and steps where the law's third output changes (a switch of sigma, between
theta and v2). A step ramps all four drives together (VEL_RAMP), and a wheel that lost the
step's Set_Input_Vel ramps a period behind the others for the whole ramp: the wheels fight
through their rollers, which slip, and the odometry's heading is off for the rest of the run.
Changed by less than the ramp gives a period, every drive reaches each command within its
period, and a wheel that lost one is back with the others at the next.

The position's acceleration in the body frame is (u1 - v2 u3, u2 + v1 u3) (the first two rows
of A_sigma under eq. (c_un), turned by -theta): moving u1 and u2 with u3 keeps it, so the
position error follows its designed dynamics while the third output takes the ramp.

Pure: no bus, no clock.
"""

from __future__ import annotations

from collections.abc import Sequence

from mecanum.kinematics import Geometry

Input = tuple[float, float, float]
FLOOR = 0.2
"""The share of the room u3 always has."""


class YawRateShaper:
    """Bounds the change of u3 between periods; ``room`` None: drives that do not ramp."""

    def __init__(self, geometry: Geometry, period: float, room: float | None) -> None:
        """``room``: how far [rad/s] a wheel's command may change in a period."""
        self.geometry = geometry
        self.period = period
        self.room = room
        self.yaw_rate = 0.0
        """The yaw rate [rad/s] last given out (the wheels start at rest)."""
        self.shaped = 0
        """Periods whose yaw rate was held back."""
        self._accelerations = 0.0
        """|u1| + |u2| of the last period [m/s^2]."""

    def reset(self, yaw_rate: float = 0.0) -> None:
        """Start again from ``yaw_rate`` [rad/s] (the wheels held at zero: 0)."""
        self.yaw_rate = yaw_rate
        self._accelerations = 0.0

    def step(self, x: Sequence[float], u: Input) -> Input:
        """The input (u1 [m/s^2], u2 [m/s^2], u3 [rad/s]) to apply this period, from the law's
        ``u`` at the state ``x`` = (x, y, theta, v1, v2)."""
        u1, u2, u3 = u
        if self.room is None:
            self.yaw_rate = u3
            return u
        step = self.step_bound()
        last = self.yaw_rate
        if abs(u3 - last) <= step:
            applied = u
        else:
            self.shaped += 1
            shaped = last + step if u3 > last else last - step
            change = shaped - u3
            applied = (u1 + x[4] * change, u2 - x[3] * change, shaped)
        self.yaw_rate = applied[2]
        self._accelerations = abs(applied[0]) + abs(applied[1])
        return applied

    def step_bound(self) -> float:
        """How far [rad/s] u3 may move this period.

        A wheel turns at (v1 -+ v2 -+ k u3) / r, so from one period's command to the next it
        moves by (|u1| + |u2|) h / r from the extension and k |du3| / r from the yaw rate. What
        the last period's accelerations leave of the room goes to u3, at least FLOOR of it, so
        that the yaw rate always moves (a transient whose accelerations alone exceed the ramp
        saturates the drives whatever is done here).
        """
        assert self.room is not None
        r, k = self.geometry.wheel_radius, self.geometry.k
        left = self.room - self._accelerations * self.period / r
        return max(FLOOR * self.room, left) * r / k
