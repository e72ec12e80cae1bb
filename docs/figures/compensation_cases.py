"""The compensation over generated scenarios, rates and drives, and the held law offline.

Block ``compensation-cases``: lockstep runs, no noise, the default drive model unless named,
with and without ``controller.compensation``. Block ``compensation-rates``: the suite's short
window at other rates and drives. Block ``held-law``: the 100 Hz law offline with no drives,
its input held from each period's start or from its middle. RMS / max of the position error
after ``settle_time``, true pose.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from docs.blocks import Block, Outcomes
from docs.figures.formats import mm2
from docs.figures.simulation import shipped
from docs.runs import Job
from mecanum_hil.mecanum import config
from tests.conftest import scenario_data


def short_window(**sections: dict[str, Any]) -> dict[str, Any]:
    """The suite's hardest 10 s (tests/test_compensation.py): right after two switches."""
    data = scenario_data(
        duration=24.0, settle_time=14.0, sigma={"initial": 0, "switches": [[14.0, 1], [18.0, 0]]}
    )
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return data


def cases() -> dict[str, dict[str, Any]]:
    found: dict[str, dict[str, Any]] = {}
    found["the suite's circle (`tests/conftest.py`, settle 20 s)"] = scenario_data(settle_time=20.0)
    found["the same, switches at 5, 21, 27, 33 s"] = scenario_data(
        settle_time=20.0,
        sigma={"initial": 0, "switches": [[5.0, 1], [21.0, 0], [27.0, 1], [33.0, 0]]},
    )
    clockwise = scenario_data(settle_time=20.0)
    clockwise["trajectory"]["position"]["omega"] = -0.15
    clockwise["trajectory"]["orientation"]["rate"] = -0.15
    clockwise["initial_state"] = {"x": 1.0, "y": 6.5, "theta": 0.0, "v1": 0.5, "v2": 0.0}
    found["the same clockwise (start at (1, 6.5))"] = clockwise
    small = scenario_data(settle_time=20.0)
    small["trajectory"]["position"].update(radius=4.0, omega=0.3)
    small["trajectory"]["orientation"]["rate"] = 0.3
    small["initial_state"] = {"x": 0.5, "y": -3.2, "theta": 0.0, "v1": 0.5, "v2": 0.0}
    found["a 4 m circle at 0.3 rad/s"] = small
    spline = scenario_data(settle_time=20.0)
    spline["trajectory"] = {
        "position": {
            "type": "spline",
            "waypoints": [[0, 0], [3, 1], [6, -1], [9, 2], [12, 0]],
            "speed": 0.4,
            "start_time": 2.0,
        },
        "orientation": {"type": "constant", "value": 0.0},
    }
    spline["initial_state"] = {"x": 0.0, "y": -0.3, "theta": 0.0, "v1": 0.0, "v2": 0.0}
    found["a spline through five waypoints at 0.4 m/s"] = spline
    robot = shipped("robot-socketcan")
    robot["bus"] = {"interface": "virtual", "channel": "compensation-cases"}
    robot["controller"]["realtime_priority"] = None
    found["`config/robot-socketcan.yaml` on the virtual bus"] = robot
    delayed = scenario_data(settle_time=20.0)
    delayed["controller"]["dead_time"] = 0.02
    delayed["faults"] = {"delay": 0.015, "direction": "to_drives"}
    name = "the suite's circle behind a 15 ms bus delay to the drives (20 ms in a 10 ms lockstep)"
    found[f"{name}, `dead_time: 0.02`"] = delayed
    found["the suite's short window after two switches (10 s)"] = short_window()
    return found


VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "50 Hz": {"controller": {"rate_hz": 50}},
    "200 Hz, encoders every 5 ms": {
        "controller": {"rate_hz": 200},
        "drive": {"encoder_period": 0.005},
    },
    "400 Hz, encoders every 2.5 ms": {
        "controller": {"rate_hz": 400},
        "drive": {"encoder_period": 0.0025},
    },
    # the suite's kinematic plant: its lag is J / vel_gain, 10.3 ms at the default vel_gain 0.5
    "drives of lag 1 ms (`vel_gain` 5.15)": {
        "controller": {"drive_lag": 0.001, "ramp_rate": 10000},
        "drive": {"vel_gain": 5.15, "vel_ramp_rate": 10000},
    },
}


def _with(data: dict[str, Any], compensation: bool) -> Job:
    data = copy.deepcopy(data)
    data["controller"]["compensation"] = compensation
    return Job.of("run", data)


def _case_jobs(figures: bool) -> list[Job]:
    return [_with(data, c) for data in cases().values() for c in (True, False)]


def _cell(outcomes: Outcomes, job: Job, periods: bool) -> str:
    outcome = outcomes[job]
    s = outcome.summary
    text = f"{mm2(s['rms_position_error'])} / {mm2(s['max_position_error'])} mm"
    if periods:
        text += f" ({s['clipped_commands']} of {outcome.periods})"
    elif s["clipped_commands"]:
        text += f" ({s['clipped_commands']})"
    return text if s["stop_reason"] is None else f"{text}, stopped: {s['stop_reason']}"


def _case_table(outcomes: Outcomes) -> str:
    lines = ["| scenario | with compensation | without |", "|---|---|---|"]
    for name, data in cases().items():
        with_it = _cell(outcomes, _with(data, True), periods=True)
        without = _cell(outcomes, _with(data, False), periods=False)
        lines.append(f"| {name} | {with_it} | {without} |")
    return "\n".join(lines) + "\n"


def _rate_jobs(figures: bool) -> list[Job]:
    return [_with(short_window(**sections), True) for sections in VARIANTS.values()]


def _rate_table(outcomes: Outcomes) -> str:
    lines = ["| the short window, compensation on | rms / max (clipped of periods) |", "|---|---|"]
    for name, sections in VARIANTS.items():
        lines.append(f"| {name} | {_cell(outcomes, _with(short_window(**sections), True), True)} |")
    return "\n".join(lines) + "\n"


def held_law(scenario: config.Scenario, start_of_period: bool) -> float:
    """RMS after settle [m] of the law run offline with its input held over each period."""
    from mecanum_hil.controller.trajectories import Reference
    from mecanum_hil.deploy.tools.simulate import SigmaSchedule, UnifiedLoop

    reference, schedule = Reference(scenario.trajectory), SigmaSchedule(scenario.sigma)
    loop = UnifiedLoop(scenario, reference)
    dynamics, h = loop.model.dynamics, scenario.period
    x = list(scenario.initial_state.as_tuple())
    held: list[float] | None = None
    errors, times = [], []
    for k in range(round(scenario.duration / h)):
        t = k * h
        sample = reference(t)
        decision = loop.decide(t, x, schedule(t), sample)
        if start_of_period or held is None:
            u = loop.inputs(x, decision, sample)
        else:
            carried = solve_ivp(
                lambda s, y, u=held: dynamics(s, y, u), (t, t + h / 2), x, rtol=1e-10, atol=1e-12
            ).y[:, -1]
            u = loop.inputs(list(carried), decision, reference(t + h / 2))
        held = u
        x = solve_ivp(
            lambda s, y, u=u: dynamics(s, y, u), (t, t + h), x, method="DOP853", rtol=1e-10,
            atol=1e-12,
        ).y[:, -1].tolist()  # fmt: skip
        end = reference(t + h)
        times.append(t + h)
        errors.append(math.hypot(x[0] - end.x[0], x[1] - end.y[0]))
    settled = np.array(times) >= scenario.settle_time
    return float(np.sqrt(np.mean(np.array(errors)[settled] ** 2)))


def _held_job(variant: str) -> Job:
    return Job.of("held-law", short_window(controller={"rate_hz": 100}), variant=variant)


def _held_jobs(figures: bool) -> list[Job]:
    return [_held_job("start"), _held_job("middle")]


def _held_table(outcomes: Outcomes) -> str:
    lines = [
        "| the 100 Hz law offline, no drives, the short window | rms after settle |",
        "|---|---|",
    ]
    for variant, label in (
        ("start", "input held from each period's start"),
        ("middle", "from its middle"),
    ):
        rms = outcomes[_held_job(variant)].summary["rms_position_error"]
        lines.append(f"| {label} | {mm2(rms)} mm |")
    return "\n".join(lines) + "\n"


BLOCKS = [
    Block(
        "compensation-cases",
        "generated scenarios over the bus, with and without the compensation",
        _case_jobs,
        _case_table,
        cheap=False,
    ),
    Block(
        "compensation-rates", "the short window at other rates and drives", _rate_jobs, _rate_table
    ),
    Block(
        "held-law",
        "the law offline, its input held from a period's start or middle",
        _held_jobs,
        _held_table,
    ),
]
