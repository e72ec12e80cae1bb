"""The kinematic plant: ideal velocity loops on the wheels, the robot moved by their kinematics.

Each wheel's speed follows its loop's target through a first-order lag tau = J / vel_gain, J
the inertia its motor drives (rotor, wheel, and a quarter of the robot's mass at the rim,
reflected through the gear): the loop a proportional gain makes of a pure inertia, with no
friction or load to hold it back, so there is nothing for an integrator to do. In torque
control the torque accelerates J against the motor's friction. The floor neither slips nor
gives: the four wheels of the rigid robot turn as one twist (eq. 4w), so the part of the four
loops' pushes that no twist makes, the wheels working against each other (one whose command came
late, ramps that end at different times), is taken by the ground; equal inertias make that the
orthogonal projection out of the kernel FL + FR - RR - RL, and a constraint that does no work on
the motion (the energy account stays exact). The robot's pose moves by the forward kinematics of
the wheel speeds, the mean speed over each step, as the angles integrate them: the pose stays
the one the encoder angles imply. The torque a motor reports is what its loop gave, J alpha plus
friction: this is the exact model the controller compensates. On blocks each wheel turns
alone and the robot stays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mecanum_hil.firmware_sim.electrical import MotorModel
from mecanum_hil.firmware_sim.mechanics import TWO_PI, TorqueLaw, balance
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, advance_pose, inverse
from mecanum_hil.mecanum.noise import VelocityDisturbance
from mecanum_hil.mecanum.protocol import WheelScaling

_INCOMPATIBLE = (1.0, 1.0, -1.0, -1.0)
"""Wheel speeds (FL, FR, RR, RL) of no twist: the kernel of the forward kinematics (eq. 4w)."""


def lumped_inertia(scenario: config.Scenario) -> float:
    """The inertia one motor drives in the kinematic plant, at its shaft [kg m^2]; on blocks
    the robot's mass is not on the wheels."""
    robot, plant = scenario.robot, scenario.plant
    carried = 0.0 if plant.on_blocks else plant.mass * robot.wheel_radius**2 / 4.0
    wheel_side = plant.wheel_inertia + carried
    return scenario.drive.rotor_inertia + wheel_side / robot.gear_ratio**2


class KinematicDrivetrain:
    """Four ideal loops and the robot's pose (x [m], y [m], theta [rad])."""

    def __init__(self, scenario: config.Scenario) -> None:
        self.geometry = scenario.robot.geometry
        self.scaling = WheelScaling.of(scenario.robot)
        self.motor = MotorModel.of(scenario.drive)
        self.motor_inertia = lumped_inertia(scenario)
        self._inertia_rev = self.motor_inertia * TWO_PI
        """[Nm/(rev/s^2)], as the firmware counts an inertia."""
        start = scenario.initial_state
        self.x, self.y, self.theta = start.x, start.y, start.theta
        moving = inverse(self.geometry, start.v1, start.v2, 0.0)
        self.motor_speed = [self.scaling.to_motor(w, moving[w]) for w in WHEELS]
        """The scenario's initial velocity is the robot's [rev/s at the motor]."""
        if scenario.plant.on_blocks:
            self.motor_speed = [0.0] * 4
        self.motor_angle = [0.0] * 4
        self.motor_torque = [0.0] * 4
        self.mean_speed = [0.0] * 4
        self.disturbance = [0.0] * 4
        """The noise's share of each wheel's speed [rev/s at the motor]."""
        self._to_wheel = [self.scaling.to_wheel(w, 1.0) for w in WHEELS]
        mode = [sign * f for sign, f in zip(_INCOMPATIBLE, self._to_wheel, strict=True)]
        norm = math.sqrt(sum(m * m for m in mode))
        self._slip_mode = [m / norm for m in mode]
        """The motor speeds no twist makes (FL + FR - RR - RL at the wheels), unit length."""
        self._held = not scenario.plant.on_blocks
        """The floor couples the wheels; on blocks each turns alone."""
        self._lags: dict[tuple[float, float], float] = {}
        self._energy = dict.fromkeys(("electrical", "copper", "motor_friction"), 0.0)
        self._initial_kinetic = self._kinetic()
        """What the scenario's initial velocity gave the robot [J]: the account counts from it."""

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta

    def disturb(self, noise: VelocityDisturbance, t: float) -> None:
        """The noise on u as the body twist it adds to the robot's, mapped onto the wheels by
        the inverse kinematics so that the encoders see it: the integrals of n1, n2 move the
        velocities, n3 the yaw rate, as in the offline model."""
        twist = noise.advance(t)
        for wheel, speed in zip(WHEELS, inverse(self.geometry, *twist), strict=True):
            self.disturbance[wheel] = self.scaling.to_motor(wheel, speed)

    def _lag(self, gain: float, dt: float) -> float:
        """1 - exp(-dt / tau) of the loop's lag tau = J / gain (cached: gains rarely change)."""
        key = (gain, dt)
        lag = self._lags.get(key)
        if lag is None:
            lag = 1.0 - math.exp(-dt * gain / self._inertia_rev) if gain > 0 else 0.0
            self._lags[key] = lag
        return lag

    def step(self, laws: Sequence[TorqueLaw], dt: float) -> None:
        motor, inertia = self.motor, self._inertia_rev
        speeds, angles, torques, means = (
            self.motor_speed, self.motor_angle, self.motor_torque, self.mean_speed,
        )  # fmt: skip
        previous = list(speeds)
        pushes = [0.0] * 4  # what each motor alone would do to its speed this step [rev/s]
        for i, law in enumerate(laws):
            if law.gain < 0.0 or not law.powered:
                target = law.target + self.disturbance[i] if law.powered else 0.0
                pushes[i] = (target - previous[i]) * self._lag(-law.gain, dt)
            else:  # torque control: the torque accelerates the inertia against friction
                torques[i] = max(-law.limit, min(law.limit, law.offset))
                friction = motor.friction(previous[i] * TWO_PI)
                pushes[i] = (torques[i] - friction) / inertia * dt
        # The floor holds the wheels to one twist: the part of the pushes no twist makes (the
        # wheels working against each other) is what the rigid robot's constraint takes.
        slip_mode = self._slip_mode
        along = sum(p * n for p, n in zip(pushes, slip_mode, strict=True)) if self._held else 0.0
        energy = self._energy
        for i, law in enumerate(laws):
            speed = previous[i] + pushes[i] - along * slip_mode[i]
            mean = 0.5 * (previous[i] + speed)
            if law.gain < 0.0 or not law.powered:
                if law.powered:
                    friction = motor.friction(mean * TWO_PI)
                    torques[i] = inertia * pushes[i] / dt + friction
                else:
                    friction = torques[i] = 0.0
            else:
                friction = motor.friction(previous[i] * TWO_PI)
            torque = torques[i]
            speeds[i], means[i] = speed, mean
            angles[i] += mean * dt
            copper = motor.copper_loss(torque / motor.torque_constant) * dt
            energy["electrical"] += torque * mean * TWO_PI * dt + copper
            energy["copper"] += copper
            energy["motor_friction"] += friction * mean * TWO_PI * dt
        if not self._held:
            return  # on blocks: the wheels turn, the robot stays
        f = self._to_wheel
        self.x, self.y, self.theta = advance_pose(
            self.geometry,
            (self.x, self.y, self.theta),
            means[0] * f[0] * dt,
            means[1] * f[1] * dt,
            means[2] * f[2] * dt,
            means[3] * f[3] * dt,
        )

    def _kinetic(self) -> float:
        """The lumped inertias' kinetic energy [J]."""
        return 0.5 * self.motor_inertia * sum((TWO_PI * w) ** 2 for w in self.motor_speed)

    def telemetry(self) -> tuple[float, ...]:
        motor = self.motor
        powers = [
            torque * mean * TWO_PI + motor.copper_loss(torque / motor.torque_constant)
            for torque, mean in zip(self.motor_torque, self.mean_speed, strict=True)
        ]
        return (0.0,) * 8 + tuple(powers)

    def account(self) -> dict[str, float]:
        """The energy account [J]: the kinetic energy is the lumped inertias' (the robot's
        mass among them), the ideal loop's; no floor, no rollers, no slip."""
        kinetic = self._kinetic() - self._initial_kinetic
        return balance(
            {
                **self._energy,
                "rolling": 0.0,
                "roller": 0.0,
                "slip": 0.0,
                "kinetic": kinetic,
                "disturbance": 0.0,
            }
        )
