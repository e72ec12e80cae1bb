"""The body IMU as the encoders' witness: the wheels' motion checked against the body's.

Encoders measure wheels, never the body: a slip all four wheels share, a wrong wheel radius or
gear ratio, a motor turning the other way from ``robot.directions`` move the robot otherwise
than the wheels' twist says, and only a sensor on the body sees it. Each period:

- **the yaw rate**: the wheels' (their forward kinematics) against the gyroscope's, less the
  offset estimated at rest during start-up; their difference's integral over ``WINDOW`` is a
  heading the two disagree by, beyond ``controller.imu_heading_limit`` a fault;
- **the velocity**: the specific force, turned into the body frame, integrated into the body's
  velocity (v' = a + w (v2, -v1)) and drawn toward the wheels' with a time constant TAU (the
  accelerometer's offset then costs offset x TAU); beyond ``controller.imu_slip_limit`` of
  difference the wheels and the body do not move alike: a shared slip.

- **the heading over LONG_WINDOW**: a disagreement too slow for the half second (a radius or
  track a few per cent off turns the wheels' heading that share of the body's, a few mrad a
  second on a slow turn) adds up over LONG_WINDOW: beyond ``controller.imu_heading_limit`` (the
  transients' allowance, as over the half second) plus what the gyroscope's offset left after
  the estimate at rest can make over the window (BIAS_SIGMAS times the estimate's standard
  deviation, its noise density over the root of the time at rest, times LONG_WINDOW), the
  heading drifts: its likely cause the ratio of the two turns.

While the heading they disagree by is beyond half its limit the odometry takes its heading from
the gyroscope (``turn``): its drift is then the offset's left times that time.

Where it fires, the likely cause is named from what the window shows: one wheel's reversal
that would explain the gyroscope, or a constant ratio between the wheels' turn and the body's
(a wrong ``robot.wheel_radius`` or ``robot.gear_ratio``), or else a slip of the wheels together.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.imu import ImuSample
from mecanum_hil.mecanum.kinematics import WHEELS, Geometry, forward

Speeds = tuple[float, float, float, float]
"""Wheel speeds (FL, FR, RR, RL) [rad/s]."""
WINDOW = 0.5
"""The time the heading disagreement counts over [s]."""
LONG_WINDOW = 5.0
"""The time the slow heading disagreement counts over [s]."""
BIAS_SIGMAS = 3.0
"""Standard deviations of the offset's estimate at rest that the slow check allows [-]."""
TAU = 1.0
"""How fast the IMU's velocity is drawn toward the wheels' [s]."""
STALE = 0.1
"""An IMU sample older than this is not used [s]."""
FUSE = 0.01
"""The heading disagreement [rad] of which half makes the odometry take the gyroscope's
heading, where ``controller.imu_heading_limit`` is null."""
RATIO = (0.8, 1.25)
"""A ratio of the wheels' turn to the body's outside it is named a wrong radius or gear; inside
it the wheels slip."""
CHANGED = 1.1
"""A fast window's ratio of the wheels' turn to the body's beyond this factor of the seconds
before's is a change: slip, not a wrong radius or gear (whose ratio stays what it was) [-]."""
TURN_TO_TELL = 0.2
"""The least the body must have turned over the slow window before a fast disagreement [rad]
for its ratio to tell slip (a ratio that changed by CHANGED) from a wrong radius or gear (the
same ratio all along)."""
RADIUS_HINT = 0.05
"""A ratio of the wheels' turn to the body's this far from 1 or farther may be a wrong radius
or gear (commissioning's own bound, controller/commissioning.py's RATIO_LIMIT) [-]."""
SPEED_FOR_RATIO = 0.1
"""The wheels' speed [m/s] above which the body's speed over theirs names a wrong radius."""
TRACK = 10.0
"""The time constant the offsets are tracked with while running [s]: slow beside a fault's
half second, quick beside the bias instability's drift."""
_DAMPING = 1.0 / TAU**2 - 4.0 / (TAU * TRACK)
assert _DAMPING > 0.0, "TAU and TRACK must leave the velocity loop overdamped"
VELOCITY_POLES = (
    (-1.0 / TAU + math.sqrt(_DAMPING)) / 2.0,
    (-1.0 / TAU - math.sqrt(_DAMPING)) / 2.0,
)
"""[1/s] The roots of s^2 + s/TAU + 1/(TAU TRACK): the velocity's difference and the tracked
accelerometer offset together, a second-order loop."""
assert min(abs(p + 1.0 / TRACK) for p in VELOCITY_POLES) > 1e-3, "a pole at the tracking's"
LAG = 0.03
"""How far apart in time the encoders' speeds and the gyroscope's mean may see the same motion
[s]: the drives' velocity estimate and the sensor's output interval, with a margin."""


@dataclass
class ImuView:
    """What the controller last heard from the IMU, and the specific force it integrated.

    Each sample is integrated once, over the sensor's output intervals since the one before (its
    counter's step): the controller's periods and the sensor's are not in phase on a real bus,
    and a period that found two samples or none (a quarter of them each in real time) had
    counted the last one's force for one period, a velocity error of the force's jumps times a
    period each time."""

    period: float = 0.01
    """The sensor's output interval [s] (1 / robot.imu.rate_hz)."""
    sample: ImuSample | None = None
    at: float | None = None
    """Host time of the last sample [s]."""
    received: int = 0
    lost: int = 0
    """Samples the counter says were lost."""
    faulty: int = 0
    """Samples with a status other than 0."""
    impulse: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """(accel_x, accel_y integrated [m/s], the time they cover [s]) since the last ``take``."""

    def receive(self, sample: ImuSample, t: float) -> None:
        steps = 1
        if self.sample is not None:
            steps = (sample.counter - self.sample.counter) % 256
            self.lost += (steps - 1) % 256
        if sample.status != 0:
            self.faulty += 1
            return
        span = steps * self.period
        impulse = self.impulse
        impulse[0] += sample.accel_x * span
        impulse[1] += sample.accel_y * span
        impulse[2] += span
        self.sample, self.at = sample, t
        self.received += 1

    def take(self) -> tuple[float, float, float]:
        """The impulse since the last call: (x, y [m/s], the time [s]); then none."""
        x, y, span = self.impulse
        self.impulse = [0.0, 0.0, 0.0]
        return x, y, span


@dataclass
class _Rest:
    """Sums of the samples taken at rest (the offsets' estimate)."""

    count: int = 0
    gyro: float = 0.0
    accel: list[float] = field(default_factory=lambda: [0.0, 0.0])
    first: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(t [s], v1, v2 [m/s]) of the first sample at rest."""
    last: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Witness:
    """The checks of the wheels against the IMU; ``check`` each running period."""

    def __init__(self, scenario: config.Scenario, geometry: Geometry) -> None:
        imu = scenario.robot.imu
        assert imu is not None
        self.imu = imu
        self.geometry = geometry
        self.period = scenario.period
        settings = scenario.controller
        self.heading_limit = settings.imu_heading_limit
        self.slip_limit = settings.imu_slip_limit
        self.view = ImuView(period=1.0 / imu.rate_hz)
        self._rest = _Rest()
        self.gyro_offset = 0.0
        self.accel_offset = (0.0, 0.0)
        self.calibrated = False
        size = max(1, round(WINDOW / self.period))
        self._window: deque[tuple[float, float, Speeds]] = deque(maxlen=size)
        """(the wheels' yaw rate, the gyroscope's [rad/s], the wheel speeds) per period."""
        self._long: deque[tuple[float, float]] = deque(
            maxlen=max(1, round(LONG_WINDOW / self.period))
        )
        """(the wheels' yaw rate, the gyroscope's [rad/s]) per period over LONG_WINDOW."""
        self._long_drift = 0.0
        """Their difference's integral over ``_long`` [rad]."""
        self.worst_slow_heading = 0.0
        """The largest slow disagreement beyond its slack [rad]."""
        self._velocity: tuple[float, float] | None = None
        self._fastest = 0.0
        """The wheels' largest speed yet [m/s]: what turns the gyroscope's offset into the
        velocity's."""
        self._gyro = 0.0
        self.yaw_rate: float | None = None
        """The gyroscope's yaw rate, its offset removed, at the last check [rad/s]; None when
        it had no fresh sample."""
        self.slipping = False
        """Whether the last period's wheels turned otherwise than the gyroscope."""
        self.gyro_periods = 0
        """Periods the odometry took its heading from the gyroscope."""
        self._started: float | None = None
        """When the first running period checked [s]."""
        self.heading = 0.0
        """The heading the gyroscope integrates from the first running period [rad]."""
        self.worst_heading = 0.0
        self.worst_velocity = 0.0

    # -- start-up ---------------------------------------------------------------------------
    def at_rest(self, t: float, speeds: tuple[float, float, float, float]) -> None:
        """The wheels (almost) rest at t [s], at ``speeds`` [rad/s]: what the sample measures
        beyond what the wheels turn the robot by is the gyroscope's offset, and its specific
        force beyond the wheels' change of velocity the accelerometer's."""
        self.view.take()  # the velocity is integrated from the first running period on
        sample = self._fresh(t)
        if sample is None:
            return
        v1, v2, w = forward(self.geometry, *speeds)
        rest = self._rest
        if rest.count == 0:
            rest.first = (t, v1, v2)
        rest.count += 1
        rest.gyro += sample.yaw_rate - w
        rest.accel[0] += sample.accel_x
        rest.accel[1] += sample.accel_y
        rest.last = (t, v1, v2)

    def start(self) -> None:
        """The run starts: the offsets are what the samples at rest averaged."""
        rest = self._rest
        if rest.count:
            self.gyro_offset = rest.gyro / rest.count
            span = rest.last[0] - rest.first[0]
            a1 = (rest.last[1] - rest.first[1]) / span if span > 0.0 else 0.0
            a2 = (rest.last[2] - rest.first[2]) / span if span > 0.0 else 0.0
            self.accel_offset = (rest.accel[0] / rest.count - a1, rest.accel[1] / rest.count - a2)
            self.calibrated = True

    # -- running -----------------------------------------------------------------------------
    def check(self, t: float, speeds: tuple[float, float, float, float]) -> str | None:
        """The wheels' speeds [rad/s] against the IMU at t [s]: why they disagree, or None."""
        sample = self._fresh(t)
        self.yaw_rate = None
        if sample is None:
            return None
        h = self.period
        v1, v2, w_wheels = forward(self.geometry, *speeds)
        gyro = sample.yaw_rate - self.gyro_offset
        self._gyro = gyro
        self.yaw_rate = gyro
        if self._started is None:
            self._started = t
        # the offsets tracked on: what the sensor keeps saying beyond the wheels, slowly
        self.gyro_offset += (gyro - w_wheels) * h / TRACK
        self.heading += gyro * h
        # an offset not yet tracked out is largest at a window's start: its share there
        drift = self._heading_drift(w_wheels, gyro, speeds, self._unknown(t - WINDOW))
        slow = self._slow(w_wheels, gyro, self._unknown(t - LONG_WINDOW))
        # the wheels slip where the heading they disagree by is beyond half its limit: the
        # odometry then takes its heading from the gyroscope
        self.slipping = abs(drift) > 0.5 * (self.heading_limit or FUSE)
        self.gyro_periods += self.slipping
        self._fastest = max(self._fastest, math.hypot(v1, v2))
        e1, e2, apart = self._body_velocity(sample, gyro, v1, v2, self._offset_response(t))
        window = self._window
        if (
            self.heading_limit is not None
            and abs(drift) > self.heading_limit
            and len(window) == window.maxlen
        ):
            return self._heading_reason()
        if self.heading_limit is not None and slow is not None:
            return slow
        if self.slip_limit is not None and apart > self.slip_limit:
            return self._slip_reason(apart, drift, (v1, v2), (e1, e2))
        return None

    def _heading_drift(self, wheels: float, gyro: float, speeds: Speeds, unknown: float) -> float:
        """The heading the wheels' yaw rate and the gyroscope's disagree by over WINDOW, beyond
        what the lag and the offsets still ``unknown`` explain [rad] (its sign kept)."""
        window, h = self._window, self.period
        window.append((wheels, gyro, speeds))
        # The encoders' speed and the gyroscope's mean lag the motion differently: a change of
        # the yaw rate within the window shows as a disagreement of up to LAG times it.
        drift = sum(a - b for a, b, _ in window) * h
        slack = LAG * abs(window[-1][1] - window[0][1]) + unknown * self.imu.gyro_offset * WINDOW
        drift = math.copysign(max(0.0, abs(drift) - slack), drift)
        self.worst_heading = max(self.worst_heading, abs(drift))
        return drift

    def _body_velocity(
        self,
        sample: ImuSample,
        gyro: float,
        v1: float,
        v2: float,
        response: tuple[float, float],
    ) -> tuple[float, float, float]:
        """The body's velocity from the specific force, drawn toward the wheels' (v1, v2) [m/s],
        the accelerometer's offset tracked on: (e1, e2 [m/s], how far apart from the wheels'
        beyond what the lag and the offsets not calibrated explain [m/s]); ``response`` [s]
        the loop's to offsets of 1 m/s^2 by now (:meth:`_offset_response`)."""
        h = self.period
        if self._velocity is None:  # from the wheels' velocity at the first running period
            self._velocity = (v1, v2)
            self.view.take()
        ax, ay = self._body_force(sample, gyro)
        dv1, dv2 = self._body_impulse(gyro)
        e1, e2 = self._velocity
        e1 += dv1 + h * (gyro * e2 + (v1 - e1) / TAU)
        e2 += dv2 + h * (-gyro * e1 + (v2 - e2) / TAU)
        self._velocity = (e1, e2)
        o1, o2 = self.accel_offset
        self.accel_offset = (o1 + (e1 - v1) / TAU * h / TRACK, o2 + (e2 - v2) / TAU * h / TRACK)
        # likewise an acceleration shows as up to LAG times it between the two velocities
        # offsets drawn on both axes, and the gyroscope's turning the velocity by its own
        accel, turned = response
        offsets = math.sqrt(2.0) * self.imu.accel_offset * accel
        offsets += self.imu.gyro_offset * self._fastest * turned
        slack = LAG * math.hypot(ax, ay) + offsets
        apart = max(0.0, math.hypot(e1 - v1, e2 - v2) - slack)
        self.worst_velocity = max(self.worst_velocity, apart)
        return e1, e2, apart

    def _slip_reason(
        self,
        apart: float,
        drift: float,
        wheels_velocity: tuple[float, float],
        body_velocity: tuple[float, float],
    ) -> str:
        """Why the body moves ``apart`` [m/s] from the wheels' velocity, with its likely cause."""
        limit = self.slip_limit
        assert limit is not None
        head = (
            f"the IMU and the wheels disagree: the body moves {1000 * apart:.0f} mm/s apart "
            f"from the wheels' twist (controller.imu_slip_limit {1000 * limit:g} "
            "mm/s)"
        )
        turned = abs(drift) > 0.25 * (self.heading_limit or FUSE)
        flip = self._reversed_wheel() if turned else None
        if flip is not None:
            return f"{head}: wheel {flip} turns against robot.directions (a reversed motor?)"
        wheels, body = math.hypot(*wheels_velocity), math.hypot(*body_velocity)
        if wheels > SPEED_FOR_RATIO and not RATIO[0] < body / wheels < RATIO[1]:
            ratio = f"{head}: the body moves {body / wheels:.2f} times as fast as the wheels say"
            # a radius or gear scales the turn as it does the speed: turns that agreed before
            # say the configuration is right and this is slip
            before = self._turns_before()
            if before is None:
                return f"{ratio} (the wheels slip, or robot.wheel_radius or gear_ratio is off?)"
            if abs(before - 1.0) < RADIUS_HINT:
                return (
                    f"{ratio}: the wheels slip together (their turn was {before:.2f} times the "
                    "body's over the seconds before, as with the right radius)"
                )
            return f"{ratio} (a wrong robot.wheel_radius or robot.gear_ratio?)"
        return f"{head}: the wheels slip together (a low-friction patch, a push)"

    def _slow(self, wheels: float, gyro: float, unknown: float) -> str | None:
        """The slow check's reason once the long window is full and beyond its bound, or None."""
        window, h = self._long, self.period
        if len(window) == window.maxlen:
            old_wheels, old_gyro = window[0]
            self._long_drift -= (old_wheels - old_gyro) * h
        window.append((wheels, gyro))
        self._long_drift += (wheels - gyro) * h
        if len(window) < window.maxlen or self.heading_limit is None:  # type: ignore[operator]
            return None
        imu = self.imu
        rest = self._rest.count * h
        left = BIAS_SIGMAS * imu.gyro_noise_density / math.sqrt(rest) if rest > 0 else 0.0
        left += unknown * imu.gyro_offset
        span = len(window) * h
        slack = LAG * abs(window[-1][1] - window[0][1]) + left * span
        beyond = abs(self._long_drift) - slack
        self.worst_slow_heading = max(self.worst_slow_heading, beyond)
        if beyond <= self.heading_limit:
            return None
        turned = sum(a for a, _ in window) * h
        body = sum(b for _, b in window) * h
        head = (
            f"the IMU and the wheels disagree slowly: the wheels turned the robot {turned:.3f} "
            f"rad in {span:g} s, the gyroscope {body:.3f} rad, {abs(self._long_drift):.3f} rad "
            f"apart (controller.imu_heading_limit {self.heading_limit:g} rad beyond the "
            f"gyroscope's offset left times the time, {slack:.3f} rad)"
        )
        if body * turned > 0.0 and RATIO[0] < turned / body < RATIO[1]:
            return (
                f"{head}: the wheels' turn is {turned / body:.3f} times the body's (robot."
                "wheel_radius, robot.gear_ratio or the track robot.half_length + half_width a "
                "little off?)"
            )
        return f"{head}: the wheels slip"

    def turn(self) -> float | None:
        """The heading's increment over a period from the gyroscope [rad] while the wheels
        slip (the odometry takes it instead of theirs), else None."""
        return self._gyro * self.period if self.slipping else None

    def _unknown(self, t: float) -> float:
        """The share of the sensor's largest offsets still unknown at t [s]: none once
        calibrated at rest; else what the tracking has not yet taken out (all of it before the
        first running period)."""
        if self.calibrated or self._started is None:
            return 0.0
        return math.exp(-max(0.0, t - self._started) / TRACK)

    def _offset_response(self, t: float) -> tuple[float, float]:
        """[s] The velocity's difference at t [s] per 1 m/s^2 of offset not calibrated at rest,
        from nothing at the first running period: (an accelerometer's, a constant: the loop's
        step response; the gyroscope's times the speed, decaying with TRACK as it is tracked
        out: the loop's response to that); (0, 0) once calibrated."""
        if self.calibrated or self._started is None:
            return 0.0, 0.0
        age = t - self._started
        return _loop_response(age, 0.0), abs(_loop_response(age, 1.0 / TRACK))

    def _body_impulse(self, gyro: float) -> tuple[float, float]:
        """The specific force the samples since the last period integrate to [m/s]
        (:meth:`_to_body` over the time they cover)."""
        x, y, span = self.view.take()
        return self._to_body(x, y, span, gyro)

    def _body_force(self, sample: ImuSample, gyro: float) -> tuple[float, float]:
        """The specific force of ``sample`` [m/s^2] (:meth:`_to_body` over a second)."""
        return self._to_body(sample.accel_x, sample.accel_y, 1.0, gyro)

    def _to_body(self, x: float, y: float, span: float, gyro: float) -> tuple[float, float]:
        """The sensor's specific force ``x``, ``y`` integrated over ``span`` [s], at the centre
        of the wheels, in the body frame, the offsets removed."""
        fx = x - self.accel_offset[0] * span
        fy = y - self.accel_offset[1] * span
        c, s = math.cos(self.imu.yaw), math.sin(self.imu.yaw)
        px, py = self.imu.position
        turning = gyro * gyro * span
        return c * fx - s * fy + turning * px, s * fx + c * fy + turning * py

    def _heading_reason(self) -> str:
        window = self._window
        h = self.period
        wheels = sum(a for a, _, _ in window) * h
        body = sum(b for _, b, _ in window) * h
        head = (
            f"the IMU and the wheels disagree: the wheels turned the robot {wheels:.3f} rad in "
            f"{WINDOW:g} s, the gyroscope {body:.3f} rad (controller.imu_heading_limit "
            f"{self.heading_limit:g} rad)"
        )
        flip = self._reversed_wheel()
        if flip is not None:
            return f"{head}: wheel {flip} turns against robot.directions (a reversed motor?)"
        if body * wheels > 0.0 and abs(wheels / body - 1.0) > RADIUS_HINT:
            return f"{head}: {self._ratio_cause(wheels / body)}"
        return f"{head}: the wheels slip"

    def _ratio_cause(self, ratio: float) -> str:
        """The likely cause of the wheels' turning ``ratio`` times the body's over the fast
        window: slip where the seconds before turned them alike and the ratio changed by
        CHANGED since; a wrong radius or gear where it stayed, or where it is beyond RATIO
        (slip does not last so); both where the body turned too little before to tell."""
        before = self._turns_before()
        changed = before is not None and not 1.0 / CHANGED < ratio / before < CHANGED
        if changed and before is not None and RATIO[0] < before < RATIO[1]:
            return (
                f"the wheels slip (their turn is {ratio:.2f} times the body's, {before:.2f} "
                "times over the seconds before: a wrong radius or gear would turn them alike "
                "from the first motion)"
            )
        if before is None and RATIO[0] < ratio < RATIO[1]:
            return (
                f"the wheels' turn is {ratio:.2f} times the body's: the wheels slip, or robot."
                "wheel_radius or robot.gear_ratio is off (the body turned too little before "
                "to tell)"
            )
        return (
            f"the wheels' turn is {ratio:.2f} times the body's (a wrong robot.wheel_radius or "
            "robot.gear_ratio?)"
        )

    def _turns_before(self) -> float | None:
        """The wheels' turn over the gyroscope's in the slow window (so far) before the fast
        one, or None where the body turned too little there to tell."""
        window, h = list(self._long), self.period
        older = window[: max(0, len(window) - len(self._window))]
        wheels, body = sum(a for a, _ in older) * h, sum(b for _, b in older) * h
        return wheels / body if abs(body) >= TURN_TO_TELL else None

    def _reversed_wheel(self) -> str | None:
        """The wheel whose reversal explains the gyroscope over the window, or None."""
        h = self.period
        body = sum(b for _, b, _ in self._window) * h
        wheels = sum(a for a, _, _ in self._window) * h
        speeds = [s for _, _, s in self._window]
        return reversed_wheel(self.geometry, h, speeds, wheels, body, 0.3)

    def _fresh(self, t: float) -> ImuSample | None:
        view = self.view
        if view.sample is None or view.at is None or t - view.at > STALE:
            return None
        return view.sample

    def figures(self) -> dict[str, Any]:
        view = self.view
        return {
            "received": view.received,
            "lost": view.lost,
            "faulty": view.faulty,
            "calibrated": self.calibrated,
            "gyro_offset": self.gyro_offset,
            "accel_offset": list(self.accel_offset),
            "heading_disagreement": self.worst_heading,
            "slow_heading_disagreement": self.worst_slow_heading,
            "velocity_disagreement": self.worst_velocity,
            "heading": self.heading,
            "gyro_heading_periods": self.gyro_periods,
        }


def _loop_response(age: float, decay: float) -> float:
    """[s] The velocity's difference ``age`` [s] after an offset of 1 m/s^2 that decays at
    ``decay`` [1/s] appeared: its transfer s / ((s - p1)(s - p2)) (VELOCITY_POLES) times
    1 / (s + decay), summed over the residues."""
    p1, p2 = VELOCITY_POLES
    a = -decay
    return (
        a / ((a - p1) * (a - p2)) * math.exp(a * age)
        + p1 / ((p1 - a) * (p1 - p2)) * math.exp(p1 * age)
        + p2 / ((p2 - a) * (p2 - p1)) * math.exp(p2 * age)
    )


def reversed_wheel(
    geometry: Geometry,
    period: float,
    speeds: list[Speeds],
    wheels: float,
    body: float,
    share: float,
) -> str | None:
    """The wheel (its key) whose reversal in the measured ``speeds`` [rad/s], one a ``period``
    [s], turns the robot as the gyroscope did (``body`` [rad]) within ``share`` of the error the
    speeds as measured leave (they turned it ``wheels`` [rad]); None when no wheel does."""
    best, best_error = None, abs(wheels - body)
    for i, wheel in enumerate(WHEELS):
        turned = 0.0
        for measured in speeds:
            flipped = list(measured)
            flipped[i] = -flipped[i]
            turned += forward(geometry, *flipped)[2] * period
        error = abs(turned - body)
        if error < share * best_error:
            best, best_error = wheel.key, error
    return best
