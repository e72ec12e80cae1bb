"""The README's tables of the compensation over generated scenarios, and of the sampled law.

    .venv/bin/python docs/figures/compensation_cases.py

Lockstep runs, no noise, the default drive model unless named, with and without
``controller.compensation``; then the suite's short window at other rates and drives; then the
100 Hz law offline with no drives, its input held from each period's start or from its middle.
Prints markdown tables (RMS / max position error after ``settle_time``, true pose).
"""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT))

from controller.trajectories import Reference  # noqa: E402
from deploy.runs.lockstep import InProcessRun  # noqa: E402
from deploy.tools.simulate import SigmaSchedule, UnifiedLoop  # noqa: E402
from mecanum import config  # noqa: E402
from tests.conftest import CONFIG, scenario_data  # noqa: E402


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
    for name in ("circle", "line"):
        data = config.load(CONFIG / f"{name}.yaml").model_dump(exclude_none=True)
        data["noise"] = None
        found[f"`config/{name}.yaml`"] = data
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
    robot = config.load(CONFIG / "robot-socketcan.yaml").model_dump(exclude_none=True)
    robot["bus"] = {"interface": "virtual", "channel": "compensation-cases"}
    robot["controller"]["realtime_priority"] = None
    found["`config/robot-socketcan.yaml` on the virtual bus"] = robot
    delayed = scenario_data(settle_time=20.0)
    delayed["controller"]["dead_time"] = 0.02
    delayed["faults"] = {"delay": 0.015, "direction": "to_drives"}
    found["the suite's circle behind a 15 ms bus delay to the drives, `dead_time: 0.02`"] = delayed
    found["the suite's short window after two switches (10 s)"] = short_window()
    return found


def lockstep(data: dict[str, Any]) -> str:
    run = InProcessRun(config.validate(data), None, noise=False, operator=False)
    summary = run.run()
    text = (
        f"{1e3 * summary['rms_position_error']:.2f} / {1e3 * summary['max_position_error']:.2f} mm"
        f" ({summary['clipped_commands']} of {len(run.rows)})"
    )
    return text if summary["stop_reason"] is None else f"{text}, stopped: {summary['stop_reason']}"


def held_law(start_of_period: bool, rate_hz: float = 100.0) -> float:
    """RMS after settle [m] of the law run offline at ``rate_hz`` with its input held."""
    scenario = config.validate(short_window(controller={"rate_hz": rate_hz}))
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


def say(line: str = "") -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main() -> None:
    say("| scenario | with compensation | without |")
    say("|---|---|---|")
    for name, data in cases().items():
        with_it, without = copy.deepcopy(data), copy.deepcopy(data)
        without["controller"]["compensation"] = False
        say(f"| {name} | {lockstep(with_it)} | {lockstep(without)} |")
    say()
    say("| the short window, compensation on | rms / max (clipped of periods) |")
    say("|---|---|")
    variants = {
        "50 Hz": {"controller": {"rate_hz": 50}},
        "200 Hz, encoders every 5 ms": {
            "controller": {"rate_hz": 200},
            "drive": {"encoder_period": 0.005},
        },
        "400 Hz, encoders every 2.5 ms": {
            "controller": {"rate_hz": 400},
            "drive": {"encoder_period": 0.0025},
        },
        "drives of lag 1 ms": {
            "controller": {"drive_lag": 0.001, "ramp_rate": 10000},
            "drive": {"velocity_time_constant": 0.001, "vel_ramp_rate": 10000},
        },
    }
    for name, sections in variants.items():
        say(f"| {name} | {lockstep(short_window(**sections))} |")
    say()
    start, middle = held_law(True), held_law(False)
    say("offline, no drives, the 100 Hz law's input held over each period, short window:")
    say(f"from the period's start {1e3 * start:.3f} mm RMS, from its middle {1e3 * middle:.3f} mm")


if __name__ == "__main__":
    main()
