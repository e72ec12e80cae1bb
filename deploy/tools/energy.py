"""``mecanum-hil energy``: what steady motion in each direction costs, measured over the bus.

The paper exists because a Mecanum vehicle draws about twice the energy moving sideways as
forward at the same speed (its reference zhou2016experimental). This drives the scenario's
robot over the bus (lockstep, the simulated drives) at constant speed forward, diagonally,
sideways and spinning in place, and integrates the electrical power the drives report
(Get_Powers, the controller's ``energy_measured``) over a window of steady motion, per metre
travelled (per radian turned for the spin, at the yaw rate that turns the wheels as fast as
forward motion does). The motion is the unified law tracking a straight line in dexterous mode
(the orientation held), from rest: the window starts once the start is over.

Nothing here sets the ratio: it follows from the plant's parameters (docs/plant.md), and on
the kinematic plant, which has no floor, it is about 1. Each row carries the plant's own
account of the window, which says where the difference went;
deploy/tools/energy_ranges.py carries the parameters' ranges into the ratio.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from mecanum_hil.mecanum import config

SPEEDS = (0.25, 0.5, 1.0)
"""[m/s]"""
DIRECTIONS: dict[str, float | None] = {
    "forward": 0.0,
    "diagonal": 45.0,
    "sideways": 90.0,
    "spin": None,
}
"""Direction of travel in the body frame [deg]; None: turning in place."""
SETTLE = 6.0
"""[s] from rest to steady motion: the tracking error's envelope exp(-t) of these gains."""
WINDOW = 6.0
"""[s] of steady motion measured."""
GAINS = {"position_p": [2.0, 2.0], "position_d": [2.0, 2.0], "orientation": 2.0}
"""Faster than the paper's, so that the start is over sooner; the steady motion is the same."""


@dataclass(frozen=True)
class EnergyRow:
    """One case: electrical energy per metre (per radian for the spin) and mean power."""

    direction: str
    heading: float | None
    """Direction of travel in the body frame [deg]; None for the spin."""
    speed: float
    """[m/s] (the spin: the rim speed of its wheels)."""
    per_unit: float
    """[J/m], or [J/rad] for the spin."""
    power: float
    """Mean electrical power over the window [W]."""
    travelled: float
    """[m] or [rad] over the window (true pose)."""
    stop_reason: str | None
    account: dict[str, float]
    """The plant's energy account over the window (ACCOUNT_KEYS of firmware_sim/mechanics/),
    per metre (per radian) [J/m]: where the energy the drives drew went."""
    run_account: dict[str, float]
    """The plant's account over the whole run [J], its start and stop included."""


def steady_scenario(
    base: config.Scenario,
    heading: float | None,
    speed: float,
    settle: float = SETTLE,
    window: float = WINDOW,
) -> config.Scenario:
    """``base``'s robot, drives and plant, in steady motion: a line at ``speed`` [m/s] toward
    ``heading`` [deg, body frame = world at theta 0], or a spin at the yaw rate whose wheel
    speeds are forward motion's at ``speed``; ``settle`` [s] to steady motion, then ``window``
    [s] measured."""
    if heading is None:
        position = {"type": "line", "start": [0.0, 0.0], "velocity": [0.0, 0.0]}
        rate = speed / base.robot.geometry.k
        orientation: dict[str, Any] = {"type": "linear", "offset": 0.0, "rate": rate}
    else:
        angle = math.radians(heading)
        velocity = [speed * math.cos(angle), speed * math.sin(angle)]
        position = {"type": "line", "start": [0.0, 0.0], "velocity": velocity}
        orientation = {"type": "constant", "value": 0.0}
    changes = {
        "duration": settle + window + 0.5,
        "settle_time": settle,
        "initial_state": {"x": 0.0, "y": 0.0, "theta": 0.0, "v1": 0.0, "v2": 0.0},
        "trajectory": {"position": position, "orientation": orientation},
        **{f"gains.{key}": value for key, value in GAINS.items()},
        "sigma": {"initial": 1, "switches": []},
        "noise": None,
        "faults": None,
        "bus.interface": "virtual",
        "operator.enabled": False,
        "drive.powers_period": base.drive.powers_period or 0.05,
    }
    return config.override(base, changes, "energy")


def run_case(
    scenario: config.Scenario, direction: str, heading: float | None, speed: float
) -> EnergyRow:
    """Run one case (a :func:`steady_scenario` at ``speed``) in lockstep, measure its window
    (from the scenario's settle_time to its duration's last 0.5 s)."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    run = InProcessRun(scenario, None, noise=False, operator=False)
    controller, plant = run.controller, run.firmware.plant
    settle, end = scenario.settle_time, scenario.duration - 0.5
    try:
        while controller.tau < settle and not run.finished:
            run.step()
        energy_0, pose_0, account_0 = _energy(run), plant.pose, plant.account()
        while controller.tau < end and not run.finished:
            run.step()
        energy_1, pose_1, account_1 = _energy(run), plant.pose, plant.account()
        elapsed = controller.tau - settle
    finally:
        summary = run.run()  # to its end: the stop, on the wire
    if heading is None:
        travelled = abs(pose_1[2] - pose_0[2])
    else:
        travelled = math.hypot(pose_1[0] - pose_0[0], pose_1[1] - pose_0[1])
    drawn = energy_1 - energy_0
    per = 1.0 / travelled if travelled > 0 else math.nan
    return EnergyRow(
        direction,
        heading,
        speed,
        drawn * per,
        drawn / elapsed if elapsed > 0 else math.nan,
        travelled,
        summary["stop_reason"],
        {key: (account_1[key] - account_0[key]) * per for key in account_1},
        plant.account(),
    )


def _energy(run: Any) -> float:
    """What the controller has integrated of the drives' Get_Powers so far [J]."""
    measured = run.controller.measured_energy
    if measured is None:
        raise config.ConfigError("energy: the drives report no power (drive.powers_period)")
    return float(measured)


def energy_table(
    base: config.Scenario,
    speeds: Sequence[float] = SPEEDS,
    directions: dict[str, float | None] | None = None,
    progress: Callable[[str], None] | None = None,
    settle: float = SETTLE,
    window: float = WINDOW,
) -> list[EnergyRow]:
    """Every direction at every speed (``settle`` and ``window``: :func:`steady_scenario`)."""
    rows = []
    for speed in speeds:
        for direction, heading in (directions or DIRECTIONS).items():
            if progress is not None:
                progress(f"{direction} at {speed} m/s")
            scenario = steady_scenario(base, heading, speed, settle, window)
            rows.append(run_case(scenario, direction, heading, speed))
    return rows


def ratios(rows: Sequence[EnergyRow]) -> dict[float, float]:
    """Sideways over forward energy per metre, at each speed both were measured at."""
    by = {(r.direction, r.speed): r.per_unit for r in rows}
    return {
        speed: by[("sideways", speed)] / by[("forward", speed)]
        for direction, speed in by
        if direction == "forward" and ("sideways", speed) in by
    }


def format_table(rows: Sequence[EnergyRow]) -> str:
    """The markdown table: direction x speed, J/m (J/rad), mean power, the ratio."""
    ratio = ratios(rows)
    lines = [
        "| direction | speed [m/s] | energy | mean power [W] | sideways / forward |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        unit = "J/rad" if row.heading is None else "J/m"
        share = f"{ratio[row.speed]:.2f}" if row.direction == "sideways" else ""
        stop = f" (stopped: {row.stop_reason})" if row.stop_reason else ""
        lines.append(
            f"| {row.direction} | {row.speed:g} | {row.per_unit:.2f} {unit}{stop} | "
            f"{row.power:.2f} | {share} |"
        )
    return "\n".join(lines)


def as_json(rows: Sequence[EnergyRow]) -> dict[str, Any]:
    return {
        "rows": [asdict(row) for row in rows],
        "sideways_over_forward": {str(k): v for k, v in ratios(rows).items()},
    }


FIGURE_HEADINGS = tuple(range(0, 181, 15))
"""[deg] the directions of the figure: forward to backward through sideways."""


def direction_sweep(
    base: config.Scenario,
    speeds: Sequence[float] = SPEEDS,
    headings: Sequence[float] = FIGURE_HEADINGS,
    progress: Callable[[str], None] | None = None,
) -> list[EnergyRow]:
    """Energy per metre against the direction of travel, at each speed."""
    directions: dict[str, float | None] = {f"{h:g} deg": float(h) for h in headings}
    return energy_table(base, speeds, directions, progress)


def direction_figure(rows: Sequence[EnergyRow], path: Any, title: str = "") -> Any:
    """Electrical power and energy per metre against the direction of travel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (power_axes, energy_axes) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for speed in sorted({row.speed for row in rows}):
        line = sorted((r.heading, r) for r in rows if r.speed == speed and r.heading is not None)
        headings = [h for h, _ in line]
        power_axes.plot(headings, [r.power for _, r in line], "o-", label=f"{speed:g} m/s")
        energy_axes.plot(headings, [r.per_unit for _, r in line], "o-", label=f"{speed:g} m/s")
    for axes, label in ((power_axes, "mean power [W]"), (energy_axes, "energy [J/m]")):
        axes.set_xlabel("direction of travel, body frame [deg] (0 forward, 90 sideways)")
        axes.set_ylabel(label)
        axes.set_xticks(range(0, 181, 30))
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
        axes.set_ylim(bottom=0)
    if title:
        figure.suptitle(title, x=0.02, ha="left")
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
