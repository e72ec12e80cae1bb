"""The law's demand kept within the robot's limits (controller/limits.py), scaled as a whole.

Each period the law gives u = (u1, u2, u3): the extension's accelerations and the yaw rate
(eq. c_un). The position's acceleration in the body frame is (u1 - v2 u3, u2 + v1 u3) (the
first rows of A_sigma, turned by -theta); moving u1 and u2 by (v2, -v1) times a change of u3
keeps it. Every quantity a limit bounds is affine in u, at the period's v1, v2:

- each wheel's next speed, (v1 + u1 h -+ (v2 + u2 h) -+ k u3) / r;
- each command's change from the last, (u1' h -+ u2' h -+ k (u3 - u3')) / r (u' the last
  period's input), and the next one's, (u1 -+ u2) h / r;
- each wheel's torque and the force its roller asks of the floor, from the body's force
  m (u1 - v2 u3, u2 + v1 u3), its yaw moment I (u3 - u3') / h and the wheel's own inertia.

So the largest share of a change of u that keeps every one within its bound is a minimum of
ratios. In two steps:

1. The yaw rate's change is scaled first, the position's acceleration kept: the position error
   follows its designed dynamics while the third output (theta, or v2) takes the limit. This is
   where a step of u3 at a switch of sigma becomes a ramp.
2. When the position's acceleration alone asks for more than the robot gives, the whole demand
   (the position's acceleration and the yaw rate's change) is scaled by one factor from holding
   (no acceleration, the yaw rate kept): its direction is kept, no wheel is cut alone.

With no limit active u passes unchanged. Pure: no bus, no clock.
"""

from __future__ import annotations

import math

from mecanum_hil.controller.limits import SIGNS, RobotLimits

Input = tuple[float, float, float]
Row = tuple[float, float, float, float, float]
"""(g1, g2, g3, c, bound): a bounded quantity g . u + c with |g . u + c| <= bound."""
_SQRT2 = math.sqrt(2.0)


class DemandLimiter:
    """Scales the law's demand into the robot's limits; ``limits`` None: passes it through."""

    def __init__(self, limits: RobotLimits | None) -> None:
        self.limits = limits
        self.yaw_rate = 0.0
        """The yaw rate [rad/s] last given out."""
        self.accelerations = (0.0, 0.0)
        """(u1, u2) last given out [m/s^2]."""
        self.scale = 1.0
        """The last period's factor on the position's demand (1: not limited)."""
        self.shaped = 0
        """Periods whose yaw rate's change was scaled (step 1)."""
        self.limited = 0
        """Periods whose whole demand was scaled (step 2)."""
        self.min_scale = 1.0
        """The smallest factor step 2 took."""

    def reset(self, yaw_rate: float = 0.0) -> None:
        """Start again from ``yaw_rate`` [rad/s], no acceleration (the wheels held, or at the
        measured motion)."""
        self.yaw_rate = yaw_rate
        self.accelerations = (0.0, 0.0)

    def step(self, v1: float, v2: float, u: Input) -> Input:
        """The input to apply this period at the extension's (v1, v2) [m/s], from the law's
        ``u`` = (u1 [m/s^2], u2 [m/s^2], u3 [rad/s])."""
        self.scale = 1.0
        applied = u if self.limits is None else self._limited(v1, v2, u)
        self.yaw_rate = applied[2]
        self.accelerations = (applied[0], applied[1])
        return applied

    def _limited(self, v1: float, v2: float, u: Input) -> Input:
        rows = self.rows(v1, v2)
        if within(rows, u):
            return u
        u1, u2, u3 = u
        last = self.yaw_rate
        change = u3 - last
        turn = (v2 * change, -v1 * change, change)
        held = (u1 - turn[0], u2 - turn[1], last)  # the position's acceleration, u3 kept
        if within(rows, held):
            self.shaped += 1
            return _along(held, turn, max(0.0, largest_share(rows, held, turn)))
        hold = (v2 * last, -v1 * last, last)  # no acceleration of the position, u3 kept
        towards = (u1 - hold[0], u2 - hold[1], change)
        share = max(0.0, largest_share(rows, hold, towards))
        self.limited += 1
        self.scale = share
        self.min_scale = min(self.min_scale, share)
        return _along(hold, towards, share)

    def rows(self, v1: float, v2: float) -> list[Row]:
        """The bounded quantities of this period at the extension's (v1, v2) [m/s]."""
        limits = self.limits
        assert limits is not None
        r, k = limits.geometry.wheel_radius, limits.geometry.k
        h = limits.period
        last = self.yaw_rate
        p1, p2 = self.accelerations
        m, inertia, spin = limits.mass, limits.yaw_inertia, limits.wheel_inertia
        body = r * m / 4.0  # a wheel's torque per m/s^2 of the body's
        yaw = r * inertia / (4.0 * k * h)  # a wheel's torque per rad/s of u3's change
        rows: list[Row] = []
        for i, (s2, s3) in enumerate(SIGNS):
            # the wheel's speed and its torque's coefficients: body share, then the wheel's own
            speed = (v1 + s2 * v2 + s3 * k * last) / r
            g1, g2 = body, s2 * body
            g3 = body * (s2 * v1 - v2) + s3 * yaw
            c = -s3 * yaw * last
            # Coulomb friction opposes whichever way the wheel goes: taken from the bound
            friction = limits.viscous * speed
            bound = max(0.0, limits.torque[i] - limits.coulomb[i])
            j1, j2, j3 = spin / r, s2 * spin / r, s3 * spin * k / (r * h)
            torque_row = (g1 + j1, g2 + j2, g3 + j3, c - j3 * last + friction, bound)
            grip = _SQRT2 / r
            rows.append((g1 * grip, g2 * grip, g3 * grip, c * grip, limits.grip[i]))
            rows.append(torque_row)
            ramp = limits.ramp[i] * h
            if not math.isinf(ramp):
                moved = (p1 * h + s2 * p2 * h - s3 * k * last) / r
                rows.append((0.0, 0.0, s3 * k / r, moved, ramp))
                rows.append((h / r, s2 * h / r, 0.0, 0.0, ramp))
            rows.append((h / r, s2 * h / r, s3 * k / r, (v1 + s2 * v2) / r, limits.max_speed))
        return rows


def _along(start: Input, direction: Input, share: float) -> Input:
    return (
        start[0] + share * direction[0],
        start[1] + share * direction[1],
        start[2] + share * direction[2],
    )


def within(rows: list[Row], u: Input) -> bool:
    """Whether every row is within its bound at ``u`` (to rounding)."""
    for g1, g2, g3, c, bound in rows:
        if abs(g1 * u[0] + g2 * u[1] + g3 * u[2] + c) > bound * (1.0 + 1e-12) + 1e-12:
            return False
    return True


def largest_share(rows: list[Row], start: Input, direction: Input) -> float:
    """The largest s in [0, 1] with every row within its bound at start + s direction; a row
    already beyond its bound at ``start`` may not grow (s where it is no worse); -1 when one
    already beyond grows at once."""
    share = 1.0
    for g1, g2, g3, c, bound in rows:
        a = g1 * start[0] + g2 * start[1] + g3 * start[2] + c
        b = g1 * direction[0] + g2 * direction[1] + g3 * direction[2]
        if b == 0.0:
            continue
        if abs(a) > bound:  # already beyond: no worse than at the start
            if a * b > 0.0:
                return -1.0
            share = min(share, -2.0 * a / b)
            continue
        edge = (bound - a) / b if b > 0.0 else (-bound - a) / b
        share = min(share, edge)
    return max(share, 0.0) if share >= 0.0 else share
