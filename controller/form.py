"""The numeric interface every model of the paper's form (eq. Sigma12) offers the law.

Outputs are grouped as in the paper: ``y1`` (main task), ``y2`` (auxiliary task, dexterous mode)
and ``y3`` (energy-intense part, driven to zero in energy-saving mode), with ``p3 = p2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from mecanum_hil.mecanum.errors import InvalidSigmaError

SINGULAR_DET = 1e-9
"""|det A_sigma| below which a decoupling matrix is treated as singular."""


class ModelForm(Protocol):
    """A compiled system of the paper's form, ready for the unified law."""

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    rho1: tuple[int, ...]
    """Relative degrees of y1 (the same for (u, y) and (u, y_bar))."""
    rho2: tuple[int, ...]
    rho3: tuple[int, ...]
    wrapped_y2: tuple[bool, ...]
    """Which y2 components live on the circle (their error is wrapped to (-pi, pi])."""

    def output_derivatives(self, x: Sequence[float]) -> list[float]:
        """[L_f^i h_k(x) for i < r_k] for each output k of y1, y2, y3, flattened in that order."""

    def invert(self, x: Sequence[float], sigma: int, v: Sequence[float]) -> list[float]:
        """u = A_sigma(x)^-1 (v - b_sigma(x)) (eq. control); SingularityError if singular."""

    def decoupling(self, x: Sequence[float], sigma: int) -> np.ndarray:
        """A_sigma(x) (eq. Atilde)."""

    def drift(self, x: Sequence[float], sigma: int) -> np.ndarray:
        """b_sigma(x): L_f^r h of the outputs (y1, sigma y2 + (1 - sigma) y3) (eq. b)."""

    def dynamics(
        self, t: float, x: Sequence[float], u: Sequence[float], params: object = None
    ) -> list[float]:
        """x' = f(x) + G(x) u."""


def check_sigma(sigma: object) -> int:
    """Accept exactly 0 or 1 (an int or a float equal to it); anything else is an error."""
    if isinstance(sigma, bool) or sigma not in (0, 1):
        raise InvalidSigmaError(f"sigma must be 0 or 1, got {sigma!r}")
    return int(sigma)  # type: ignore[call-overload]
