"""Where a Mecanum wheel touches the floor: the roller's axes, the wheel loads, the force laws.

Body frame: x forward, y left, origin at the centre of the four wheels. Wheel i sits at
(x_i, y_i); the roller touching the floor has its axis along a_i, at 45 degrees, and rolls
freely along b_i, perpendicular to it. With wheel speed Omega_i [rad/s] (ros2_controllers'
sign: positive drives the robot forward) and the body's velocity at the contact v_ci, the
roller's surface point on the floor moves at v_ci - r Omega_i e_x relative to the floor, less
the roller's own spin along b_i. So:

- ``s_i = (v_ci - r Omega_i e_x) . a_i`` is the slip along the roller's axis, where the floor
  grips through Coulomb friction: F_a = -mu' N tanh(s / v_s) (regularized, saturating at what
  the friction circle below leaves of mu N: a demand for more than the floor can give slips);
- ``rho_i = (v_ci - r Omega_i e_x) . b_i`` is the roller's rolling speed (its spin times its
  radius), resisted by its bearing's friction and its rolling resistance.

The floor's force on the roller shares one friction circle: what the roller's resistance takes
along b_i (F_b) is not there for the grip along its axis, |F_a| <= sqrt((mu N)^2 - F_b^2).
The roller's plain bearing carries the contact's force whole, |(N, F_a, F_b)| (the radial part
on its pin, the axial part on its end faces at about the pin's radius): its friction force at
the contact is mu_b |F| r_pin / r_roller. The wheel's and the roller's rolling resistances are
the one rubber contact rolling two ways, over the roller's length as the wheel turns (r Omega)
and around it as the roller spins (rho): their power is N |(c_w r Omega, c_r rho)|, the two
components of one vector (an elliptic law: each alone as before, together less than their sum).
The bearing's load is the contact's force of the step before (explicit: it changes slowly).

With s = 0 every wheel speed is the inverse kinematics of the body's twist, which fixes the
axes: a = (1, -1) / sqrt(2) for FL and RR, (1, 1) / sqrt(2) for FR and RL. Driving straight
ahead the rollers do not spin (rho = 0); driving sideways every roller spins at sqrt(2) v / r_r:
that spin, its bearing and its rolling resistance are what sideways motion pays on top of
forward motion (Hou et al., Symmetry 2019; zhou2016experimental in the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.loads import GRAVITY, static_loads, wheel_position

__all__ = [
    "GRAVITY", "ROLLER_AXES", "Contact", "contacts", "normal_loads", "rolling_direction",
    "wheel_position",
]  # fmt: skip

_H = 1.0 / math.sqrt(2.0)
ROLLER_AXES: dict[Wheel, tuple[float, float]] = {
    Wheel.FL: (_H, -_H),
    Wheel.FR: (_H, _H),
    Wheel.RR: (_H, -_H),
    Wheel.RL: (_H, _H),
}
"""a_i, the axis of the roller on the floor (body frame)."""


def rolling_direction(wheel: Wheel) -> tuple[float, float]:
    """b_i: perpendicular to the roller's axis, pointing forward."""
    ax, ay = ROLLER_AXES[wheel]
    return (-ay, ax) if -ay > 0 else (ay, -ax)


def normal_loads(scenario: config.Scenario) -> tuple[float, float, float, float]:
    """Each wheel's share of the weight [N] (FL, FR, RR, RL): the static loads
    (:func:`mecanum.loads.static_loads`); on blocks, none."""
    if scenario.plant.on_blocks:
        return (0.0, 0.0, 0.0, 0.0)
    return static_loads(scenario.robot, scenario.plant)


@dataclass(frozen=True)
class Contact:
    """One wheel's contact: geometry and the constants of its force laws (SI)."""

    x: float
    y: float
    ax: float
    ay: float
    bx: float
    by: float
    alpha: tuple[float, float, float]
    """d s / d (u, v, w): how the body's twist at the origin slips the roller along its axis."""
    beta: tuple[float, float, float]
    """d rho / d (u, v, w): how it spins the roller."""
    grip: float
    """mu N: the most the floor gives at the contact [N]."""
    load: float
    """N, the wheel's normal load [N]."""
    rolling: float
    """c_w N: the wheel's rolling resistance, as a force at its rim [N]."""
    roller_rolling: float
    """c_r N: the roller's rolling resistance [N]."""
    bearing: float
    """mu_b r_pin / r_roller: the roller bearing's friction at the contact per newton of the
    contact's force [-]."""


def contacts(scenario: config.Scenario) -> list[Contact]:
    """The four contacts, in wheel order."""
    robot, plant = scenario.robot, scenario.plant
    bearing = plant.roller_bearing_friction * plant.roller_pin_radius / plant.roller_radius
    result = []
    for wheel, load in zip(WHEELS, normal_loads(scenario), strict=True):
        x, y = wheel_position(robot, wheel)
        ax, ay = ROLLER_AXES[wheel]
        bx, by = rolling_direction(wheel)
        contact = Contact(
            x, y, ax, ay, bx, by,
            (ax, ay, -ax * y + ay * x),
            (bx, by, -bx * y + by * x),
            plant.friction_coefficient * load,
            load,
            plant.rolling_resistance * load,
            plant.roller_rolling_resistance * load,
            bearing,
        )  # fmt: skip
        result.append(contact)
    return result
