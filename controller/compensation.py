"""Delay and lag compensation: the wheel commands the drives need to reach the law's velocities.

The law of Theorem 1 assumes that the wheels turn at the commanded speeds at once. Real drives
answer a command after a dead time L and follow it through a first-order lag tau behind a
setpoint ramp (controller/drive_model.py). Each period the compensation

1. predicts each wheel over the delay: from its latest encoder sample (angle, speed, time t_e),
   the model's response to the commands in flight carries it to t + L, plus the measured
   speed's departure from the model's (a disturbance the encoders saw, held);
2. gives the law the state it will act on: the pose at t + L, and the velocities (v1, v2)
   corrected by that departure;
3. evaluates the law at the middle of the period its input will be held: the state is carried
   half a period further under the input held last (the law's own model). A held input then
   follows the continuous law to second order in h; taken at the start of the period, one order
   less (1.7 mm against 0.5 mm RMS after two switches at 100 Hz, offline, no drives);
4. commands the wheels so that each covers, over the period, the angle of the law's motion:
   the ramp of (v1 + u1 s, v2 + u2 s) with the yaw rate u3 held, seen as a ramp of slope u3'
   through the periods' midpoints, through inverse kinematics (drive_model.RampFollower: a
   lagging wheel covers the ramp's angle a constant delay behind it, and ends each period there
   whatever speed it started at).

Pure: no bus, no clock; the node gives every time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

from mecanum_hil.controller.drive_model import DriveModel, DriveParams, ramp_follower
from mecanum_hil.mecanum.kinematics import Geometry, forward

Quad = tuple[float, float, float, float]
HISTORY = 64
"""Model states kept to compare with encoder samples that arrived late [periods]."""


class Compensation:
    """Four drive models fed with the commands sent; wheel order FL, FR, RR, RL."""

    def __init__(self, params: Sequence[DriveParams], period: float) -> None:
        self.models = [DriveModel(p) for p in params]
        self.period = period
        self.dead_time = params[0].dead_time
        self.followers = [ramp_follower(p.lag, period) for p in params]
        self._ahead: list[float] = [0.0] * len(params)
        """The model's wheel speeds [rad/s] when the next command takes effect."""
        self._history: deque[tuple[float, Quad, Quad]] = deque(maxlen=HISTORY)
        self._last_rate: float | None = None
        self._expected_heading: float | None = None

    def reset(self, t: float, speeds: Sequence[float]) -> None:
        """Start the models at time t [s] from the measured wheel speeds [rad/s]."""
        for model, w in zip(self.models, speeds, strict=True):
            model.reset(t, w)
        self._history.clear()
        self._last_rate = None
        self._expected_heading = None
        self._record()

    @property
    def started(self) -> bool:
        """Whether the models run (from the first period of control on)."""
        return bool(self._history)

    def _record(self) -> None:
        m = self.models
        self._history.append(
            (
                m[0].t,
                (m[0].speed, m[1].speed, m[2].speed, m[3].speed),
                (m[0].angle, m[1].angle, m[2].angle, m[3].angle),
            )
        )

    def advance_to(self, t: float) -> None:
        if self.models[0].t >= t:
            return
        for model in self.models:
            model.advance_to(t)
        self._record()

    def sent(self, t: float, commands: Sequence[float]) -> None:
        """The wheel commands [rad/s] sent at time t [s]."""
        self.advance_to(t)
        for model, command in zip(self.models, commands, strict=True):
            model.send(t, command)

    def _at(self, t: float) -> tuple[Quad, Quad]:
        """The model's (speeds, angles) at the recorded time nearest t (newest first: a fresh
        sample is the common case)."""
        history = self._history
        best = history[-1]
        for entry in reversed(history):
            if abs(entry[0] - t) > abs(best[0] - t):
                break
            best = entry
        return best[1], best[2]

    def predict(
        self, t: float, speeds: Sequence[float], sampled_at: Sequence[float]
    ) -> tuple[list[float], list[float]]:
        """Wheel-angle increments [rad] from the samples to t + L, and the speed offsets [rad/s].

        ``speeds``: measured wheel speeds, sampled at the node times ``sampled_at`` [s].
        """
        end = t + self.dead_time
        shifts, offsets = [], []
        for i, model in enumerate(self.models):
            model_speeds, model_angles = self._at(sampled_at[i])
            ahead = model
            if end > model.t:
                ahead = model.copy()
                ahead.advance_to(end)
            offset = speeds[i] - model_speeds[i]
            shifts.append(ahead.angle - model_angles[i] + offset * (end - sampled_at[i]))
            self._ahead[i] = ahead.speed
            offsets.append(offset)
        return shifts, offsets

    def bounded_command(
        self,
        wheels: Sequence[float],
        start: Sequence[float],
        slopes: Sequence[float],
        limit: float,
    ) -> tuple[Quad, bool]:
        """The wheel commands [rad/s] that cover the ramps ``start`` + ``slopes`` s over the
        period, from the speeds the model predicts when they take effect.

        ``wheels``: the law's own wheel speeds, within ``limit`` already. Only what the
        compensation adds to them is scaled, so that no wheel exceeds ``limit``; returns the
        command and whether it was trimmed.
        """
        extra = [
            follower.command(r0, a, ahead) - w
            for follower, w, r0, a, ahead in zip(
                self.followers, wheels, start, slopes, self._ahead, strict=True
            )
        ]
        scale = 1.0
        for w, e in zip(wheels, extra, strict=True):
            if abs(w + e) > limit and e != 0.0:
                scale = min(scale, max(0.0, (math.copysign(limit, e) - w) / e))
        fl, fr, rr, rl = (w + scale * e for w, e in zip(wheels, extra, strict=True))
        return (fl, fr, rr, rl), scale < 1.0

    def align(self, theta: float, v1: float, v2: float) -> tuple[float, float]:
        """The extension (v1, v2) [m/s] turned by the heading the robot lost or gained [rad].

        The law integrates (v1, v2) in the body frame assuming theta' = u3; a drive that lags
        in yaw leaves the body elsewhere, and the same body velocity would then point the wrong
        way in the plane. Turning it by (expected - actual heading) keeps the world velocity the
        law integrated.
        """
        expected = self._expected_heading
        if expected is None:
            return v1, v2
        c, s = math.cos(expected - theta), math.sin(expected - theta)
        return c * v1 - s * v2, s * v1 + c * v2

    def expect_heading(self, theta: float) -> None:
        """The heading [rad] the law expects at the next period (theta + u3 h)."""
        self._expected_heading = theta

    def yaw_acceleration(self, u3: float) -> float:
        """u3' by the backward difference of the law's yaw rate over one period [rad/s^2]."""
        last, self._last_rate = self._last_rate, u3
        return 0.0 if last is None else (u3 - last) / self.period


Dynamics = Callable[[float, Sequence[float], Sequence[float]], list[float]]


def held_input_state(
    dynamics: Dynamics, t: float, x: Sequence[float], u: Sequence[float], span: float
) -> list[float]:
    """The state ``span`` [s] after t under the input u held: one classical Runge-Kutta step.

    ``dynamics`` is the model's f(t, x, u); the step's error is of fifth order in ``span``.
    """
    half = 0.5 * span
    k1 = dynamics(t, x, u)
    k2 = dynamics(t + half, [a + half * b for a, b in zip(x, k1, strict=True)], u)
    k3 = dynamics(t + half, [a + half * b for a, b in zip(x, k2, strict=True)], u)
    k4 = dynamics(t + span, [a + span * b for a, b in zip(x, k3, strict=True)], u)
    return [
        a + span / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
    ]


def predicted_pose(
    geometry: Geometry, pose: tuple[float, float, float], shifts: Sequence[float]
) -> tuple[float, float, float]:
    """The pose after the wheel-angle increments ``shifts`` [rad] (odometry's midpoint rule)."""
    dx, dy, dtheta = forward(geometry, *shifts)
    x, y, theta = pose
    heading = theta + 0.5 * dtheta
    c, s = math.cos(heading), math.sin(heading)
    return x + dx * c - dy * s, y + dx * s + dy * c, theta + dtheta
