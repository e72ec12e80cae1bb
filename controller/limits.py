"""What the robot can do: each wheel's speed, ramp, torque and grip, from the scenario.

The law asks for body accelerations and a yaw rate; the robot gives them through four wheels,
each bounded by

- its speed: ``robot.max_wheel_speed`` and the drive's ``vel_limit`` [rad/s];
- its drive's setpoint ramp (VEL_RAMP, ``controller.ramp_rate``), of which a period's command
  change uses at most RAMP_SHARE, so that every drive reaches each command within its period
  [rad/s^2];
- its drive's torque: ``drive.current_limit`` times the torque constant and the gear, a
  ``limits.current_margin`` of it, less the drivetrain's and the wheel's friction [Nm];
- the floor's grip along its roller's axis: ``plant.friction_coefficient`` times the wheel's
  static load, a ``limits.grip_margin`` of it [N].

A body force (Fx, Fy) and yaw moment Mz are shared among the wheels as the least-squares
inverse of the kinematics shares them (each wheel's torque r/4 (Fx -+ Fy -+ Mz / k)), which is
how four equal velocity loops on a rigid body share it; the roller carries the wheel's force
along its axis, at 45 degrees to the wheel's, so it asks the floor for sqrt(2) tau / r.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, Geometry
from mecanum_hil.mecanum.loads import static_loads
from mecanum_hil.mecanum.protocol import WheelScaling

RAMP_SHARE = 0.8
"""The share of the drives' ramp a period's command may change by (the rest is the lag's)."""
SIGNS: tuple[tuple[float, float], ...] = ((-1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0))
"""Per wheel (FL, FR, RR, RL), the signs of v2 and k w in its speed (v1 -+ v2 -+ k w) / r."""
_SQRT2 = math.sqrt(2.0)


def wheel_ramps(scenario: config.Scenario) -> tuple[float, ...]:
    """Each wheel's setpoint ramp [rad/s^2] as ``controller.ramp_rate`` gives it (FL, FR, RR,
    RL); inf where the drives do not ramp (PASSTHROUGH, or no ramp_rate)."""
    ramp = scenario.controller.ramp_rate
    if scenario.drive.input_mode == "passthrough" or ramp is None:
        return (math.inf,) * len(WHEELS)
    scaling = WheelScaling.of(scenario.robot)
    return tuple(abs(scaling.to_wheel(w, ramp)) for w in WHEELS)


@dataclass(frozen=True)
class RobotLimits:
    """The robot's limits per wheel (FL, FR, RR, RL) and what the sharing of a demand needs."""

    geometry: Geometry
    period: float
    """[s]"""
    mass: float
    """[kg]"""
    yaw_inertia: float
    """About the centre of the wheels [kg m^2]."""
    wheel_inertia: float
    """Each wheel's spin inertia, its motor's rotor reflected through the gear [kg m^2]."""
    max_speed: float
    """[rad/s]"""
    ramp: tuple[float, ...]
    """RAMP_SHARE of each drive's ramp [rad/s^2]; inf where the drives do not ramp."""
    torque: tuple[float, ...]
    """The torque a wheel may be asked for, friction included [Nm]."""
    coulomb: tuple[float, ...]
    """The drivetrain's Coulomb friction and the wheel's rolling resistance at the wheel [Nm]."""
    viscous: float
    """The drivetrain's viscous friction at the wheel [Nm s/rad]."""
    grip: tuple[float, ...]
    """The force along its roller's axis a wheel may ask of the floor [N]."""

    @classmethod
    def of(cls, scenario: config.Scenario) -> RobotLimits:
        robot, plant, drive, limits = (
            scenario.robot,
            scenario.plant,
            scenario.drive,
            scenario.limits,
        )
        gear, r = robot.gear_ratio, robot.wheel_radius
        loads = static_loads(robot, plant)
        cx, cy = plant.com_offset
        stall = limits.current_margin * gear * drive.torque_constant * drive.current_limit
        vel_limit = drive.vel_limit * 2.0 * math.pi / gear
        return cls(
            geometry=robot.geometry,
            period=scenario.period,
            mass=plant.mass,
            yaw_inertia=plant.yaw_inertia + plant.mass * (cx * cx + cy * cy),
            wheel_inertia=plant.wheel_inertia + gear * gear * drive.rotor_inertia,
            max_speed=min(robot.max_wheel_speed, vel_limit),
            ramp=tuple(RAMP_SHARE * ramp for ramp in wheel_ramps(scenario)),
            torque=(stall,) * len(WHEELS),
            coulomb=tuple(
                gear * drive.coulomb_friction + plant.rolling_resistance * n * r for n in loads
            ),
            viscous=gear * gear * drive.viscous_friction,
            grip=tuple(limits.grip_margin * plant.friction_coefficient * n for n in loads),
        )

    def acceleration(self) -> float:
        """The body acceleration [m/s^2] the robot gives in every direction from rest, not
        turning: a wheel's speed moves by |a_x -+ a_y| / r, sqrt(2) |a| / r at the worst."""
        r = self.geometry.wheel_radius
        per_wheel = self.mass * r / 4.0
        bounds = []
        for i in range(len(WHEELS)):
            bounds.append(r * self.ramp[i])
            torque = self.torque[i] - self.coulomb[i]
            bounds.append(max(0.0, torque) / (per_wheel + self.wheel_inertia / r))
            bounds.append(self.grip[i] * r / (_SQRT2 * per_wheel))
        return min(bounds) / _SQRT2

    def speed(self) -> float:
        """The body speed [m/s] the wheels give in every direction, not turning."""
        return self.geometry.wheel_radius * self.max_speed / _SQRT2

    def yaw_acceleration(self) -> float:
        """The yaw acceleration [rad/s^2] the robot gives from rest, not translating."""
        r, k = self.geometry.wheel_radius, self.geometry.k
        share = self.yaw_inertia * r / (4.0 * k)  # a wheel's torque per rad/s^2 of the body's
        bounds = []
        for i in range(len(WHEELS)):
            bounds.append(r * self.ramp[i] / k)
            torque = max(0.0, self.torque[i] - self.coulomb[i])
            bounds.append(torque / (share + self.wheel_inertia * k / r))
            bounds.append(self.grip[i] * r / (_SQRT2 * share))
        return min(bounds)

    def yaw_rate(self) -> float:
        """The yaw rate [rad/s] the wheels give, not translating."""
        return self.geometry.wheel_radius * self.max_speed / self.geometry.k

    def gate_yaw_rate(self, top_speed: float) -> float:
        """The yaw rate [rad/s] energy-saving mode may start with on a reference whose top speed
        is ``top_speed`` [m/s]: its centripetal acceleration within what the grip gives a
        translation, and within half the wheels' yaw rate."""
        centripetal = self.acceleration() / max(top_speed, 0.1)
        return min(centripetal, 0.5 * self.yaw_rate())
