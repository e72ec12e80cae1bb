"""A commissioning step before the run: a short, slow motion the IMU checks the wheels by.

Between start-up and the scenario's first period the robot drives forward slowly, stops, turns
slowly and stops (``PROGRAM``: about 7 cm and 0.3 rad). Each segment is judged whole at its end,
from the wheels' turn and the gyroscope's (controller/witness.py reads it):

- driving forward, the body must not turn: one that turns by more than TURN_LIMIT has a wheel
  that pushes the wrong way; the wheel whose reversal explains the gyroscope is named (a
  reversed motor, ``robot.directions``);
- turning, the gyroscope's turn over the wheels' must be within RATIO_LIMIT (5 %) of 1: otherwise
  ``robot.wheel_radius`` or ``robot.gear_ratio`` does not describe the robot.

Pure: no bus, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.witness import reversed_wheel
from mecanum.kinematics import Geometry, forward

TURN_LIMIT = 0.02
"""[rad]"""
RATIO_LIMIT = 0.05
"""[-]"""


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

    def __init__(self, geometry: Geometry, period: float) -> None:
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
        self, t: float, speeds: tuple[float, float, float, float], gyro: float | None
    ) -> str | None:
        """The wheels' speeds [rad/s] and the gyroscope's yaw rate [rad/s] at t [s]; why the
        robot does not move as the configuration says, at a segment's end, or None."""
        if self.done or self.started is None:
            return None
        h = self.period
        self._wheels += forward(self.geometry, *speeds)[2] * h
        self._body += (gyro or 0.0) * h
        self._speeds.append(speeds)
        segment = PROGRAM[self._index]
        if t - self._since < segment.duration - 1e-9:
            return None
        reason = self._judge(segment) if gyro is not None else None
        self._index += 1
        self._since, self._wheels, self._body, self._speeds = t, 0.0, 0.0, []
        return reason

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
