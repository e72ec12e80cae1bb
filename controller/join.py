"""A planned way onto the reference from where the robot is (a start off the path, a resume).

The law's reference carries an offset d(t) that starts at the robot's error, d(0) = p - p_d,
d'(0) = v - p_d', and decays to zero at t = T along the quintic with zero acceleration at both
ends:

    d(t) = d(0) H0(t / T) + T d'(0) H1(t / T)
    H0(s) = 1 - 10 s^3 + 15 s^4 - 6 s^5,    H1(s) = s - 6 s^3 + 8 s^4 - 3 s^5

(and the heading's offset likewise, wrapped). The law then starts with no error and tracks the
joined reference with its designed dynamics; T is the shortest that keeps the join's own
acceleration and speed within a share of what the robot gives (controller/limits.py) beside
the reference's own (SPEED_SHARE of the top speeds). From T on the reference is the
scenario's, on the scenario's clock: the schedule of sigma is not moved.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.controller.limits import RobotLimits
from mecanum_hil.controller.trajectories import Desired, Sample
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import wrap_angle

PEAK_VELOCITY = 1.875
"""max |H0'| on [0, 1]."""
PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
"""max |H0''| on [0, 1]."""
PEAK_ACCELERATION_FROM_RATE = 3.9434
"""max |H1''| on [0, 1] (at s = 0.243)."""
HORIZON = 20.0
"""How far ahead the reference's own speed and acceleration are looked at [s]."""
LOOK_STEP = 0.05
"""[s]"""
MIN_DURATION = 0.5
"""The shortest join [s]."""
SPEED_SHARE = 0.85
"""The share of the wheels' top speed the reference and the join may take together."""
_FLOOR = 0.25
"""The share of the join's budget it keeps when the reference takes the rest."""


def _h(s: float) -> tuple[float, float, float, float, float, float]:
    """H0, H0', H0'', H1, H1', H1'' at s (derivatives in s)."""
    s2 = s * s
    s3 = s2 * s
    return (
        1.0 - 10.0 * s3 + 15.0 * s3 * s - 6.0 * s3 * s2,
        -30.0 * s2 + 60.0 * s3 - 30.0 * s3 * s,
        -60.0 * s + 180.0 * s2 - 120.0 * s3,
        s - 6.0 * s3 + 8.0 * s3 * s - 3.0 * s3 * s2,
        1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s3 * s,
        -36.0 * s + 96.0 * s2 - 60.0 * s3,
    )


@dataclass(frozen=True)
class Join:
    """The offset the reference carries from ``start`` for ``duration`` [s] (reference time)."""

    start: float
    duration: float
    position: tuple[float, float]
    """d(0) [m]"""
    velocity: tuple[float, float]
    """d'(0) [m/s]"""
    heading: float
    """The heading's offset at the start [rad]."""
    heading_rate: float
    """[rad/s]"""

    @property
    def end(self) -> float:
        return self.start + self.duration

    def apply(self, sample: Sample) -> Sample:
        """``sample`` with the offset at its time added; the scenario's own after the end."""
        t = sample.t - self.start
        if t >= self.duration or t < 0.0:
            return sample
        big_t = self.duration
        h0, h0d, h0dd, h1, h1d, h1dd = _h(t / big_t)
        parts = []
        for d, dv, (p, pv, pa) in zip(
            self.position, self.velocity, (sample.x, sample.y), strict=True
        ):
            parts.append((
                p + d * h0 + big_t * dv * h1,
                pv + d * h0d / big_t + dv * h1d,
                pa + d * h0dd / big_t**2 + dv * h1dd / big_t,
            ))  # fmt: skip
        theta, rate = sample.theta
        dh, dr = self.heading, self.heading_rate
        joined = (theta + dh * h0 + big_t * dr * h1, rate + dh * h0d / big_t + dr * h1d)
        return Sample(sample.t, parts[0], parts[1], joined)


def _duration(distance: float, rate: float, acceleration: float, speed: float) -> float:
    """The shortest T whose offset of ``distance`` and initial ``rate`` stays within
    ``acceleration`` and ``speed``."""
    a = PEAK_ACCELERATION_FROM_RATE * rate
    by_acceleration = (a + math.sqrt(a * a + 4.0 * acceleration * PEAK_ACCELERATION * distance)) / (
        2.0 * acceleration
    )
    return max(by_acceleration, PEAK_VELOCITY * distance / speed)


def plan(
    reference: Desired,
    tau: float,
    pose: tuple[float, float, float],
    velocity: tuple[float, float, float],
    limits: RobotLimits,
    gains: config.Gains,
    share: float,
) -> Join | None:
    """The join from ``pose`` (x [m], y [m], theta [rad]) and ``velocity`` (x', y' [m/s] in the
    world, theta' [rad/s]) at reference time ``tau`` [s]; None where the law's own start from
    there asks no more than the join's budget (the paper's law as it is)."""
    sample = reference(tau)
    d = (pose[0] - sample.x[0], pose[1] - sample.y[0])
    dv = (velocity[0] - sample.x[1], velocity[1] - sample.y[1])
    dh = wrap_angle(pose[2] - sample.theta[0])
    dr = velocity[2] - sample.theta[1]
    distance, rate = math.hypot(*d), math.hypot(*dv)
    speed, acceleration, yaw_rate = _peaks(reference, tau)
    # The accelerations are shared with the law's feedback and the noise; the top speeds are
    # the wheels' alone, which the limiter holds to in any case.
    budget_a, budget_alpha = share * limits.acceleration(), share * limits.yaw_acceleration()
    top_v, top_w = SPEED_SHARE * limits.speed(), SPEED_SHARE * limits.yaw_rate()
    room_a = max(budget_a - acceleration, _FLOOR * budget_a)
    room_v = max(top_v - speed, _FLOOR * share * top_v)
    room_w = max(top_w - yaw_rate, _FLOOR * share * top_w)
    kp, kd = max(gains.position_p), max(gains.position_d)
    # The law's first demand from here: the error's acceleration and speed, the yaw rate
    if (
        kp * distance + kd * rate <= room_a
        and math.sqrt(kp) * distance <= room_v
        and gains.orientation * abs(dh) + abs(dr) <= room_w
    ):
        return None
    duration = max(
        MIN_DURATION,
        _duration(distance, rate, room_a, room_v),
        _duration(abs(dh), abs(dr), budget_alpha, room_w),
    )
    return Join(tau, duration, d, dv, dh, dr)


def _peaks(reference: Desired, tau: float) -> tuple[float, float, float]:
    """The reference's largest speed [m/s], acceleration [m/s^2] and yaw rate [rad/s] over
    the HORIZON from ``tau``."""
    speed = acceleration = yaw_rate = 0.0
    for k in range(int(HORIZON / LOOK_STEP) + 1):
        s = reference(tau + k * LOOK_STEP)
        speed = max(speed, math.hypot(s.x[1], s.y[1]))
        acceleration = max(acceleration, math.hypot(s.x[2], s.y[2]))
        yaw_rate = max(yaw_rate, abs(s.theta[1]))
    return speed, acceleration, yaw_rate
