"""Desired outputs: position p_d(t) [m] with two derivatives, orientation theta_d(t) [rad] with one.

Derivatives are analytic (the spline's are the spline's own), up to the order the law needs:
rho = 2 for position, rho = 1 for orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mecanum_hil.mecanum import config


@dataclass(slots=True)
class Sample:
    """References at one instant: p_d, p_d', p_d'' [m, m/s, m/s^2]; theta_d, theta_d'."""

    t: float
    x: tuple[float, float, float]
    y: tuple[float, float, float]
    theta: tuple[float, float]

    @property
    def speed(self) -> float:
        """|p_d'| [m/s]."""
        return math.hypot(self.x[1], self.y[1])

    def travel_direction(self) -> tuple[float, float]:
        """Heading of p_d' and its rate [rad, rad/s]; undefined (nan) at rest."""
        dx, ddx = self.x[1], self.x[2]
        dy, ddy = self.y[1], self.y[2]
        speed2 = dx * dx + dy * dy
        if speed2 == 0.0:
            return math.nan, math.nan
        return math.atan2(dy, dx), (dx * ddy - dy * ddx) / speed2


class Desired(Protocol):
    """What the law tracks: a Sample at each reference time [s] (the scenario's
    :class:`Reference`, or one given while the run goes: controller/replacement.py)."""

    def __call__(self, t: float) -> Sample: ...


class Replacement(Protocol):
    """A reference given while the run goes, taken by the node at a period boundary."""

    def start(self, tau: float, current: Desired, here: Sample) -> Desired | None:
        """The reference from reference time ``tau`` [s] on, ``current`` the one tracked until
        now and ``here`` its (joined) sample at ``tau``; None: ``current`` goes on (changed in
        place, e.g. a teleop twist renewed)."""


class PositionPath(Protocol):
    def __call__(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(x, x', x''), (y, y', y'') at time t [s]."""


class Circle:
    """p_d = c + r [sin(w t), -cos(w t)]."""

    def __init__(self, center: tuple[float, float], radius: float, omega: float) -> None:
        self.cx, self.cy = center
        self.r, self.w = radius, omega

    def __call__(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        r, w = self.r, self.w
        s, c = math.sin(w * t), math.cos(w * t)
        return (
            (self.cx + r * s, r * w * c, -r * w * w * s),
            (self.cy - r * c, r * w * s, r * w * w * c),
        )


class Line:
    """p_d = start + velocity t."""

    def __init__(self, start: tuple[float, float], velocity: tuple[float, float]) -> None:
        self.start, self.velocity = start, velocity

    def __call__(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        (x0, y0), (vx, vy) = self.start, self.velocity
        return (x0 + vx * t, vx, 0.0), (y0 + vy * t, vy, 0.0)


class Spline:
    """A C2 cubic spline through waypoints, timed by chord length at a cruise speed.

    Clamped (at rest) at both ends; before ``start_time`` it waits at the first waypoint, after
    the last it holds the final one.
    """

    def __init__(
        self, waypoints: list[tuple[float, float]], speed: float, start_time: float = 0.0
    ) -> None:
        points = np.asarray(waypoints, dtype=float)
        chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
        knots = np.concatenate([[0.0], np.cumsum(chords)]) / speed
        self.start_time = start_time
        self.end = float(knots[-1])
        from scipy.interpolate import CubicSpline  # only a spline path pays for scipy's import

        self.spline = CubicSpline(knots, points, bc_type="clamped")
        self._d1 = self.spline.derivative(1)
        self._d2 = self.spline.derivative(2)

    def __call__(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        tau = min(max(t - self.start_time, 0.0), self.end)
        p = self.spline(tau)
        if tau in (0.0, self.end):
            d1 = d2 = np.zeros(2)
        else:
            d1, d2 = self._d1(tau), self._d2(tau)
        return (float(p[0]), float(d1[0]), float(d2[0])), (float(p[1]), float(d1[1]), float(d2[1]))


class Reference:
    """The scenario's desired outputs, sampled by time."""

    def __init__(self, trajectory: config.Trajectory) -> None:
        self.position = build_path(trajectory.position)
        orientation = trajectory.orientation
        if isinstance(orientation, config.ConstantOrientation):
            self.theta0, self.rate = orientation.value, 0.0
        else:
            self.theta0, self.rate = orientation.offset, orientation.rate

    def __call__(self, t: float) -> Sample:
        x, y = self.position(t)
        return Sample(t, x, y, (self.theta0 + self.rate * t, self.rate))


def build_path(spec: config.CirclePath | config.LinePath | config.SplinePath) -> PositionPath:
    """The position path of a config section."""
    if isinstance(spec, config.CirclePath):
        return Circle(spec.center, spec.radius, spec.omega)
    if isinstance(spec, config.LinePath):
        return Line(spec.start, spec.velocity)
    return Spline(list(spec.waypoints), spec.speed, spec.start_time)


class SigmaSchedule:
    """The scripted requested sigma: an initial value and [time, sigma] switches."""

    def __init__(self, spec: config.SigmaSchedule) -> None:
        self.initial = spec.initial
        self.switches = list(spec.switches)

    def __call__(self, t: float) -> int:
        value = self.initial
        for time, sigma in self.switches:
            if t >= time:
                value = sigma
            else:
                break
        return value
