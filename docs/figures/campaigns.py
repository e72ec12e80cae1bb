"""The shipped sweeps, run as ``mecanum-hil sweep`` runs them (a local Dask cluster).

Blocks ``sweep-seeds`` (circle-seeds: Simulation 1 over 100 noise seeds, offline),
``sweep-gains`` (circle-gains: a 6 x 6 gain grid, offline) and ``sweep-frame-loss``
(circle-frame-loss: lockstep runs losing frames); each draws the campaign's own figure.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from docs.blocks import Block
from mecanum_hil.deploy.tools.compare import significant

Rows = list[dict[str, Any]]
FIGURES = {
    "circle-seeds": "sweep-circle-seeds.png",
    "circle-gains": "sweep-circle-gains.png",
    "circle-frame-loss": "sweep-frame-loss.png",
}


def campaign(name: str, workers: int, figures: Path | None) -> tuple[Rows, list[str]]:
    """The rows of the built-in sweep ``name`` (results.csv's values), and the figure drawn."""
    from mecanum_hil.deploy.tools import campaign as outputs
    from mecanum_hil.deploy.tools.sweep import connect, run_plan
    from mecanum_hil.mecanum import catalog, sweep

    plan = sweep.load(catalog.resolve(name, "sweep"))
    with connect(workers) as cluster:
        outcome = run_plan(cluster, plan)
    if outcome.interrupted or len(outcome.rows) != len(plan.combinations):
        raise RuntimeError(f"{name}: {len(outcome.rows)} of {len(plan.combinations)} runs finished")
    rows = [outputs.table_row(plan, outcome.rows[i]) for i in sorted(outcome.rows)]
    if figures is None:
        return rows, []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / outputs.FIGURE
        why = outputs.save_figure(path, plan, outcome.rows, name)
        if why is not None:
            raise RuntimeError(f"{name}: no figure: {why}")
        shutil.copyfile(path, figures / FIGURES[name])
    return rows, [FIGURES[name]]


def ended(row: dict[str, Any]) -> bool:
    """Whether the run was stopped or failed (its figures cover only its start)."""
    return bool(row["stop_reason"] or row["error"])


def reason(row: dict[str, Any]) -> str:
    """What stopped a run, without node or figures: ``drive silent``, ``stale encoder data``."""
    text = str(row["stop_reason"] or row["error"])
    return re.sub(r"\s*(from )?node \d+ \(\w+\)", "", text).split(":")[0]


FIGURE_ROWS: tuple[tuple[str, str, float], ...] = (
    ("rms_position_error", "rms position error [mm]", 1000.0),
    ("max_position_error", "max position error [mm]", 1000.0),
    ("peak_wheel_speed", "peak wheel speed [rad/s]", 1.0),
    ("max_v2_jump", "largest v2 jump [m/s]", 1.0),
    ("energy", "energy (power proxy) [J]", 1.0),
)


def _seeds(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    rows, written = campaign("circle-seeds", workers, figures)
    completed = [row for row in rows if not ended(row)]
    lines = [
        f"| over {len(rows)} noise seeds ({len(rows) - len(completed)} stopped) "
        "| mean | std | min | max |",
        "|---|---|---|---|---|",
    ]
    for key, label, factor in FIGURE_ROWS:
        values = factor * np.array([float(row[key]) for row in completed])
        cells = [significant(float(f(values))) for f in (np.mean, np.std, np.min, np.max)]
        lines.append(f"| {label} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n", written


def _gains(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    rows, written = campaign("circle-gains", workers, figures)
    orientation = sorted({row["gains.orientation"] for row in rows})
    transversal = sorted({row["gains.transversal"] for row in rows})
    cell = {(row["gains.orientation"], row["gains.transversal"]): row for row in rows}
    lines = [
        "| peak wheel speed [rad/s] / energy [J]; `gains.orientation` down, `gains.transversal` "
        "across | " + " | ".join(f"{v:g}" for v in transversal) + " |",
        "|---|" + "---|" * len(transversal),
    ]
    for o in orientation:
        cells = []
        for v in transversal:
            row = cell[(o, v)]
            cells.append(
                "stopped"
                if ended(row)
                else f"{significant(row['peak_wheel_speed'])} / {row['energy']:.0f}"
            )
        lines.append(f"| {o:g} | " + " | ".join(cells) + " |")
    rms = [1000 * float(row["rms_position_error"]) for row in rows if not ended(row)]
    lines += ["", f"RMS position error over the grid: {_span(rms)}."]
    return "\n".join(lines) + "\n", written


def _span(values: list[float]) -> str:
    """``low to high``, or the one value that every run gave (to four digits)."""
    low, high = min(values), max(values)
    if significant(low, 4) == significant(high, 4):
        return f"{significant(low, 4)} mm in every run"
    return f"{significant(low)} to {significant(high)} mm"


def _frame_loss(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    rows, written = campaign("circle-frame-loss", workers, figures)
    lines = [
        "| `faults.drop_rate` | runs stopped (why) | rms position error of the others [mm] "
        "| clipped commands, most in a run |",
        "|---|---|---|---|",
    ]
    for rate in sorted({row["faults.drop_rate"] for row in rows}):
        group = [row for row in rows if row["faults.drop_rate"] == rate]
        stopped = [row for row in group if ended(row)]
        kinds = Counter(map(reason, stopped))
        why = ", ".join(text if len(kinds) == 1 else f"{text} {n}" for text, n in kinds.items())
        rms = [1000 * float(row["rms_position_error"]) for row in group if not ended(row)]
        spread = "none completed" if not rms else _spread(rms)
        clipped = max(int(row["clipped_commands"] or 0) for row in group)
        stops = f"{len(stopped)} of {len(group)}" + (f" ({why})" if why else "")
        lines.append(f"| {rate:g} | {stops} | {spread} | {clipped} |")
    return "\n".join(lines) + "\n", written


def _spread(values: list[float]) -> str:
    """The mean, and the range when the runs differ."""
    mean, low, high = (significant(float(f(values))) for f in (np.mean, np.min, np.max))
    return mean if low == high else f"{mean} ({low} to {high})"


def _block(
    name: str, summary: str, run: Callable[[int, Path | None], tuple[str, list[str]]]
) -> Block:
    figure = FIGURES[name]
    return Block(
        name=f"sweep-{name.removeprefix('circle-')}",
        summary=summary,
        campaign=run,
        cheap=False,
        figures=(figure,),
    )


BLOCKS = [
    _block("circle-seeds", "Simulation 1 over 100 noise seeds, offline", _seeds),
    _block("circle-gains", "a 6 x 6 gain grid on Simulation 1, offline", _gains),
    _block("circle-frame-loss", "Simulation 1 over the bus, losing frames", _frame_loss),
]
