"""The Mecanum robot in the paper's form: closed form (eq. c_un) and symbolic (for generic.py).

State x = (x [m], y [m], theta [rad], v1 [m/s], v2 [m/s]); inputs u = (u1 = v1' [m/s^2],
u2 = v2' [m/s^2], u3 = theta' [rad/s]); outputs y1 = (x, y), y2 = theta, y3 = v2.
With viscous drag on the extended velocities, v1' = -c1 v1 + u1 and v2' = -c2 v2 + u2, so that
b(x) != 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from mecanum_hil.controller.form import SINGULAR_DET, check_sigma
from mecanum_hil.mecanum.errors import SingularityError

if TYPE_CHECKING:
    import sympy as sp

    from mecanum_hil.controller.generic import SymbolicSystem

STATE_NAMES = ("x", "y", "theta", "v1", "v2")
INPUT_NAMES = ("u1", "u2", "u3")
OUTPUT_NAMES = ("x", "y", "theta", "v2")


class MecanumModel:
    """Closed-form Mecanum model (implements ``ModelForm``); drag (c1, c2) [1/s] optional."""

    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES
    rho1: tuple[int, ...] = (2, 2)
    rho2: tuple[int, ...] = (1,)
    rho3: tuple[int, ...] = (1,)
    wrapped_y2: tuple[bool, ...] = (True,)

    def __init__(self, drag: tuple[float, float] = (0.0, 0.0)) -> None:
        self.name = "mecanum" if drag == (0.0, 0.0) else "mecanum-drag"
        self.c1, self.c2 = drag

    def output_derivatives(self, x: Sequence[float]) -> list[float]:
        px, py, theta, v1, v2 = x
        c, s = math.cos(theta), math.sin(theta)
        return [px, v1 * c - v2 * s, py, v1 * s + v2 * c, theta, v2]

    def decoupling(self, x: Sequence[float], sigma: int) -> np.ndarray:
        """A_sigma(x) as printed under eq. (c_un)."""
        sigma = check_sigma(sigma)
        _, _, theta, v1, v2 = x
        c, s = math.cos(theta), math.sin(theta)
        return np.array(
            [
                [c, -s, -v1 * s - v2 * c],
                [s, c, v1 * c - v2 * s],
                [0.0, 1.0 - sigma, float(sigma)],
            ]
        )

    def drift(self, x: Sequence[float], sigma: int) -> np.ndarray:
        """b_sigma(x); zero without drag."""
        sigma = check_sigma(sigma)
        _, _, theta, v1, v2 = x
        c, s = math.cos(theta), math.sin(theta)
        a1, a2 = -self.c1 * v1, -self.c2 * v2  # drag accelerations in the body frame
        return np.array([a1 * c - a2 * s, a1 * s + a2 * c, 0.0 if sigma else a2])

    def invert(self, x: Sequence[float], sigma: int, v: Sequence[float]) -> list[float]:
        """u = A_sigma^-1 (v - b_sigma) in closed form (eq. c_un); det = sigma - (1 - sigma) v1."""
        _, _, theta, v1, v2 = x
        c, s = math.cos(theta), math.sin(theta)
        # Rotating the first two rows into the body frame gives u1 - v2 u3 = a, u2 + v1 u3 = b.
        a = c * v[0] + s * v[1] + self.c1 * v1
        b = -s * v[0] + c * v[1] + self.c2 * v2
        if sigma == 1:
            u3 = v[2]
            return [a + v2 * u3, b - v1 * u3, u3]
        if sigma == 0:
            if abs(v1) < SINGULAR_DET:
                raise SingularityError(f"A_0 is singular: det = -v1 = {-v1:.3g}")
            u2 = v[2] + self.c2 * v2
            u3 = (b - u2) / v1
            return [a + v2 * u3, u2, u3]
        check_sigma(sigma)
        raise AssertionError  # pragma: no cover - check_sigma raised

    def dynamics(
        self, t: float, x: Sequence[float], u: Sequence[float], params: object = None
    ) -> list[float]:
        """x' = f(x) + G(x) u (eq. 4w with the dynamic extension of v1, v2)."""
        _, _, theta, v1, v2 = x
        c, s = math.cos(theta), math.sin(theta)
        return [v1 * c - v2 * s, v1 * s + v2 * c, u[2], u[0] - self.c1 * v1, u[1] - self.c2 * v2]


def mecanum_symbolic(drag: bool = False) -> SymbolicSystem:
    """The Mecanum model as a :class:`SymbolicSystem`; with ``drag`` the parameters c1, c2."""
    # sympy only where a model is derived: the controller's start-up does not pay for it.
    import sympy as sp

    from mecanum_hil.controller.generic import SymbolicSystem

    px, py, theta, v1, v2 = sp.symbols("x y theta v1 v2", real=True)
    u1, u2, u3 = sp.symbols("u1 u2 u3", real=True)
    c1, c2 = sp.symbols("c1 c2", positive=True)
    params = {c1: 0.4, c2: 0.7} if drag else {}
    d1, d2 = (c1, c2) if drag else (0, 0)
    f = sp.Matrix(
        [
            v1 * sp.cos(theta) - v2 * sp.sin(theta),
            v1 * sp.sin(theta) + v2 * sp.cos(theta),
            0,
            -d1 * v1,
            -d2 * v2,
        ]
    )
    G = sp.Matrix([[0, 0, 0], [0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0]])
    return SymbolicSystem(
        name="mecanum-drag" if drag else "mecanum",
        x1=[px, py, theta, v1],
        x2=[v2],
        u=[u1, u2, u3],
        f=f,
        G=G,
        h1=[px, py],
        h2=[theta],
        h3=[v2],
        output_names=OUTPUT_NAMES,
        params=params,
        wrapped_y2=(True,),
    )


def mecanum_point() -> dict[sp.Symbol, float]:
    """A regular point x0 (v1 != 0) for the relative-degree computation."""
    import sympy as sp

    px, py, theta, v1, v2 = sp.symbols("x y theta v1 v2", real=True)
    return {px: 0.0, py: 0.0, theta: 0.0, v1: 1.0, v2: 0.0}
