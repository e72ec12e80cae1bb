"""Each wheel's torque against the configured robot's: wheels that fight each other.

The drives report the current their velocity loops make (Get_Iq); times the torque constant,
the gear and the wheel's direction it is the torque on the wheel [Nm]. The configured robot
(``plant``'s mass and yaw inertia, ``robot``'s radius and geometry, ``drive``'s friction: as
controller/limits.py reads them) needs, for the motion the odometry reports, on wheel i

    tau_i = J_w Omega_i' + r/4 (Fx -+ Fy -+ Mz / k) + C_i sgn(Omega_i) + b Omega_i,
    Fx = m (v1' - w v2),  Fy = m (v2' + w v1),  Mz = I w'

the wheel's spin inertia, its share of the body's force as four equal loops on a rigid body
share it (controller/limits.py), its friction. Both sides are taken as impulses over WINDOW
(the speeds' changes, never differentiated noise), and their difference divided by WINDOW is
each wheel's mean torque residual R_i [Nm].

A rigid robot's four wheels can push it only along three directions: the fourth, the kernel
of the kinematics n = (1, 1, -1, -1) / 2 (FL, FR, RR, RL), is the wheels working against
each other, which the floor takes. The sharing puts nothing there; a friction the model does
not hold can put up to half the sum of its magnitudes there, its signs the worst. The rollers'
losses are not in the model and are of the modelled friction's size (the shipped circle's
residual at constant speed, 0.28 N m a wheel beside 0.18 modelled), so the limit takes the
unknown friction as UNKNOWN_FRICTION times the modelled, Coulomb and viscous at the window's
mean speeds: sum_i (C_i + b |Omega_i|), 0.72 N m at low speed on the shipped robot, 1.2 N m at
50 rad/s. A motor turning against ``robot.directions`` drives its wheel the other way from what
its encoder and the other three say: the four fight, and n . R reaches the grip (1.4-2.7 N m on
the shipped robot). Without a fault the shipped circle and line with their noise stay within
0.2 N m on both plants (tests/test_torque_quiet.py), a circle at 2 m/s, its wheels clipped at
50 rad/s, within 0.42 N m.

The fighting wheel is the one the rest of the residual points to: a reversed wheel j pushes
the body with twice its force against the other three, which shows in R less its kernel part
as e_j less its kernel part, largest at j. Where the largest is not ``NAMED`` times the next,
no wheel is named.

A wrong ``robot.wheel_radius`` or ``robot.gear_ratio`` changes only the inertial part by
(r_true / r)^2, all wheels alike: on the shipped circle that is a few hundredths of a newton
metre beside the rollers' losses the configured model does not hold (about 0.28 N m), and
nothing at all at constant speed, so this check does not claim it: the commissioning step
(controller/commissioning.py) measures it from the torque of a known acceleration.

Pure: no bus, no clock.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from mecanum_hil.controller.limits import SIGNS, RobotLimits
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, forward

log = logging.getLogger(__name__)

Quad = tuple[float, float, float, float]
"""One figure per wheel (FL, FR, RR, RL)."""
WINDOW = 0.2
"""The time the impulses are taken over [s]: the loops' transients (tens of ms) averaged out,
a fault's (the grip reached within a tenth of a second) within half a second."""
CONFIRMATIONS = 3
"""Periods in a row beyond the limit that name the fault."""
STALE = 0.05
"""A torque older than this (or than 2.5 periods: a polled one answers the period before) is not
used [s]: the window starts over."""
SMOOTHING = 0.5
"""The wheel speed over which the modelled Coulomb friction reaches its full value [rad/s]:
sgn(Omega) taken as tanh(Omega / SMOOTHING)."""
UNKNOWN_FRICTION = 2.0
"""The friction the limit allows for, as a multiple of the modelled one's magnitude [-]."""
NAMED = 1.5
"""How much the fighting wheel's residual must exceed every other's to be named [-]."""
KERNEL = (0.5, 0.5, -0.5, -0.5)
"""The wheels' pattern of no body force (FL, FR, RR, RL), unit length."""


@dataclass(frozen=True)
class _Sample:
    speeds: Quad
    """[rad/s]"""
    twist: tuple[float, float, float]
    """(v1, v2 [m/s], w [rad/s]) as the odometry takes it (the forward kinematics)."""
    torques: Quad
    """[Nm] at the wheels."""


class TorqueCheck:
    """``check`` each running period with the wheel speeds and the drives' torques."""

    def __init__(
        self, scenario: config.Scenario, label: Callable[[int], str] | None = None
    ) -> None:
        """``label``: how the wheel of an index (FL 0 ... RL 3) is named in a reason."""
        self.label = label or (lambda i: f"wheel {WHEELS[i].key}")
        self.mode = scenario.controller.torque_check
        self.limits = RobotLimits.of(scenario)
        self.period = scenario.period
        robot = scenario.robot
        self.to_wheel = tuple(
            scenario.drive.torque_constant * robot.gear_ratio * robot.direction(w) for w in WHEELS
        )
        """Wheel torque [Nm] per motor current [A] (Kt, the gear, the wheel's direction)."""
        self.limit = UNKNOWN_FRICTION * 0.5 * sum(self.limits.coulomb)
        """The kernel torque an unknown friction can make at the worst, at the last window's
        speeds [Nm] (at rest until the first)."""
        self._window: deque[_Sample] = deque(maxlen=max(2, round(WINDOW / self.period) + 1))
        self._beyond = 0
        self.worst = 0.0
        """The largest |n . R| seen [Nm]."""
        self.checked = 0
        """Periods whose window was full."""
        self.warned = False
        """Whether a warning was given (``controller.torque_check: warn`` warns once)."""

    def torques(self, currents: Quad) -> Quad:
        """The wheels' torques [Nm] from the drives' Iq_Measured [A]."""
        f = self.to_wheel
        return (currents[0] * f[0], currents[1] * f[1], currents[2] * f[2], currents[3] * f[3])

    def reset(self) -> None:
        """Start the window over (a pause, torques gone stale)."""
        self._window.clear()
        self._beyond = 0

    def check(self, speeds: Quad, torques: Quad | None) -> str | None:
        """The period's wheel speeds [rad/s] and torques [Nm] (None: none fresh): why the
        wheels do not push as the configured robot needs, or None."""
        if self.mode == "off":
            return None
        if torques is None:
            self.reset()
            return None
        window = self._window
        twist = forward(self.limits.geometry, *speeds)
        window.append(_Sample(speeds, twist, torques))
        if len(window) < window.maxlen:  # type: ignore[operator]
            return None
        self.checked += 1
        residual = self.residual()
        self.limit = self._limit()
        kernel = sum(n * x for n, x in zip(KERNEL, residual, strict=True))
        self.worst = max(self.worst, abs(kernel))
        if abs(kernel) <= self.limit:
            self._beyond = 0
            return None
        self._beyond += 1
        if self._beyond < CONFIRMATIONS:
            return None
        return self._reason(residual, kernel)

    def _limit(self) -> float:
        """UNKNOWN_FRICTION times half the modelled friction's magnitudes at the window's mean
        speeds [Nm]."""
        limits, window = self.limits, self._window
        total = 0.0
        for i in range(4):
            mean = sum(abs(sample.speeds[i]) for sample in window) / len(window)
            total += limits.coulomb[i] + limits.viscous * mean
        return UNKNOWN_FRICTION * 0.5 * total

    def residual(self) -> list[float]:
        """Each wheel's measured torque less the configured robot's over the window [Nm]."""
        window, h, limits = self._window, self.period, self.limits
        first, last = window[0], window[-1]
        geometry = limits.geometry
        r, k = geometry.wheel_radius, geometry.k
        m, inertia, spin = limits.mass, limits.yaw_inertia, limits.wheel_inertia
        measured = [0.0] * 4
        friction = [0.0] * 4
        wv2 = wv1 = 0.0
        for index, sample in enumerate(window):
            if index == 0:
                continue
            v1, v2, w = sample.twist
            wv2 += w * v2 * h
            wv1 += w * v1 * h
            for i in range(4):
                speed = sample.speeds[i]
                measured[i] += sample.torques[i] * h
                coulomb = limits.coulomb[i] * math.tanh(speed / SMOOTHING)
                friction[i] += (coulomb + limits.viscous * speed) * h
        fx = m * (last.twist[0] - first.twist[0] - wv2)
        fy = m * (last.twist[1] - first.twist[1] + wv1)
        mz = inertia * (last.twist[2] - first.twist[2])
        span = (len(window) - 1) * h
        residual = []
        for i, (s2, s3) in enumerate(SIGNS):
            spun = spin * (last.speeds[i] - first.speeds[i])
            needed = spun + 0.25 * r * (fx + s2 * fy + s3 * mz / k) + friction[i]
            residual.append((measured[i] - needed) / span)
        return residual

    def _reason(self, residual: list[float], kernel: float) -> str:
        rest = [x - kernel * n for x, n in zip(residual, KERNEL, strict=True)]
        order = sorted(range(4), key=lambda i: -abs(rest[i]))
        head = (
            f"the wheels' torques fight each other: {kernel:+.2f} N m pushes no body motion "
            f"over {WINDOW:g} s (an unknown friction explains {self.limit:.2f} N m at most)"
        )
        if abs(rest[order[0]]) < NAMED * abs(rest[order[1]]):
            return (
                f"{head}: a motor turns against robot.directions, or a wheel is held (the "
                "torques do not tell which)"
            )
        return (
            f"{self.label(order[0])}: {head}: its motor turns against robot.directions (a "
            "reversed motor?)"
        )

    def figures(self) -> dict[str, float | int]:
        return {"kernel_torque": self.worst, "limit": self.limit, "periods": self.checked}
