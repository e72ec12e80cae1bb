"""A velocity-controlled drive as the controller sees it: dead time, setpoint ramp, first-order lag.

Wheel units: [rad/s], [rad], [rad/s^2]. A command c sent at time s reaches the drive at s + L
(dead time L); the drive's setpoint moves toward it at most at the ramp rate R (VEL_RAMP); the
wheel speed w follows the setpoint with time constant tau: w' = (setpoint - w) / tau. Between
commands every piece is solved in closed form, so the model does not depend on a step size.
The same model serves the controller's compensation and ``identify``'s fit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class DriveParams:
    """Lag time constant tau [s] (0: none), dead time [s], ramp rate [rad/s^2] (inf: none)."""

    lag: float
    dead_time: float
    ramp: float = math.inf


def _lag_piece(w: float, start: float, slope: float, tau: float, s: float) -> tuple[float, float]:
    """Lag response to the setpoint start + slope * t over [0, s]: (w(s), integral of w)."""
    if tau <= 0.0:
        return start + slope * s, start * s + 0.5 * slope * s * s
    decay = math.exp(-s / tau)
    offset = w - start + slope * tau
    end = start + slope * s - slope * tau + offset * decay
    area = start * s + 0.5 * slope * s * s - slope * tau * s + offset * tau * (1.0 - decay)
    return end, area


def respond(
    w: float, setpoint: float, target: float, params: DriveParams, s: float
) -> tuple[float, float, float]:
    """Hold ``target`` for s [s]: (speed, setpoint, angle increment) at its end (closed form)."""
    ramp_time = abs(target - setpoint) / params.ramp if params.ramp < math.inf else 0.0
    area = 0.0
    if ramp_time > 0.0:
        piece = min(ramp_time, s)
        slope = math.copysign(params.ramp, target - setpoint)
        w, area = _lag_piece(w, setpoint, slope, params.lag, piece)
        setpoint = target if piece == ramp_time else setpoint + slope * piece
        s -= piece
    if s > 0.0:
        setpoint = target
        w, held = _lag_piece(w, target, 0.0, params.lag, s)
        area += held
    return w, setpoint, area


class DriveModel:
    """One drive simulated from the commands sent to it; state at time ``t`` [s]."""

    def __init__(self, params: DriveParams, w: float = 0.0) -> None:
        self.params = params
        self.t = 0.0
        self.speed = w
        self.setpoint = w
        self.angle = 0.0
        self.target = w
        self._pending: deque[tuple[float, float]] = deque()
        """(time the command reaches the drive [s], command [rad/s]), in order."""

    def reset(self, t: float, w: float) -> None:
        """Start over at time t from speed w, at rest in the setpoint (no command in flight)."""
        self.t, self.speed, self.setpoint, self.target = t, w, w, w
        self._pending.clear()

    def send(self, t: float, command: float) -> None:
        """A command sent at time t [s] (after the model is advanced to t)."""
        self._pending.append((t + self.params.dead_time, command))

    def advance_to(self, t: float) -> None:
        """Integrate to time t [s] with the commands that reach the drive meanwhile."""
        pending, params = self._pending, self.params
        while self.t < t:
            if pending and pending[0][0] <= self.t:
                self.target = pending.popleft()[1]
                continue
            end = min(t, pending[0][0]) if pending else t
            self.speed, self.setpoint, area = respond(
                self.speed, self.setpoint, self.target, params, end - self.t
            )
            self.angle += area
            self.t = end
        while pending and pending[0][0] <= self.t:
            self.target = pending.popleft()[1]

    def copy(self) -> DriveModel:
        twin = DriveModel(self.params)
        twin.t, twin.speed, twin.setpoint = self.t, self.speed, self.setpoint
        twin.angle, twin.target = self.angle, self.target
        twin._pending = deque(self._pending)
        return twin


class RampFollower(NamedTuple):
    """The held command that makes a lagging wheel cover a ramp, period after period.

    A wheel of lag tau given one command c per period h cannot be on the ramp r0 + a s both at
    every period's end and over the period (it is curved below c). What moves the robot is the
    angle it covers, so the command is chosen for that: in steady state the wheel runs ``delay``
    behind the ramp, and a wheel that starts at s0 ends the period exactly there,

        c = (r0 + a (h - delay) - s0 (1 - gain)) / gain,   gain = 1 - exp(-h / tau),

    with delay = h / gain - tau - h / 2, the one at which the angle covered is the ramp's,
    r0 h + a h^2 / 2. No lag: gain 1, delay h / 2 (the ramp's midpoint speed, held).
    """

    gain: float
    """The share of a command step a wheel reaches within one period."""
    lead: float
    """h - delay [s]: how far along the ramp the period's end speed is taken."""

    def command(self, start: float, slope: float, speed: float) -> float:
        """The command [rad/s] for the ramp ``start`` + ``slope`` s [rad/s, rad/s^2] from the
        wheel's ``speed`` [rad/s] when the command takes effect."""
        return (start + slope * self.lead - speed * (1.0 - self.gain)) / self.gain


def ramp_follower(lag: float, period: float) -> RampFollower:
    """The :class:`RampFollower` of a drive of time constant ``lag`` [s] at ``period`` [s]."""
    if lag <= 0.0:
        return RampFollower(1.0, 0.5 * period)
    gain = -math.expm1(-period / lag)
    delay = period / gain - lag - 0.5 * period
    return RampFollower(gain, period - delay)
