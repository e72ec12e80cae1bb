"""``mecanum-hil compare A B``: two runs side by side (unified against naive), and their figures."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mecanum_hil.deploy.record.figures import shade_modes
from mecanum_hil.deploy.record.outputs import SUMMARY, TRACE, read_trace
from mecanum_hil.mecanum.errors import ConfigError

FIGURES = (
    ("rms_position_error", "rms position error after settle_time [mm]", 1000.0),
    ("max_position_error", "max position error after settle_time [mm]", 1000.0),
    ("peak_wheel_speed", "peak wheel speed [rad/s]", 1.0),
    ("peak_yaw_rate", "peak yaw rate [rad/s]", 1.0),
    ("max_v2_jump", "max v2 jump across a switch [m/s]", 1.0),
    ("energy", "energy (power proxy) [J]", 1.0),
    ("energy_dexterous_only", "energy held dexterous [J]", 1.0),
)
"""Summary key, label, and the factor from the summary's SI unit to the label's."""
DIGITS = 3
"""Significant digits of the table: a unified run's 0.00814 mm beside a naive run's 136 mm."""


def significant(value: float, digits: int = DIGITS) -> str:
    """``value`` to ``digits`` significant digits without an exponent (whole numbers kept)."""
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    return f"{value:.{decimals}f}"


def load_run(directory: Path) -> tuple[dict[str, Any], tuple[str, ...], np.ndarray]:
    for name in (SUMMARY, TRACE):
        if not (directory / name).is_file():
            raise ConfigError(f"{directory}: no {name} (not a finished run)")
    summary = json.loads((directory / SUMMARY).read_text())
    columns, rows = read_trace(directory / TRACE)
    return summary, columns, rows


def table(runs: list[tuple[str, dict[str, Any]]]) -> str:
    width = max(len(label) for _, label, _ in FIGURES)
    names = [f"{name} ({summary.get('controller', '?')})" for name, summary in runs]
    lines = [" " * width + "".join(f"  {n:>22}" for n in names)]
    for key, label, factor in FIGURES:
        cells = []
        for _, summary in runs:
            value = summary.get(key)
            cells.append("n/a" if value is None else significant(factor * value))
        lines.append(f"{label:<{width}}" + "".join(f"  {c:>22}" for c in cells))
    return "\n".join(lines)


def compare_figure(runs: list[tuple[str, tuple[str, ...], np.ndarray]], path: Path) -> Path:
    figure, axes = plt.subplots(
        4,
        len(runs),
        figsize=(6.5 * len(runs), 10),
        sharex="col",
        squeeze=False,
        layout="constrained",
    )
    for column, (name, columns, rows) in enumerate(runs):
        col = {c: rows[:, i] for i, c in enumerate(columns)}
        t, sigma = col["t"], col["sigma"]
        suffix = "_true" if "x_true" in col else ""
        error = np.hypot(col["x_d"] - col["x" + suffix], col["y_d"] - col["y" + suffix])
        wheels = np.max(
            np.abs(np.column_stack([col[f"wheel_{w}"] for w in ("fl", "fr", "rr", "rl")])), axis=1
        )
        panels = [
            (error, "position error [m]"),
            (col["v2"], "v2 [m/s]"),
            (col["u3"], "u3 [rad/s]"),
            (wheels, "max |wheel speed| [rad/s]"),
        ]
        for row, (values, label) in enumerate(panels):
            ax = axes[row][column]
            shade_modes(ax, t, sigma)
            ax.plot(t, values, color="k", lw=1.1)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0][column].set_title(name)
        axes[0][column].set_yscale("symlog", linthresh=1e-3)
        axes[-1][column].set_xlabel("t [s]")
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path
