"""The runs a campaign can make, behind one call: the offline loop and the lockstep HIL run.

This is the only place where campaigns meet the runners' own APIs, so that a change of how runs
are started is a change here only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mecanum_hil.mecanum import config

RUNNERS = ("simulate", "run")


def execute(
    scenario: config.Scenario,
    runner: str,
    controller: str = "unified",
    noise: bool = True,
    out: Path | None = None,
) -> dict[str, Any]:
    """Run one scenario to its end (or a safe stop) and return its summary.

    With ``out``, the run's directory is written there as the ``simulate`` and ``run`` commands
    write it (trace.csv, summary.json, figure.png, and for ``run`` can.log and run.rrd).
    """
    if runner == "simulate":
        return _simulate(scenario, controller, noise, out)
    if runner == "run":
        return _run(scenario, noise, out)
    raise ValueError(f"unknown runner {runner!r}")


def _simulate(
    scenario: config.Scenario, controller: str, noise: bool, out: Path | None
) -> dict[str, Any]:
    from mecanum_hil.deploy.tools.simulate import simulate

    result = simulate(scenario, controller, noise=noise)
    if out is not None:
        from mecanum_hil.deploy.record.outputs import RunDirectory

        directory = RunDirectory(out)
        directory.begin()
        result.write_trace_and_figure(directory, f"{out.name}: {controller} law")
        directory.write_summary(result.summary)
    return result.summary


def _run(scenario: config.Scenario, noise: bool, out: Path | None) -> dict[str, Any]:
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    directory = None
    if out is not None:
        directory = RunDirectory(out)
        directory.begin()
    # No operator channel: campaigns run many at once, and nobody steers them.
    return InProcessRun(scenario, directory, noise=noise, operator=False).run()
