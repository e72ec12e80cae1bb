"""A commissioning step before the run: a short, slow motion the IMU checks the wheels by.

Between start-up and the scenario's first period the robot drives forward slowly, stops, turns
slowly and stops (``PROGRAM``: about 7 cm and 0.3 rad). Each segment is judged whole at its end,
from the wheels' turn and the gyroscope's (controller/witness.py reads it):

- driving forward, the body must not turn: one that turns by more than TURN_LIMIT has a wheel
  that pushes the wrong way; the wheel whose reversal explains the gyroscope is named (a
  reversed motor, ``robot.directions``);
- turning, the gyroscope's turn over the wheels' must be within RATIO_LIMIT (5 %) of 1: otherwise
  ``robot.wheel_radius`` or ``robot.gear_ratio`` does not describe the robot.

Without an IMU the drives' torques judge the forward segment (``controller.torque_check``; the
torque check itself names a reversed motor there, the wheels fighting): the torque over the
segment's last 0.3 s, at constant speed, is each wheel's friction; the rest of the segment's
torque impulse is the momentum the acceleration gave. The configured robot's momentum
(controller/torque_check.py's model: the body's share r/4 m dv and the wheel's spin) over the
measured one is MOMENTUM_RATIO[0] to MOMENTUM_RATIO[1] on a robot as configured; the body's
share goes as (r_true / r)^2 (the odometry's dv and the torque's lever both scale with the radius)
and as the mass, so a radius a few per cent off hides in plant.mass's uncertainty and in the
torques' scatter: the bounds name a radius some 30 % off or more (a halved one), not 10 %.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.controller.limits import SIGNS, RobotLimits
from mecanum_hil.controller.witness import reversed_wheel
from mecanum_hil.mecanum.kinematics import Geometry, forward

TURN_LIMIT = 0.02
"""[rad]"""
RATIO_LIMIT = 0.05
"""[-]"""
MOMENTUM_RATIO = (0.45, 1.6)
"""The measured momentum of the forward acceleration over the configured robot's that passes
[-]. On the shipped circle with its noise (seeds 1 and 2, both plants) a robot as configured
gave 0.68-0.81 (the torques' lag and the noise's scatter), a radius 10 % smaller 0.55-0.67, 10 %
larger 0.84-0.97, halved 0.16-0.28: a radius some 30 % off or more is named, 10 % is not."""
HOLD = 0.3
"""The forward segment's last seconds whose torque is taken as the friction [s]."""
SMOOTHING = 0.5
"""[rad/s] as controller/torque_check.py: the friction's sign taken as tanh(speed / SMOOTHING)."""
Quad = tuple[float, float, float, float]


@dataclass(frozen=True)
class Segment:
    """A constant twist held for ``duration`` [s] after a linear ramp of ``ramp`` [s]."""

    name: str
    twist: tuple[float, float, float]
    """(v1 [m/s], v2 [m/s], w [rad/s])"""
    duration: float
    ramp: float = 0.2


PROGRAM = (
    Segment("forward", (0.1, 0.0, 0.0), 0.8),
    Segment("rest", (0.0, 0.0, 0.0), 0.3, 0.0),
    Segment("turn", (0.0, 0.0, 0.4), 0.8),
    Segment("rest", (0.0, 0.0, 0.0), 0.3, 0.0),
)


class Commissioning:
    """The program's twist at each period, and its verdict on what the wheels and the IMU saw."""

    def __init__(
        self, geometry: Geometry, period: float, limits: RobotLimits | None = None
    ) -> None:
        """``limits``: the configured robot whose torques judge the forward segment where no
        gyroscope does (None: not judged by torque)."""
        self.limits = limits
        self._torques: list[Quad | None] = []
        self.momentum_ratio: float | None = None
        """The forward acceleration's measured momentum over the configured robot's [-]."""
        self.geometry = geometry
        self.period = period
        self.started: float | None = None
        self._index = 0
        self._since = 0.0
        self._wheels = 0.0
        """The wheels' turn over the segment so far [rad]."""
        self._body = 0.0
        """The gyroscope's [rad]."""
        self._speeds: list[tuple[float, float, float, float]] = []

    @property
    def done(self) -> bool:
        return self._index >= len(PROGRAM)

    def twist(self, t: float) -> tuple[float, float, float]:
        """The twist to command at t [s]; the first call starts the program."""
        if self.started is None:
            self.started = self._since = t
        if self.done:
            return (0.0, 0.0, 0.0)
        segment = PROGRAM[self._index]
        elapsed = t - self._since
        share = 1.0 if segment.ramp <= 0.0 else min(1.0, elapsed / segment.ramp)
        return tuple(share * value for value in segment.twist)  # type: ignore[return-value]

    def observe(
        self,
        t: float,
        speeds: tuple[float, float, float, float],
        gyro: float | None,
        torques: Quad | None = None,
    ) -> str | None:
        """The wheels' speeds [rad/s], the gyroscope's yaw rate [rad/s] and the wheels' torques
        [Nm] at t [s] (None: none); why the robot does not move as the configuration says, at a
        segment's end, or None."""
        if self.done or self.started is None:
            return None
        h = self.period
        self._wheels += forward(self.geometry, *speeds)[2] * h
        self._body += (gyro or 0.0) * h
        self._speeds.append(speeds)
        self._torques.append(torques)
        segment = PROGRAM[self._index]
        if t - self._since < segment.duration - 1e-9:
            return None
        if gyro is not None:
            reason = self._judge(segment)
        else:
            reason = self._momentum() if segment.name == "forward" else None
        self._index += 1
        self._since, self._wheels, self._body, self._speeds = t, 0.0, 0.0, []
        self._torques = []
        return reason

    def _momentum(self) -> str | None:
        """The forward segment judged by its torques (no gyroscope), or None where it passes or
        the torques are missing."""
        limits, h = self.limits, self.period
        speeds, torques = self._speeds, self._torques
        if limits is None or len(speeds) < 2 or sum(x is None for x in torques) > len(speeds) // 5:
            return None
        hold = max(1, round(HOLD / h))
        share = [[math.tanh(s[i] / SMOOTHING) for i in range(4)] for s in speeds]
        friction = []
        for i in range(4):
            held = [(q[i], share[j][i]) for j, q in enumerate(torques[-hold:], len(speeds) - hold)
                    if q is not None]  # fmt: skip
            signs = sum(sign for _, sign in held)
            friction.append(sum(q for q, _ in held) / signs if abs(signs) > 0.5 else 0.0)
        measured = 0.0
        for j, q in enumerate(torques):
            if q is not None:
                measured += sum(q[i] - friction[i] * share[j][i] for i in range(4)) * h
        first, last = forward(self.geometry, *speeds[0]), forward(self.geometry, *speeds[-1])
        r, k = self.geometry.wheel_radius, self.geometry.k
        body = spin = 0.0
        for i, (s2, s3) in enumerate(SIGNS):
            spin += limits.wheel_inertia * (speeds[-1][i] - speeds[0][i])
            body += 0.25 * r * limits.mass * ((last[0] - first[0]) + s2 * (last[1] - first[1]))
            body += 0.25 * r * s3 * limits.yaw_inertia * (last[2] - first[2]) / k
        if body <= 0.0:
            return None
        ratio = measured / (body + spin)
        self.momentum_ratio = ratio
        if MOMENTUM_RATIO[0] <= ratio <= MOMENTUM_RATIO[1]:
            return None
        return (
            f"commissioning: accelerating forward the wheels' torques gave {ratio:.2f} times the "
            "momentum the configured robot needs: robot.wheel_radius or robot.gear_ratio does "
            "not describe the robot (the body's share goes as the square of the true radius "
            "over the configured), or plant.mass is off"
        )

    def _judge(self, segment: Segment) -> str | None:
        if segment.name == "forward" and abs(self._body - self._wheels) > TURN_LIMIT:
            wheel = self._reversed()
            cause = (
                f"wheel {wheel} turns against robot.directions (a reversed motor?)"
                if wheel is not None
                else "a wheel pushes the wrong way or slips"
            )
            return (
                f"commissioning: driving forward the robot turned {self._body:.3f} rad, the "
                f"wheels {self._wheels:.3f} rad: {cause}"
            )
        if segment.name == "turn" and self._wheels != 0.0:
            ratio = self._body / self._wheels
            if abs(ratio - 1.0) > RATIO_LIMIT:
                return (
                    f"commissioning: turning, the gyroscope measured {ratio:.2f} times the wheels' "
                    "turn: robot.wheel_radius or robot.gear_ratio does not describe the robot "
                    f"(about {ratio:.2f} times the configured radius)"
                )
        return None

    def _reversed(self) -> str | None:
        """The wheel whose reversal would have turned the robot as the gyroscope says."""
        return reversed_wheel(
            self.geometry, self.period, self._speeds, self._wheels, self._body, 0.5
        )
