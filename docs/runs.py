"""The runs behind the documentation's tables: each one a job, run once, on worker processes.

A job is a scenario (a plain mapping) and how to run it: offline (``integrate``: the closed loop
alone; ``simulate``: with the energy of the same run held dexterous), over the virtual bus in
lockstep (``run``), or the law alone with its input held over each period (``held-law``). Jobs
are equal when they run the same thing, so tables that share a run share its outcome.
"""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

Runner = Literal["integrate", "simulate", "run", "held-law"]


@dataclass(frozen=True)
class Job:
    """One run: ``scenario`` is the JSON of the scenario mapping (hashable, picklable)."""

    runner: Runner
    scenario: str
    noise: bool = False
    controller: str = "unified"
    variant: str = ""
    """held-law: where the held input is evaluated, ``start`` or ``middle`` of its period."""

    @classmethod
    def of(cls, runner: Runner, data: dict[str, Any], **options: Any) -> Job:
        return cls(runner, json.dumps(data, sort_keys=True), **options)


@dataclass
class Outcome:
    """A finished run: its summary, its number of trace rows, and the trace when asked for."""

    summary: dict[str, Any]
    periods: int
    columns: tuple[str, ...] = ()
    rows: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))


def execute(job: Job, traces: bool = False) -> Outcome:
    """Run ``job`` to its end or its safe stop."""
    from mecanum_hil.deploy.record.columns import HIL_COLUMNS, TRACE_COLUMNS
    from mecanum_hil.deploy.record.metrics import summarize
    from mecanum_hil.deploy.runs.lockstep import InProcessRun
    from mecanum_hil.deploy.tools.simulate import integrate, simulate
    from mecanum_hil.mecanum import config

    scenario = config.validate(json.loads(job.scenario))
    if job.runner == "held-law":
        from docs.figures.compensation_cases import held_law

        return Outcome({"rms_position_error": held_law(scenario, job.variant == "start")}, 0)
    if job.runner == "run":
        run = InProcessRun(scenario, None, noise=job.noise, operator=False)
        summary = run.run()
        rows, columns = np.array(run.rows), HIL_COLUMNS
    elif job.runner == "simulate":
        result = simulate(scenario, job.controller, noise=job.noise)
        summary, rows, columns = result.summary, result.trace, TRACE_COLUMNS
    else:
        trace, events, stop_reason = integrate(scenario, job.controller, job.noise)
        summary = summarize(scenario, trace, events)
        summary["stop_reason"] = stop_reason
        rows, columns = trace, TRACE_COLUMNS
    if not traces:
        return Outcome(summary, len(rows))
    return Outcome(summary, len(rows), tuple(columns), rows)


def _execute_with_trace(job: Job) -> Outcome:
    return execute(job, traces=True)


def execute_all(jobs: Iterable[Job], workers: int, traces: bool = False) -> dict[Job, Outcome]:
    """Each distinct job once, on ``workers`` processes (1: in this one)."""
    unique = list(dict.fromkeys(jobs))
    task = _execute_with_trace if traces else execute
    if workers <= 1 or len(unique) <= 1:
        return {job: task(job) for job in unique}
    # spawn: the caller may hold threads (a test session's), which a fork would copy mid-state
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(min(workers, len(unique)), mp_context=context) as pool:
        # the longest runs first, so that no worker is left with one at the end
        order = sorted(unique, key=_cost, reverse=True)
        return dict(zip(order, pool.map(task, order), strict=True))


def _cost(job: Job) -> float:
    """A run's cost, roughly: simulated seconds times control rate, offline runs dearer."""
    data = json.loads(job.scenario)
    rate = float(data.get("controller", {}).get("rate_hz", 100.0))
    factor = {"integrate": 2.0, "simulate": 4.0, "run": 1.0, "held-law": 3.0}[job.runner]
    return float(data["duration"]) * rate * factor
