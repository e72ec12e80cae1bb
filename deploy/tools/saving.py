"""The modes' saving on the same path: a scenario's sigma schedule against the same scenario held
dexterous, compared only where the two robots drove the same path.

Both runs are lockstep and without noise. Their true positions are compared at the same times;
where they agree within ``PATH_TOLERANCE`` RMS over the whole run the saving is the whole
run's. Where they do not (a held-dexterous start that slips and leaves its path), the saving
is taken over the longest span in which the two stay within the tolerance at every row, and
over none if that span is shorter than ``MIN_SHARE`` of the run. The energy is the drives'
electrical power (the plant's ``power_*`` columns, what Get_Powers reports) integrated over
the span.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS

PATH_TOLERANCE = 0.010
"""[m] RMS: how far apart two runs' true paths may be and still be the same path."""
MIN_SHARE = 0.5
"""The shortest span a saving is reported over, as a share of the run."""
_T, _X, _Y = (HIL_COLUMNS.index(c) for c in ("t", "x_true", "y_true"))
_POWER = [HIL_COLUMNS.index(f"power_{w.key}") for w in WHEELS]


@dataclass(frozen=True)
class Saving:
    """One scenario's saving, or why there is none."""

    scheduled: float
    """Drawn by the sigma schedule's run over the span [J]."""
    held: float
    """Drawn by the held-dexterous run over the same span [J]."""
    start: float
    end: float
    """The span [s] (reference time)."""
    apart: float
    """The two true paths' RMS distance over the span [m]."""
    whole: bool
    """The span is the whole run."""
    held_stop: str | None
    """Why the held-dexterous run stopped (it was then run again without the slip guard)."""

    @property
    def reported(self) -> bool:
        return self.end > self.start

    @property
    def share(self) -> float:
        """1 - held / scheduled energy: what the schedule saved [-] (nan if not reported)."""
        return 1.0 - self.scheduled / self.held if self.reported and self.held > 0 else math.nan


def held_dexterous(scenario: config.Scenario) -> config.Scenario:
    """``scenario`` held in dexterous mode throughout."""
    return config.override(scenario, {"sigma": {"initial": 1, "switches": []}}, "saving")


def lockstep(scenario: config.Scenario) -> tuple[dict[str, Any], np.ndarray]:
    """A lockstep run without noise: its summary and its trace (HIL_COLUMNS rows)."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    quiet = config.override(scenario, {"noise": None}, "saving")
    run = InProcessRun(quiet, None, noise=False, operator=False)
    summary = run.run()
    return summary, np.array(run.rows)


def drawn(rows: np.ndarray, start: float, end: float) -> float:
    """The drives' electrical energy over [start, end] [J] (trapezoid over the rows)."""
    t = rows[:, _T]
    inside = (t >= start) & (t <= end)
    power = rows[inside][:, _POWER].sum(axis=1)
    return float(np.trapezoid(power, t[inside])) if inside.sum() > 1 else 0.0


def same_path_span(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, bool]:
    """The span (start, end) [s] over which the runs' true paths agree, their RMS distance
    there [m], and whether it is the whole run; (0, 0, nan, False) if no span is long enough."""
    t = a[:, _T]
    t = t[t <= b[-1, _T]]
    bx, by = (np.interp(t, b[:, _T], b[:, i]) for i in (_X, _Y))
    distance = np.hypot(a[: len(t), _X] - bx, a[: len(t), _Y] - by)
    if float(np.sqrt(np.mean(distance**2))) <= PATH_TOLERANCE and len(t) == len(a):
        return float(t[0]), float(t[-1]), float(np.sqrt(np.mean(distance**2))), True
    best, first = (0, 0), None
    for i, close in enumerate(np.append(distance <= PATH_TOLERANCE, False)):
        if close and first is None:
            first = i
        elif not close and first is not None:
            if i - first > best[1] - best[0]:
                best = (first, i)
            first = None
    lo, hi = best
    if hi - lo < 2 or t[hi - 1] - t[lo] < MIN_SHARE * (a[-1, _T] - a[0, _T]):
        return 0.0, 0.0, math.nan, False
    span = distance[lo:hi]
    return float(t[lo]), float(t[hi - 1]), float(np.sqrt(np.mean(span**2))), False


def saving(scenario: config.Scenario) -> Saving:
    """``scenario``'s saving on the same path (a held-dexterous run the slip guard stopped is
    run again without it: the guard's stop is the answer on a robot, the energy needs the
    run)."""
    _, scheduled = lockstep(scenario)
    summary, held = lockstep(held_dexterous(scenario))
    stop = summary["stop_reason"]
    if stop is not None:
        unguarded = config.override(held_dexterous(scenario), {"controller.slip_limit": None})
        _, held = lockstep(unguarded)
    start, end, apart, whole = same_path_span(scheduled, held)
    return Saving(
        drawn(scheduled, start, end), drawn(held, start, end), start, end, apart, whole, stop
    )
