"""The paper's low-pass Gaussian actuation noise (eq. lowpass-noise), in its two readings.

n' = -k n + mu, mu ~ N(0, q^2 I), added to u. The equation can be read two ways:

- ``continuous``: an Ornstein-Uhlenbeck process of intensity q, discretized exactly (notes,
  point 6): n[j+1] = exp(-k h) n[j] + q sqrt((1 - exp(-2 k h)) / (2 k)) xi[j], xi ~ N(0, I).
  Its stationary standard deviation q / sqrt(2 k) does not depend on the step h.
- ``sampled``: the fixed-step simulation a MATLAB or Simulink reproduction writes: mu drawn
  from N(0, q^2 I) at each step h and n[j+1] = n[j] + h (-k n[j] + mu[j]). Its stationary
  variance solves s^2 = (1 - k h)^2 s^2 + h^2 q^2: s = q sqrt(h / (k (2 - k h))), about
  q sqrt(h / 2k) for k h << 1; it shrinks with the step.

Either process is advanced at its own step (``noise.step``), independent of the control rate;
between steps the noise is held.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

Reading = Literal["sampled", "continuous"]


class NoiseProcess:
    """Seeded noise of dimension ``dim`` advanced at a fixed step ``dt`` [s] from zero.

    ``value`` is the current sample (units of u); ``decay`` and ``spread`` define the
    recursion n[j+1] = decay n[j] + spread xi[j], xi ~ N(0, I).
    """

    def __init__(self, decay: float, spread: float, dt: float, seed: int, dim: int = 3) -> None:
        self.decay = decay
        self.spread = spread
        self.dt = dt
        self.steps = 0
        self._rng = np.random.default_rng(seed)
        self.value = np.zeros(dim)

    def step(self) -> np.ndarray:
        """Advance by one step and return the new sample (a fresh array)."""
        xi = self._rng.standard_normal(self.value.shape[0])
        self.value = self.decay * self.value + self.spread * xi
        self.steps += 1
        return self.value.copy()

    def advance_to(self, t: float) -> np.ndarray:
        """Take every step due by time t [s] (steps at dt, 2 dt, ...); returns ``value``."""
        due = math.floor(t / self.dt + 1e-9)
        while self.steps < due:
            self.step()
        return self.value


class OrnsteinUhlenbeck(NoiseProcess):
    """The ``continuous`` reading: the OU process discretized exactly at ``dt``."""

    def __init__(self, q: float, k: float, dt: float, seed: int, dim: int = 3) -> None:
        spread = q * math.sqrt((1.0 - math.exp(-2.0 * k * dt)) / (2.0 * k))
        super().__init__(math.exp(-k * dt), spread, dt, seed, dim)


class SampledNoise(NoiseProcess):
    """The ``sampled`` reading: mu ~ N(0, q^2 I) each step, n += dt (-k n + mu)."""

    def __init__(self, q: float, k: float, dt: float, seed: int, dim: int = 3) -> None:
        super().__init__(1.0 - k * dt, dt * q, dt, seed, dim)


def stationary_std(q: float, k: float, reading: Reading = "continuous", dt: float = 0.0) -> float:
    """Stationary standard deviation of each component (units of u); ``dt``: the step [s]."""
    if reading == "continuous":
        return q / math.sqrt(2.0 * k)
    return q * math.sqrt(dt / (k * (2.0 - k * dt)))


def noise_process(
    reading: Reading, q: float, k: float, dt: float, seed: int, dim: int = 3
) -> NoiseProcess:
    """The process of ``reading`` at step ``dt`` [s]."""
    kind = SampledNoise if reading == "sampled" else OrnsteinUhlenbeck
    return kind(q, k, dt, seed, dim)


class VelocityDisturbance:
    """The noise on u seen by a robot whose extension (v1, v2) lives in the controller.

    u1 = v1' and u2 = v2': noise on them changes the body velocity by w = integral of (n1, n2);
    u3 = theta' directly. ``advance(t)`` integrates to time t [s] and returns the body twist
    (w1 [m/s], w2 [m/s], n3 [rad/s]) to add to the commanded one.
    """

    def __init__(self, process: NoiseProcess) -> None:
        self.process = process
        self.t = 0.0
        self.w1 = 0.0
        self.w2 = 0.0

    def advance(self, t: float) -> tuple[float, float, float]:
        process = self.process
        while (process.steps + 1) * process.dt <= t + 1e-9:
            self._integrate((process.steps + 1) * process.dt)
            process.step()
        self._integrate(t)
        return self.w1, self.w2, float(process.value[2])

    def _integrate(self, t: float) -> None:
        n, dt = self.process.value, t - self.t
        if dt > 0:
            self.w1 += float(n[0]) * dt
            self.w2 += float(n[1]) * dt
            self.t = t

    @property
    def value(self) -> tuple[float, float, float]:
        """The noise on u now (n1, n2, n3)."""
        n = self.process.value
        return float(n[0]), float(n[1]), float(n[2])
