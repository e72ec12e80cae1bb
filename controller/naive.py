"""The paper's motivating baseline: eqs. (contrUFull) and (contrUUnd) switched directly.

Dexterous mode is the kinematic controller (contrUFull), relative degree {1, 1, 1]: it sets
(v1, v2, v3) directly. Energy-saving mode is the dynamic-extension unicycle controller (contrUUnd):
v2 = 0, v1 integrated from v1'. Switching between them makes v2 jump to zero and changes the order
of the position error dynamics at every switch, which is what the unified law avoids.

Gains from the scenario: k_p = position_p (L^1_1) for both, k_d = position_d (L^2_1),
k_p3 = orientation (L^1_2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mecanum_hil.controller.trajectories import Sample
from mecanum_hil.mecanum.errors import SingularityError
from mecanum_hil.mecanum.kinematics import wrap_angle


class NaiveSwitching:
    """(contrUFull) in dexterous mode, (contrUUnd) in energy-saving mode."""

    def __init__(self, kp: Sequence[float], kd: Sequence[float], kp3: float) -> None:
        self.kp, self.kd, self.kp3 = tuple(kp), tuple(kd), kp3

    def dexterous(self, x: Sequence[float], ref: Sample) -> tuple[float, float, float]:
        """(v1, v2, v3) of eq. (contrUFull) [m/s, m/s, rad/s]."""
        px, py, theta = x[0], x[1], x[2]
        wx = ref.x[1] + self.kp[0] * (ref.x[0] - px)
        wy = ref.y[1] + self.kp[1] * (ref.y[0] - py)
        c, s = math.cos(theta), math.sin(theta)
        v3 = ref.theta[1] + self.kp3 * wrap_angle(ref.theta[0] - theta)
        return c * wx + s * wy, -s * wx + c * wy, v3

    def energy_saving(self, x: Sequence[float], ref: Sample) -> tuple[float, float]:
        """(v1', v3) of eq. (contrUUnd) with v2 = 0 [m/s^2, rad/s]."""
        px, py, theta, v1 = x[0], x[1], x[2], x[3]
        c, s = math.cos(theta), math.sin(theta)
        w1 = ref.x[2] + self.kp[0] * (ref.x[0] - px) + self.kd[0] * (ref.x[1] - v1 * c)
        w2 = ref.y[2] + self.kp[1] * (ref.y[0] - py) + self.kd[1] * (ref.y[1] - v1 * s)
        if abs(v1) < 1e-9:
            raise SingularityError("naive energy-saving law is singular at v1 = 0")
        return c * w1 + s * w2, (-s * w1 + c * w2) / v1
