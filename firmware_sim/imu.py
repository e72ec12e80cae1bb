"""The robot's body IMU, simulated from the plant's true motion (config/imu.dbc).

Each physics step the sensor is told the true pose; every 1 / ``rate_hz`` it sends the mean
yaw rate and the mean specific force over the interval since its last message (what a sensor
whose filter ends at its output rate gives), at its mounting point and along its axes, plus
its offsets and white noise:

- the yaw rate: (theta now - theta then) / interval, plus the gyroscope's offset (drawn once
  within +-``gyro_offset``, then a random walk of ``gyro_instability`` per sqrt(s)) and noise of
  ``gyro_noise_density`` times sqrt(rate / 2) (the band up to the output's Nyquist frequency);
- the specific force: the mean acceleration of the centre of the wheels in the world (the
  change of its velocity over the interval), turned into the body frame, plus the mounting
  point's own (alpha x r - w^2 r), turned into the sensor's axes; a level floor adds no
  gravity in the plane; plus the accelerometer's offsets and noise likewise.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import can

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.imu import ImuCodec, ImuSample


class SimulatedImu:
    """Sends Imu_Motion through ``send`` every 1 / rate_hz of simulated time."""

    def __init__(
        self,
        settings: config.Imu,
        pose: tuple[float, float, float],
        send: Callable[[can.Message], None],
        codec: ImuCodec | None = None,
    ) -> None:
        self.settings = settings
        self.codec = codec or ImuCodec()
        self.send = send
        self.interval = 1.0 / settings.rate_hz
        rng = random.Random(settings.seed)
        self._rng = rng
        self.gyro_bias = rng.uniform(-settings.gyro_offset, settings.gyro_offset)
        self.accel_bias = (
            rng.uniform(-settings.accel_offset, settings.accel_offset),
            rng.uniform(-settings.accel_offset, settings.accel_offset),
        )
        band = math.sqrt(settings.rate_hz / 2.0)
        self._gyro_sigma = settings.gyro_noise_density * band
        self._accel_sigma = settings.accel_noise_density * band
        self.counter = 0
        self.sent = 0
        self._pose = pose
        self._last_step = 0.0
        self._velocity = (0.0, 0.0)
        """The centre's world velocity over the last physics step [m/s]."""
        self._mark: tuple[float, float, float, float, float] | None = None
        """(t, theta, vx, vy, yaw rate) at the last message."""
        self._next = self.interval
        self._yaw_rate = 0.0

    def step(self, t: float, pose: tuple[float, float, float]) -> None:
        """The true pose (x [m], y [m], theta [rad]) at time t [s]; sends what is due."""
        dt = t - self._last_step
        if dt <= 0.0:
            return
        x0, y0, th0 = self._pose
        self._velocity = ((pose[0] - x0) / dt, (pose[1] - y0) / dt)
        self._yaw_rate = (pose[2] - th0) / dt
        self._pose, self._last_step = pose, t
        if self._mark is None:
            self._mark = (t, pose[2], *self._velocity, self._yaw_rate)
        if t >= self._next - 1e-9:
            self._next += self.interval
            self._emit(t)

    def _emit(self, t: float) -> None:
        assert self._mark is not None
        t0, th0, vx0, vy0, w0 = self._mark
        span = t - t0
        theta = self._pose[2]
        vx, vy = self._velocity
        w = self._yaw_rate
        self._mark = (t, theta, vx, vy, w)
        if span <= 0.0:
            return
        settings, rng = self.settings, self._rng
        rate = (theta - th0) / span
        ax, ay = (vx - vx0) / span, (vy - vy0) / span
        mid = 0.5 * (theta + th0)
        cos, sin = math.cos(mid), math.sin(mid)
        bx, by = cos * ax + sin * ay, -sin * ax + cos * ay
        alpha = (w - w0) / span
        px, py = settings.position
        bx += -alpha * py - rate * rate * px
        by += alpha * px - rate * rate * py
        c, s = math.cos(settings.yaw), math.sin(settings.yaw)
        sx, sy = c * bx + s * by, -s * bx + c * by
        self.gyro_bias += settings.gyro_instability * math.sqrt(span) * rng.gauss(0.0, 1.0)
        sample = ImuSample(
            rate + self.gyro_bias + self._gyro_sigma * rng.gauss(0.0, 1.0),
            sx + self.accel_bias[0] + self._accel_sigma * rng.gauss(0.0, 1.0),
            sy + self.accel_bias[1] + self._accel_sigma * rng.gauss(0.0, 1.0),
            self.counter,
            0,
            t,
        )
        self.counter = (self.counter + 1) % 256
        self.sent += 1
        self.send(self.codec.encode(sample))
