"""A campaign's outputs: results.csv (one row per run), sweep.json, figure.png."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_hil.mecanum.sweep import Plan, is_seed

RESULTS = "results.csv"
CAMPAIGN = "sweep.json"
FIGURE = "figure.png"
RUNS = "runs"

FIGURES = (
    "rms_position_error",
    "max_position_error",
    "peak_wheel_speed",
    "max_v2_jump",
    "energy",
    "energy_dexterous_only",
    "clipped_commands",
)
"""The summary figures of a row, in column order."""
COLUMNS_AFTER = ("stop_reason", "error", "wall_time", "energy_measured", "run")
PLOTTED = (
    ("rms_position_error", "rms position error [m]"),
    ("max_position_error", "max position error [m]"),
    ("peak_wheel_speed", "peak wheel speed [rad/s]"),
    ("max_v2_jump", "max v2 jump [m/s]"),
    ("energy", "energy [J]"),
    ("clipped_commands", "clipped commands"),
    ("energy_measured", "measured energy [J]"),
    ("stopped", "fraction of runs stopped or failed"),
)
SIGNIFICANT = 10
"""Digits a figure is drawn with: differences below are the integrator's, not the campaign's."""


def columns(plan: Plan) -> list[str]:
    return [*plan.keys, *FIGURES, *COLUMNS_AFTER]


def table_row(plan: Plan, row: dict[str, Any]) -> dict[str, Any]:
    """A task's row as the CSV's values: varied values, summary figures, None where absent."""
    combination = plan.combinations[row["index"]]
    summary = row["summary"] or {}
    values: dict[str, Any] = dict(combination.values)
    for name in FIGURES:
        values[name] = summary.get(name)
    values["stop_reason"] = summary.get("stop_reason")
    values["error"] = row["error"]
    values["wall_time"] = row["wall_time"]
    values["energy_measured"] = summary.get("energy_measured")
    values["run"] = row["index"]
    return values


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def write_results(path: Path, plan: Plan, rows: dict[int, dict[str, Any]]) -> Path:
    """results.csv: the finished rows in combination order (rows that did not finish: none)."""
    names = columns(plan)
    with path.open("w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(names)
        for index in sorted(rows):
            values = table_row(plan, rows[index])
            writer.writerow([_cell(values[name]) for name in names])
    return path


def read_results(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(encoding="utf-8", newline="") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def write_campaign(path: Path, figures: dict[str, Any]) -> Path:
    path.write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return path


def _number(value: Any) -> float:
    if value is None or isinstance(value, bool):
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return float(f"{number:.{SIGNIFICANT}g}")


def _axis(values: Sequence[Any]) -> tuple[list[Any], bool]:
    """The distinct values of a key in grid order, and whether they are plain numbers."""
    distinct = list(dict.fromkeys(json.dumps(v) for v in values))
    decoded = [json.loads(v) for v in distinct]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in decoded)
    return decoded, numeric


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else json.dumps(value)


def save_figure(path: Path, plan: Plan, rows: dict[int, dict[str, Any]], title: str) -> str | None:
    """The campaign's figure; returns why none was drawn, or None when it was."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = [table_row(plan, rows[i]) for i in sorted(rows)]
    if not table:
        return "no finished runs"
    for row in table:
        row["stopped"] = 1.0 if row["stop_reason"] or row["error"] else 0.0
    # A stopped run's figures cover only its start: they are left out of the figures' panels.
    completed = [row for row in table if not row["stopped"]]
    stopped = len(table) - len(completed)
    params = [key for key in plan.keys if not is_seed(key)]
    seeds = [key for key in plan.keys if is_seed(key)]
    if len(params) > 2:
        return f"{len(params)} varied keys besides seeds: no figure (one or two are drawn)"
    shown = [
        (name, text)
        for name, text in PLOTTED
        if (name == "stopped" and stopped)
        or any(not math.isnan(_number(r[name])) for r in completed)
    ]
    if not shown:
        return "no run produced figures"
    cols = min(3, len(shown))
    lines = math.ceil(len(shown) / cols)
    figure, grid = plt.subplots(lines, cols, figsize=(4.2 * cols, 3.3 * lines), squeeze=False)
    spread = f"spread over {', '.join(seeds)}" if seeds else "no seeds varied"
    left_out = f", {stopped} stopped or failed (only in the last panel)" if stopped else ""
    figure.suptitle(f"{title} ({len(table)} runs{left_out}; {spread})")
    for axes, (name, text) in zip(grid.flat, shown, strict=False):
        data = table if name == "stopped" else completed
        if not params:
            _strip(axes, data, name, seeds)
        elif len(params) == 1:
            _against(axes, data, name, params[0])
        else:
            _heat_map(figure, axes, data, name, params[0], params[1])
        axes.set_title(text, fontsize=9)
    for axes in list(grid.flat)[len(shown) :]:
        axes.set_visible(False)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return None


def _strip(axes: Any, table: list[dict[str, Any]], name: str, seeds: list[str]) -> None:
    """Only seeds varied: each run a point, with the mean and one standard deviation."""
    values = np.array([_number(r[name]) for r in table])
    # One seed key: each run at its seed; several: at its place in the grid.
    x = [_number(r[seeds[0]]) for r in table] if len(seeds) == 1 else range(len(values))
    axes.plot(x, values, "o", markersize=3)
    finite = values[np.isfinite(values)]
    if finite.size:
        mean, std = float(finite.mean()), float(finite.std())
        axes.axhline(mean, color="C1", label=f"mean {mean:.3g}, std {std:.2g}")
        axes.axhspan(mean - std, mean + std, color="C1", alpha=0.15)
        axes.legend(fontsize=7)
    axes.set_xlabel(seeds[0] if len(seeds) == 1 else "run")


def _groups(
    table: list[dict[str, Any]], name: str, keys: Sequence[str]
) -> dict[tuple[str, ...], list[float]]:
    groups: dict[tuple[str, ...], list[float]] = {}
    for row in table:
        value = _number(row[name])
        group = groups.setdefault(tuple(json.dumps(row[k]) for k in keys), [])
        if not math.isnan(value):
            group.append(value)
    return groups


def _against(axes: Any, table: list[dict[str, Any]], name: str, key: str) -> None:
    """One varied key: the mean over seeds against its value, the band from min to max."""
    levels, numeric = _axis([row[key] for row in table])
    groups = _groups(table, name, [key])
    x = np.array(levels if numeric else range(len(levels)), dtype=float)
    stats = [groups.get((json.dumps(level),), []) for level in levels]
    mean = np.array([np.mean(s) if s else np.nan for s in stats])
    low = np.array([np.min(s) if s else np.nan for s in stats])
    high = np.array([np.max(s) if s else np.nan for s in stats])
    axes.plot(x, mean, "o-", markersize=3)
    axes.fill_between(x, low, high, alpha=0.25, linewidth=0)
    if not numeric:
        axes.set_xticks(x, [_label(level) for level in levels], fontsize=7)
    axes.set_xlabel(key)


def _heat_map(
    figure: Any, axes: Any, table: list[dict[str, Any]], name: str, key_x: str, key_y: str
) -> None:
    """Two varied keys: the mean over seeds in each cell."""
    xs, _ = _axis([row[key_x] for row in table])
    ys, _ = _axis([row[key_y] for row in table])
    groups = _groups(table, name, [key_x, key_y])
    cells = np.full((len(ys), len(xs)), np.nan)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            values = groups.get((json.dumps(x), json.dumps(y)), [])
            if values:
                cells[i, j] = float(np.mean(values))
    image = axes.imshow(cells, origin="lower", aspect="auto", cmap="viridis")
    figure.colorbar(image, ax=axes, format="%.4g")  # no offset text over the title
    axes.set_xticks(range(len(xs)), [_label(x) for x in xs], fontsize=7)
    axes.set_yticks(range(len(ys)), [_label(y) for y in ys], fontsize=7)
    axes.set_xlabel(key_x)
    axes.set_ylabel(key_y)
