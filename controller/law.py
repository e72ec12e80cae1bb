"""The unified law of Theorem 1 for any model of the paper's form.

u = A_sigma(x)^-1 (-b_sigma(x) + v_sigma)                       (eq. control)
v_sigma = [v1; sigma v2 + (1 - sigma) v3]                        (eq. v)
v_j = y_j^{d,(rho_j)} + sum_{i=1}^{rho_j} L^i_j (y_j^{d,(i-1)} - y_j^{(i-1)})   (eq. control2)

eq. (control2) with the gain index corrected (notes, erratum 1): the error then obeys
e^(rho) + L^rho e^(rho-1) + ... + L^1 e = 0. Output derivatives come from the state through
L_f^i h. The desired y3 is zero, so v3 drives the energy-intense output to zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mecanum_hil.controller.form import ModelForm, check_sigma
from mecanum_hil.mecanum.errors import ConfigError
from mecanum_hil.mecanum.kinematics import wrap_angle

ComponentGains = tuple[float, ...]
"""(L^1, ..., L^r) of one output component: L^i weighs the error's (i-1)-th derivative."""


@dataclass(frozen=True)
class OutputGains:
    """Diagonal gains of eq. (control2), one tuple per output component of y1, y2, y3."""

    y1: tuple[ComponentGains, ...]
    y2: tuple[ComponentGains, ...]
    y3: tuple[ComponentGains, ...]


def characteristic_roots(gains: ComponentGains) -> np.ndarray:
    """Roots of s^r + L^r s^(r-1) + ... + L^1: the poles of one component's error dynamics."""
    return np.roots([1.0, *reversed(gains)])


def _check_gains(model: ModelForm, gains: OutputGains) -> None:
    for group, degrees, label in (
        (gains.y1, model.rho1, "y1"),
        (gains.y2, model.rho2, "y2"),
        (gains.y3, model.rho3, "y3"),
    ):
        if len(group) != len(degrees):
            raise ConfigError(
                f"gains for {label}: {len(group)} components, model has {len(degrees)}"
            )
        for k, (component, degree) in enumerate(zip(group, degrees, strict=True)):
            if len(component) != degree:
                raise ConfigError(
                    f"gains for {label}[{k}]: {len(component)} values, relative degree is {degree}"
                )
            if np.max(characteristic_roots(component).real) >= 0:
                raise ConfigError(
                    f"gains for {label}[{k}] = {component}: error dynamics not exponentially stable"
                )


def _component(
    offset: int, degree: int, gains: ComponentGains, ref: str, wrapped: bool, desired: bool
) -> str:
    """Source of one v_j entry of eq. (control2); ``ref`` names its (y_d, ..., y_d^(r)) tuple."""
    terms = [f"{ref}[{degree}]"] if desired else []
    for i in range(degree):
        error = f"{ref}[{i}] - ys[{offset + i}]" if desired else f"-ys[{offset + i}]"
        if i == 0 and wrapped:
            error = f"wrap({error})"  # y2 on S^1 (notes, point 3)
        terms.append(f"{gains[i]!r} * ({error})")
    return " + ".join(terms) or "0.0"


class UnifiedLaw:
    """The controller of Theorem 1, evaluated on plain floats.

    The virtual inputs of eq. (v) are generated once per sigma as straight-line code with the
    gains as constants: the law then costs little more than the model's own functions.
    """

    def __init__(self, model: ModelForm, gains: OutputGains) -> None:
        _check_gains(model, gains)
        self.model = model
        self.gains = gains
        offsets = np.cumsum([0, *model.rho1, *model.rho2, *model.rho3]).tolist()
        p1, p2 = len(model.rho1), len(model.rho2)
        main = [
            _component(offsets[k], model.rho1[k], gains.y1[k], f"y1_ref[{k}]", False, True)
            for k in range(p1)
        ]
        auxiliary = [
            _component(
                offsets[p1 + k],
                model.rho2[k],
                gains.y2[k],
                f"y2_ref[{k}]",
                model.wrapped_y2[k],
                True,
            )
            for k in range(p2)
        ]
        transversal = [
            _component(offsets[p1 + p2 + k], model.rho3[k], gains.y3[k], "", False, False)
            for k in range(p2)
        ]
        self.source = {
            1: f"def v_sigma(ys, y1_ref, y2_ref):\n    return [{', '.join(main + auxiliary)}]\n",
            0: f"def v_sigma(ys, y1_ref, y2_ref):\n    return [{', '.join(main + transversal)}]\n",
        }
        self._virtual = {}
        for sigma, source in self.source.items():
            namespace: dict[str, object] = {"wrap": wrap_angle}
            exec(compile(source, f"<unified law, sigma={sigma}>", "exec"), namespace)  # noqa: S102
            self._virtual[sigma] = namespace["v_sigma"]

    def virtual_input(
        self,
        x: Sequence[float],
        sigma: int,
        y1_ref: Sequence[Sequence[float]],
        y2_ref: Sequence[Sequence[float]],
    ) -> list[float]:
        """v_sigma of eq. (v). ``y1_ref[k]`` = (y_d, y_d', ..., y_d^(r)) of y1's component k."""
        # A plain int 0 or 1 is found at once; anything else goes through check_sigma's verdict.
        function = self._virtual.get(sigma) if type(sigma) is int else None
        if function is None:
            function = self._virtual[check_sigma(sigma)]
        return function(self.model.output_derivatives(x), y1_ref, y2_ref)  # type: ignore[operator, no-any-return]

    def control(
        self,
        x: Sequence[float],
        sigma: int,
        y1_ref: Sequence[Sequence[float]],
        y2_ref: Sequence[Sequence[float]],
    ) -> list[float]:
        """u = A_sigma(x)^-1 (-b_sigma(x) + v_sigma) (eq. control). sigma must be 0 or 1."""
        return self.model.invert(x, sigma, self.virtual_input(x, sigma, y1_ref, y2_ref))
