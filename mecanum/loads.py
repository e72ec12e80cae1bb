"""Where the wheels stand and what each carries: shared by the simulated robot and the law's
limits (controller/limits.py), which must agree on how the weight is shared.

Body frame: x forward, y left, origin at the centre of the four wheels.
"""

from __future__ import annotations

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel

GRAVITY = 9.80665  # [m/s^2]


def wheel_position(robot: config.Robot, wheel: Wheel) -> tuple[float, float]:
    """(x_i, y_i) [m] of the wheel's contact, body frame."""
    lx, ly = robot.half_length, robot.half_width
    return {
        Wheel.FL: (lx, ly),
        Wheel.FR: (lx, -ly),
        Wheel.RR: (-lx, -ly),
        Wheel.RL: (-lx, ly),
    }[wheel]


def static_loads(robot: config.Robot, plant: config.Plant) -> tuple[float, float, float, float]:
    """Each wheel's share of the weight on a flat floor [N] (FL, FR, RR, RL).

    Four supports carry a rigid body statically indeterminately; with equally stiff wheels the
    loads are bilinear in the centre of mass (cx, cy), which balances the weight and both of its
    moments: N_i = m g / 4 (1 + cx x_i / lx^2 + cy y_i / ly^2).
    """
    cx, cy = plant.com_offset
    lx, ly = robot.half_length, robot.half_width
    quarter = plant.mass * GRAVITY / 4.0
    loads = []
    for wheel in WHEELS:
        x, y = wheel_position(robot, wheel)
        loads.append(quarter * (1.0 + cx * x / lx**2 + cy * y / ly**2))
    return loads[0], loads[1], loads[2], loads[3]
