"""How the documentation's tables write a figure: the digits each kind of number needs."""

from __future__ import annotations

import math

from mecanum_hil.deploy.tools.compare import significant


def mm(metres: float | None) -> str:
    """A position error [m] in millimetres, three significant digits, hundredths below 1 mm."""
    if metres is None or not math.isfinite(metres):
        return "n/a"
    value = 1000.0 * metres
    return f"{value:.2f} mm" if value < 1 else f"{significant(value)} mm"


def mm2(metres: float | None) -> str:
    """[m] in millimetres to a hundredth, without the unit (the compensation tables)."""
    return "n/a" if metres is None else f"{1000.0 * metres:.2f}"


def rad_s(value: float) -> str:
    """A wheel speed [rad/s], three significant digits."""
    return f"{significant(value)} rad/s"
