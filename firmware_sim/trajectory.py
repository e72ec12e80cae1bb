"""The trapezoidal move of TRAP_TRAJ input mode: accelerate, cruise, decelerate, arrive at rest.

Pure math in motor units: positions [rev], speeds [rev/s], accelerations [rev/s^2]. A move too
short to reach the cruise speed becomes a triangle; a start faster than the cruise speed first
slows down to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class TrapezoidalMove:
    """From (start, start_speed) to rest at ``target``; times [s] of each phase."""

    start: float
    start_speed: float
    target: float
    accel: float  # signed acceleration of the first phase
    cruise: float  # signed cruise speed
    decel: float  # signed acceleration of the last phase
    t_accel: float
    t_cruise: float
    t_decel: float

    @property
    def duration(self) -> float:
        return self.t_accel + self.t_cruise + self.t_decel

    @classmethod
    def plan(
        cls,
        start: float,
        start_speed: float,
        target: float,
        speed_limit: float,
        accel_limit: float,
        decel_limit: float,
    ) -> TrapezoidalMove:
        """Plan a move; the limits are magnitudes, all > 0."""
        distance = target - start
        stopping = start_speed * abs(start_speed) / (2.0 * decel_limit)
        direction = 1.0 if distance - stopping >= 0.0 else -1.0
        accel = direction * accel_limit
        decel = -direction * decel_limit
        cruise = direction * speed_limit
        if direction * start_speed > speed_limit:
            accel = -accel  # faster than the cruise speed: slow down to it first
        t_accel = (cruise - start_speed) / accel
        t_decel = -cruise / decel
        shortest = t_accel * (cruise + start_speed) / 2.0 + t_decel * cruise / 2.0
        if direction * distance < direction * shortest:
            # No cruise: the peak speed where the accelerating and braking parabolas meet.
            peak_sq = (decel * start_speed**2 + 2.0 * accel * decel * distance) / (decel - accel)
            cruise = direction * math.sqrt(max(0.0, peak_sq))
            t_accel = max(0.0, (cruise - start_speed) / accel)
            t_decel = max(0.0, -cruise / decel)
            t_cruise = 0.0
        else:
            t_cruise = (distance - shortest) / cruise
        return cls(start, start_speed, target, accel, cruise, decel, t_accel, t_cruise, t_decel)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(position [rev], speed [rev/s], acceleration [rev/s^2]) at t [s] into the move."""
        if t <= 0.0:
            return self.start, self.start_speed, 0.0
        if t < self.t_accel:
            position = self.start + self.start_speed * t + 0.5 * self.accel * t * t
            return position, self.start_speed + self.accel * t, self.accel
        t_a = self.t_accel
        reached = self.start + self.start_speed * t_a + 0.5 * self.accel * t_a * t_a
        if t < t_a + self.t_cruise:
            return reached + self.cruise * (t - t_a), self.cruise, 0.0
        if t < self.duration:
            braking = self.duration - t
            # Measured back from the target: the last phase ends exactly there, at rest.
            position = self.target + 0.5 * self.decel * braking * braking
            return position, -self.decel * braking, self.decel
        return self.target, 0.0, 0.0
