"""Mecanum wheel kinematics (ros2_controllers convention), pure math.

Body frame: x forward (sagittal, v1), y left (transversal, v2), yaw counter-clockwise (v3).
``k = lx + ly`` is half the wheelbase plus half the track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


class Wheel(IntEnum):
    """The one wheel order of the project: front-left, front-right, rear-right, rear-left."""

    FL = 0
    FR = 1
    RR = 2
    RL = 3

    @property
    def key(self) -> str:
        """Lower-case name used in config files and trace columns."""
        return self.name.lower()


WHEELS: tuple[Wheel, ...] = tuple(Wheel)


@dataclass(frozen=True)
class Geometry:
    """Wheel radius r [m] and k = lx + ly [m]."""

    wheel_radius: float
    k: float


def inverse(
    geometry: Geometry, vx: float, vy: float, wz: float
) -> tuple[float, float, float, float]:
    """Body twist (vx [m/s], vy [m/s], wz [rad/s]) -> wheel speeds (FL, FR, RR, RL) [rad/s]."""
    r, k = geometry.wheel_radius, geometry.k
    kw = k * wz
    return (
        (vx - vy - kw) / r,
        (vx + vy + kw) / r,
        (vx - vy + kw) / r,
        (vx + vy - kw) / r,
    )


def forward(
    geometry: Geometry, fl: float, fr: float, rr: float, rl: float
) -> tuple[float, float, float]:
    """Wheel speeds (FL, FR, RR, RL) [rad/s] -> body twist (vx [m/s], vy [m/s], wz [rad/s]).

    The least-squares inverse of :func:`inverse`: exact when the four speeds are consistent.
    """
    r, k = geometry.wheel_radius, geometry.k
    return (
        r / 4.0 * (fl + fr + rr + rl),
        r / 4.0 * (-fl + fr - rr + rl),
        r / (4.0 * k) * (-fl + fr + rr - rl),
    )


def advance_pose(
    geometry: Geometry,
    pose: tuple[float, float, float],
    fl: float,
    fr: float,
    rr: float,
    rl: float,
) -> tuple[float, float, float]:
    """The pose (x [m], y [m], theta [rad]) after wheel angle increments (FL, FR, RR, RL) [rad].

    The forward kinematics of the increments is the body displacement; it is rotated into the
    world at the mid-step heading (eq. 4w, integrated over one step). Odometry and the plant both
    move by this one function.
    """
    dx, dy, dtheta = forward(geometry, fl, fr, rr, rl)
    x, y, theta = pose
    heading = theta + 0.5 * dtheta
    c, s = math.cos(heading), math.sin(heading)
    return x + dx * c - dy * s, y + dx * s + dy * c, theta + dtheta


def body_to_world(theta: float, vx: float, vy: float) -> tuple[float, float]:
    """Rotate a body-frame velocity into the world frame [m/s] (eq. 4w)."""
    c, s = math.cos(theta), math.sin(theta)
    return vx * c - vy * s, vx * s + vy * c


def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] to (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped
