"""References given while the run goes (from ROS 2: docs/ros2.md): a timed path and a
teleop twist. The node takes one at a period boundary (``ControllerNode.replace_reference``)
and joins it from where the robot is (controller/join.py).

- :class:`TimedPath`: a C2 cubic spline through poses at their times, clamped (at rest) at both
  ends, the yaw splined likewise (unwrapped); from the boundary it starts at on, holding the
  first pose before and the last after.
- :class:`Twist`: the reference moved from where it is by a constant twist, in the world
  (``odom``) or in the reference's own body frame (its heading theta_d: ``base_link``), until
  ``timeout`` [s] passes without a renewal; then it holds.

Pure: no bus, no clock. The spline is built where the request is taken (off the loop); the
loop evaluates its pieces by Horner's rule, microseconds a sample.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mecanum_hil.controller.trajectories import Desired, Sample
from mecanum_hil.mecanum.errors import ConfigError

MAX_POSES = 10_000
"""The most poses a path may have."""
MIN_SPACING = 1e-3
"""The shortest time between two poses of a path [s]."""
FRAMES = ("world", "body")


def path_refusal(times: Sequence[float], points: Sequence[Sequence[float]]) -> str | None:
    """Why a path of poses (x [m], y [m], yaw [rad]) at ``times`` [s] cannot be followed, in
    one line, or None."""
    count = len(times)
    if count < 2:
        return f"a path needs at least 2 poses, this one has {count}"
    if count > MAX_POSES:
        return f"a path has at most {MAX_POSES} poses, this one has {count}"
    if not all(math.isfinite(v) for v in times) or not all(
        math.isfinite(v) for point in points for v in point
    ):
        return "a path's stamps and poses must be finite"
    for i in range(1, count):
        if times[i] - times[i - 1] < MIN_SPACING:
            return (
                f"the stamps must increase (by {MIN_SPACING * 1e3:g} ms at least): pose {i} is "
                f"{times[i] - times[i - 1]:+.6f} s after pose {i - 1}"
            )
    return None


class _Pieces:
    """A cubic spline's pieces, evaluated in plain floats (value, first, second derivative)."""

    def __init__(self, spline: CubicSpline) -> None:
        self.knots = [float(k) for k in spline.x]
        c = np.asarray(spline.c)
        self.coefficients = [
            [tuple(float(c[k, i, j]) for k in range(4)) for j in range(c.shape[2])]
            for i in range(c.shape[1])
        ]

    def at(self, s: float) -> list[tuple[float, float, float]]:
        """Per dimension (value, d/ds, d2/ds2) at ``s`` inside the knots."""
        knots = self.knots
        i = min(max(bisect.bisect_right(knots, s) - 1, 0), len(knots) - 2)
        ds = s - knots[i]
        out = []
        for c0, c1, c2, c3 in self.coefficients[i]:
            out.append((
                ((c0 * ds + c1) * ds + c2) * ds + c3,
                (3.0 * c0 * ds + 2.0 * c1) * ds + c2,
                6.0 * c0 * ds + 2.0 * c1,
            ))  # fmt: skip
        return out


class TimedPath:
    """A path's poses at their times, from reference time ``start`` [s] on."""

    def __init__(
        self, times: Sequence[float], points: Sequence[Sequence[float]], start: float = 0.0
    ) -> None:
        """``times`` [s], relative (the first is the start); ``points``: (x [m], y [m],
        yaw [rad]) each. Refused (ConfigError, one line) by :func:`path_refusal`'s rules."""
        reason = path_refusal(times, points)
        if reason is not None:
            raise ConfigError(reason)
        knots = np.asarray(times, dtype=float) - float(times[0])
        poses = np.asarray(points, dtype=float)
        poses[:, 2] = np.unwrap(poses[:, 2])
        self.times = knots
        self.poses = poses
        self.start = start
        self.duration = float(knots[-1])
        self._pieces = _Pieces(CubicSpline(knots, poses, bc_type="clamped"))
        self._first = tuple(float(v) for v in poses[0])
        self._last = tuple(float(v) for v in poses[-1])

    @property
    def end(self) -> float:
        """The reference time the path ends at [s]."""
        return self.start + self.duration

    def at(self, start: float) -> TimedPath:
        """The same path from reference time ``start`` [s] on."""
        path = TimedPath.__new__(TimedPath)
        path.__dict__.update(self.__dict__)
        path.start = start
        return path

    def __call__(self, t: float) -> Sample:
        s = t - self.start
        if s <= 0.0 or s >= self.duration:
            x, y, yaw = self._first if s <= 0.0 else self._last
            return Sample(t, (x, 0.0, 0.0), (y, 0.0, 0.0), (yaw, 0.0))
        px, py, pyaw = self._pieces.at(s)
        return Sample(t, px, py, (pyaw[0], pyaw[1]))

    def describe(self) -> str:
        return f"a path of {len(self.times)} poses over {self.duration:.2f} s"


class PathRequest:
    """A path to start at the boundary the node takes it at ("starting now")."""

    def __init__(self, path: TimedPath) -> None:
        self.path = path

    def start(self, tau: float, current: Desired, here: Sample) -> Desired | None:
        return self.path.at(tau)


class Twist:
    """The reference moved by a twist (vx, vy [m/s], wz [rad/s]) from ``origin`` (x, y,
    theta) at reference time ``start`` [s], until ``hold`` [s]; held from there."""

    def __init__(
        self,
        origin: tuple[float, float, float],
        twist: tuple[float, float, float],
        frame: str,
        start: float,
        hold: float,
    ) -> None:
        if frame not in FRAMES:
            raise ConfigError(f"a twist's frame is one of {', '.join(FRAMES)}, not {frame!r}")
        self.origin, self.twist, self.frame = origin, twist, frame
        self.start, self.hold = start, hold

    def describe(self) -> str:
        u, v, w = self.twist
        return f"a twist ({u:g} m/s, {v:g} m/s, {w:g} rad/s) in the {self.frame} frame"

    def __call__(self, t: float) -> Sample:
        s = min(t, self.hold) - self.start
        moving = self.start < t < self.hold
        (x, y), (vx, vy), (ax, ay), theta = self._moved(max(s, 0.0))
        if not moving:
            vx = vy = ax = ay = 0.0
        return Sample(t, (x, vx, ax), (y, vy, ay), (theta, self.twist[2] if moving else 0.0))

    def _moved(
        self, s: float
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float], float]:
        """Position, velocity and acceleration in the world, and the heading, ``s`` [s] on."""
        x0, y0, theta0 = self.origin
        u, v, w = self.twist
        theta = theta0 + w * s
        if self.frame == "world":
            return (x0 + u * s, y0 + v * s), (u, v), (0.0, 0.0), theta
        c, sn = math.cos(theta), math.sin(theta)
        vx, vy = u * c - v * sn, u * sn + v * c
        if abs(w) < 1e-9:
            x, y = x0 + vx * s, y0 + vy * s
        else:
            c0, s0 = math.cos(theta0), math.sin(theta0)
            x = x0 + ((sn - s0) * u + (c - c0) * v) / w
            y = y0 + ((c0 - c) * u + (sn - s0) * v) / w
        return (x, y), (vx, vy), (-w * vy, w * vx), theta


@dataclass(frozen=True)
class TwistRequest:
    """A teleop twist: moving the reference from where it is, for ``timeout`` [s]."""

    twist: tuple[float, float, float]
    frame: str
    timeout: float

    def start(self, tau: float, current: Desired, here: Sample) -> Desired | None:
        if (
            isinstance(current, Twist)
            and current.twist == self.twist
            and current.frame == self.frame
            and tau < current.hold
        ):
            current.hold = tau + self.timeout  # the same twist renewed: no new join
            return None
        origin = (here.x[0], here.y[0], here.theta[0])
        return Twist(origin, self.twist, self.frame, tau, tau + self.timeout)
