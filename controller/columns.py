"""The columns of a control period's row, offline and over the bus: one home for their names."""

from __future__ import annotations

from mecanum_hil.mecanum.kinematics import WHEELS

CONTROL_COLUMNS: tuple[str, ...] = (
    "t", "sigma_requested", "sigma", "x_d", "y_d", "theta_d", "theta_ref",
    "x", "y", "theta", "v1", "v2", "u1", "u2", "u3",
    *(f"wheel_{w.key}" for w in WHEELS),
)  # fmt: skip
"""Reference time [s], requested and active sigma, references [m, rad], pose [m, rad], the
dynamic extension (v1, v2) [m/s], inputs (u1, u2 [m/s^2], u3 [rad/s]), and the wheel commands
[rad/s] of the inverse kinematics of (v1, v2, u3)."""
