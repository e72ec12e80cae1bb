"""Simulation 1 and 2 offline, no noise: the unified law against the naive baseline.

The comparison starts Simulation 1 moving (``MOVING``): the naive law cannot start at rest.

Block ``simulation-1`` (the table under compare-circle.png); figures circle.png, line.png and
compare-circle.png.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from docs.blocks import Block, Outcomes
from docs.figures.formats import mm, rad_s
from docs.runs import Job
from mecanum_hil.mecanum import catalog, config


def shipped(name: str) -> dict[str, Any]:
    """The built-in scenario ``name`` as a plain mapping."""
    scenario = config.load(catalog.resolve(name, "scenario"))
    return scenario.model_dump(mode="json", exclude_none=True)


MOVING = 0.5
"""[m/s] the comparison's initial v1: at rest (v1 = 0, as circle.yaml starts) the naive
energy-saving law is singular at once (det A_0 = -v1)."""


def _job(name: str, controller: str = "unified", moving: bool = False) -> Job:
    data = shipped(name)
    if moving:
        data["initial_state"]["v1"] = MOVING
    return Job.of("integrate", data, controller=controller)


def _jobs(figures: bool) -> list[Job]:
    jobs = [_job("circle", moving=True), _job("circle", "naive", moving=True)]
    return [*jobs, _job("circle"), _job("line")] if figures else jobs


def _table(outcomes: Outcomes) -> str:
    unified = outcomes[_job("circle", moving=True)].summary
    naive = outcomes[_job("circle", "naive", moving=True)].summary
    settle = f"{unified['settle_time']:g} s"
    rows = [
        ("rms position error after " + settle, "rms_position_error", mm),
        ("max position error after " + settle, "max_position_error", mm),
        ("peak wheel speed", "peak_wheel_speed", rad_s),
        ("largest v2 jump at a switch", "max_v2_jump", lambda v: f"{v:.3f} m/s"),
    ]
    lines = [
        f"| Simulation 1 from v1 = {MOVING:g} m/s, no noise | unified | naive |",
        "|---|---|---|",
    ]
    for label, key, form in rows:
        lines.append(f"| {label} | {form(unified[key])} | {form(naive[key])} |")
    for summary in (unified, naive):
        if summary["stop_reason"]:
            raise RuntimeError(f"the comparison stopped: {summary['stop_reason']}")
    return "\n".join(lines) + "\n"


def _draw(outcomes: Outcomes, folder: Path) -> list[str]:
    from mecanum_hil.deploy.record.figures import save_paper_figure
    from mecanum_hil.deploy.tools.compare import compare_figure

    unified, naive, circle, line = (outcomes[j] for j in _jobs(True))
    save_paper_figure(circle.columns, circle.rows, folder / "circle.png", "circle: unified law")
    save_paper_figure(line.columns, line.rows, folder / "line.png", "line: unified law")
    compare_figure(
        [("unified", unified.columns, unified.rows), ("naive", naive.columns, naive.rows)],
        folder / "compare-circle.png",
    )
    return ["circle.png", "line.png", "compare-circle.png"]


BLOCKS = [
    Block(
        "simulation-1",
        "Simulation 1 offline, unified against naive",
        _jobs,
        _table,
        _draw,
        figures=("circle.png", "line.png", "compare-circle.png"),
    )
]
