"""The paper's low-pass Gaussian actuation noise (eq. lowpass-noise), discretized exactly.

n' = -k n + mu, mu ~ N(0, q^2 I): an Ornstein-Uhlenbeck process whose stationary standard
deviation is q / sqrt(2 k). The exact discretization makes results independent of the step.
"""

from __future__ import annotations

import math

import numpy as np


class OrnsteinUhlenbeck:
    """Seeded OU noise of dimension ``dim``, sampled at a fixed step ``dt`` [s]."""

    def __init__(self, q: float, k: float, dt: float, seed: int, dim: int = 3) -> None:
        self._decay = math.exp(-k * dt)
        self._spread = q * math.sqrt((1.0 - math.exp(-2.0 * k * dt)) / (2.0 * k))
        self._rng = np.random.default_rng(seed)
        self.value = np.zeros(dim)

    def step(self) -> np.ndarray:
        """Advance by one step and return the new sample (a fresh array)."""
        xi = self._rng.standard_normal(self.value.shape[0])
        self.value = self._decay * self.value + self._spread * xi
        return self.value.copy()


def stationary_std(q: float, k: float) -> float:
    """Stationary standard deviation of the process."""
    return q / math.sqrt(2.0 * k)
