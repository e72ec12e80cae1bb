"""The start cases of tests/test_starts.py as a table, and the figure of one join.

.venv/bin/python docs/generate.py join-cases
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from docs.blocks import Block
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.test_starts import CASES, merge

COLUMN = {name: i for i, name in enumerate(HIL_COLUMNS)}
FIGURE_CASE = "heading pi wrong"


def _run(data: dict[str, Any], model: str, scales: list[float] | None = None) -> tuple[Any, Any]:
    scenario = config.validate(merge(data, plant={"model": model}))
    run = InProcessRun(scenario, None, False, operator=False)
    if scales is not None:
        limiter = run.controller.limiter
        step = limiter.step

        def recorded(v1: float, v2: float, u: tuple[float, float, float]) -> Any:
            applied = step(v1, v2, u)
            scales.append(limiter.scale)
            return applied

        limiter.step = recorded  # type: ignore[method-assign]
    return run.run(), np.array(run.rows)


def _after_join(summary: dict[str, Any], rows: Any) -> float | None:
    if summary.get("join_end") is None or not len(rows):
        return None
    after = rows[:, COLUMN["t"]] >= summary["join_end"]
    error = np.hypot(
        rows[after, COLUMN["x_true"]] - rows[after, COLUMN["x_d"]],
        rows[after, COLUMN["y_true"]] - rows[after, COLUMN["y_d"]],
    )
    return float(np.sqrt(np.mean(error**2)))


def table() -> str:
    lines = [
        "| start | plant | end | peak slip [mm/s] | RMS after the join [mm] | drift [mm] "
        "| periods limited | join [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case, data in CASES.items():
        for model in ("dynamic", "kinematic"):
            summary, rows = _run(data, model)
            rms = _after_join(summary, rows)
            join = summary.get("join") or {}
            lines.append(
                f"| {case} | {model} | {summary['ended_by']} | {1000 * summary['peak_slip']:.2f} "
                f"| {'n/a' if rms is None else f'{1000 * rms:.2f}'} "
                f"| {1000 * summary['odometry_drift']['max']:.2f} | {summary['limited_commands']} "
                f"| {join.get('duration', 0.0):.2f} |"
            )
    return "\n".join(lines) + "\n"


def figure(path: Path) -> None:
    import matplotlib.pyplot as plt

    data = merge(CASES[FIGURE_CASE], duration=16.0, sigma={"initial": 0, "switches": [[10.0, 1]]})
    runs = {
        "joined (limits on)": merge(data),
        "limits, no join": merge(data, limits={"join": False}),
        "the law alone (limits off)": merge(data, limits={"enabled": False}),
    }
    fig, (path_ax, scale_ax, slip_ax) = plt.subplots(1, 3, figsize=(15, 4.6))
    reference = None
    for label, scenario in runs.items():
        scales: list[float] = []
        summary, rows = _run(scenario, "dynamic", scales)
        t = rows[:, COLUMN["t"]]
        reference = rows if reference is None else reference
        path_ax.plot(rows[:, COLUMN["x_true"]], rows[:, COLUMN["y_true"]], label=label)
        scale_ax.plot(t[: len(scales)], scales[: len(t)], label=label)
        slips = np.max(np.abs(rows[:, COLUMN["slip_fl"] : COLUMN["slip_rl"] + 1]), axis=1)
        slip_ax.semilogy(t, np.maximum(slips, 1e-7), label=label)
        if summary["stop_reason"]:
            path_ax.plot(rows[-1, COLUMN["x_true"]], rows[-1, COLUMN["y_true"]], "kx")
    assert reference is not None
    path_ax.plot(
        reference[:, COLUMN["x_d"]], reference[:, COLUMN["y_d"]], "k--", lw=0.8, label="reference"
    )
    path_ax.set(xlabel="x [m]", ylabel="y [m]", title=f"the path: {FIGURE_CASE}, at rest")
    path_ax.axis("equal")
    path_ax.legend(fontsize=8)
    scale_ax.set(xlabel="t [s]", ylabel="factor on the demand [-]", title="the limiter's scale")
    slip_ax.set(xlabel="t [s]", ylabel="peak slip [m/s]", title="slip (x: stopped by the guard)")
    slip_ax.axhline(1e-3, color="k", lw=0.6, ls=":")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def join_cases(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    if figures is None:
        return table(), []
    figure(figures / "join.png")
    return table(), ["join.png"]


BLOCKS = [
    Block(
        "join-cases",
        "starts off the reference on both plants (tests/test_starts.py)",
        campaign=join_cases,
        cheap=False,
        figures=("join.png",),
    ),
]
