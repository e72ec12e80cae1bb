"""The tables of the simulated robot (docs/plant.md): its parameters with their ranges, tracking
on both plants, the modes' saving on the same path, the noise on the dynamic plant, the energy
account, the energy of steady motion in each direction, and the ratio and the saving over the
parameters' ranges.

    .venv/bin/python docs/figures/plant_cases.py     # prints the tracking, saving, noise tables
    .venv/bin/python docs/generate.py plant-tracking plant-saving plant-noise energy-account
    .venv/bin/python docs/generate.py energy-direction

Lockstep runs of the shipped paper scenarios (config/circle.yaml, config/line.yaml): on the
dynamic plant as shipped (with what identify measured on it) and on the kinematic plant (with
its lag, J / vel_gain); the paper's sigma schedule against the same run held dexterous,
compared where both drove the same path (deploy/tools/saving.py); the paper's noise in both
readings. Prints markdown tables.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT))

from docs.blocks import Block  # noqa: E402
from mecanum_hil.deploy.runs.lockstep import InProcessRun  # noqa: E402
from mecanum_hil.firmware_sim.mechanics.kinematic import lumped_inertia  # noqa: E402
from mecanum_hil.mecanum import config  # noqa: E402

SCENARIOS = ("circle", "line")


def shipped(name: str) -> dict[str, Any]:
    return config.load(ROOT / "config" / f"{name}.yaml").model_dump(mode="json")


def on_plant(data: dict[str, Any], model: str) -> dict[str, Any]:
    """``data`` on ``model``; the kinematic plant compensated with its own lag."""
    data = {**data, "plant": {**data["plant"], "model": model}}
    if model == "kinematic":
        scenario = config.validate(data)
        lag = 2 * math.pi * lumped_inertia(scenario) / scenario.drive.vel_gain
        data["controller"] = {**data["controller"], "drive_lag": round(lag, 4)}
    return data


def lockstep(data: dict[str, Any], noise: bool = False) -> dict[str, Any]:
    run = InProcessRun(config.validate(data), None, noise=noise, operator=False)
    return run.run()


def mm(value: float | None) -> str:
    return "n/a" if value is None else f"{1e3 * value:.2f}"


def tracking_table() -> str:
    lines = [
        "| scenario | plant | rms / max [mm] | odometry drift, max [mm] | peak slip [mm/s] "
        "| clipped |",
        "|---|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for model in ("dynamic", "kinematic"):
            data = {**on_plant(shipped(name), model), "noise": None}
            s = lockstep(data)
            drift = (s["odometry_drift"] or {}).get("max")
            lines.append(
                f"| `config/{name}.yaml` | {model} | {mm(s['rms_position_error'])} / "
                f"{mm(s['max_position_error'])} | {mm(drift)} | {mm(s['peak_slip'])} | "
                f"{s['clipped_commands']} |"
            )
    return "\n".join(lines)


def saving_table() -> str:
    """The modes' saving on the same path (deploy/tools/saving.py)."""
    from mecanum_hil.deploy.tools.saving import saving

    lines = [
        "| scenario | compared over | the schedule [J] | held dexterous [J] "
        "| paths apart, RMS [mm] | saving |",
        "|---|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        s = saving(config.load(ROOT / "config" / f"{name}.yaml"))
        stopped = (
            f"; held dexterous, the slip guard stopped it ({s.held_stop.split(':')[0]}): "
            "run again with `slip_limit: null`"
            if s.held_stop
            else ""
        )
        if not s.reported:
            lines.append(
                f"| `config/{name}.yaml` | no span of half the run on the same path{stopped} "
                "| | | | not reported |"
            )
            continue
        span = "the whole run" if s.whole else f"{s.start:.1f} to {s.end:.1f} s"
        lines.append(
            f"| `config/{name}.yaml` | {span}{stopped} | {s.scheduled:.0f} | {s.held:.0f} | "
            f"{1e3 * s.apart:.2f} | {100 * s.share:.1f} % |"
        )
    return "\n".join(lines)


RANGE_SPEED = 0.5
"""[m/s] the ratio's range in the README (``mecanum-hil energy --ranges``: every speed)."""


def _range_line(label: str, spread: Any, digits: int, scale: float, unit: str) -> str:
    deciding = ", ".join(
        f"`{key}` {scale * moved:+.{digits}f}{unit}" for key, moved in spread.deciding()
    )
    return (
        f"| {label} | {scale * spread.nominal:.{digits}f}{unit} | "
        f"{scale * spread.low:.{digits}f} to {scale * spread.high:.{digits}f}{unit} | "
        f"{deciding} |"
    )


RANGE_HEADER = (
    "| figure | nominal | range | decided by (high end minus low end) |\n|---|---|---|---|\n"
)


def ratio_ranges(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    """The ratio at RANGE_SPEED at the nominal parameters and over their ranges."""
    from mecanum_hil.deploy.tools.energy_ranges import ratio_spreads

    scenario = config.load(ROOT / "config" / "circle.yaml")
    lines = [
        _range_line(f"sideways / forward at {s.name}", s, 2, 1.0, "")
        for s in ratio_spreads(scenario, [RANGE_SPEED], workers)
    ]
    return RANGE_HEADER + "\n".join(lines) + "\n", []


def saving_ranges(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    """The circle's saving at the nominal parameters and over their ranges."""
    from mecanum_hil.deploy.tools.energy_ranges import saving_spread

    spread = saving_spread(config.load(ROOT / "config" / "circle.yaml"), workers)
    line = _range_line("the modes' saving, `config/circle.yaml`", spread, 1, 100.0, " %")
    return RANGE_HEADER + line + "\n", []


def parameters_table(outcomes: Any) -> str:
    from mecanum_hil.mecanum.robot_parameters import table

    return table() + "\n"


def noise_table() -> str:
    lines = [
        "| scenario | reading | rms / max [mm] | measured energy [J] | stop |",
        "|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for reading in ("sampled", "continuous"):
            data = shipped(name)
            data["noise"] = {**data["noise"], "model": reading}
            s = lockstep(data, noise=True)
            lines.append(
                f"| `config/{name}.yaml` | {reading} | {mm(s['rms_position_error'])} / "
                f"{mm(s['max_position_error'])} | {s['energy_measured']:.0f} | "
                f"{s['stop_reason'] or 'none'} |"
            )
    return "\n".join(lines)


def account_table() -> str:
    """Simulation 1's energy account on the dynamic plant, the drives' Get_Powers beside it."""
    lines = [
        "| `config/circle.yaml`, lockstep | drawn by the drives [J] | residual [J] "
        "| integrated from Get_Powers [J] | against the account |",
        "|---|---|---|---|---|",
    ]
    for noise in (True, False):
        s = lockstep(shipped("circle"), noise=noise)
        account, measured = s["energy_account"], s["energy_measured"]
        lines.append(
            f"| {'as shipped (its noise)' if noise else '`--no-noise`'} | "
            f"{account['electrical']:.0f} | {account['residual']:.2f} | {measured:.0f} | "
            f"{100 * (measured / account['electrical'] - 1):+.2f} % |"
        )
    return "\n".join(lines)


def energy_direction(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    """``mecanum-hil energy config/circle.yaml``'s table; its figure against the direction."""
    from mecanum_hil.deploy.tools.energy import (
        SPEEDS,
        direction_figure,
        direction_sweep,
        energy_table,
        format_table,
    )

    scenario = config.load(ROOT / "config" / "circle.yaml")
    table = format_table(energy_table(scenario, SPEEDS)) + "\n"
    if figures is None:
        return table, []
    rows = direction_sweep(scenario, SPEEDS)
    direction_figure(
        rows, figures / "energy-direction.png", "circle.yaml: steady motion over the bus"
    )
    return table, ["energy-direction.png"]


def _alone(table: Any) -> Any:
    """A table function as a block that runs itself (lockstep runs, in this process)."""

    def run(workers: int, figures: Path | None) -> tuple[str, list[str]]:
        return table() + "\n", []

    return run


BLOCKS = [
    Block(
        "plant-parameters",
        "the default robot's parameters, their ranges and sources",
        table=parameters_table,
    ),
    Block(
        "energy-ranges",
        "the sideways/forward ratio over the parameters' ranges",
        campaign=ratio_ranges,
        cheap=False,
    ),
    Block(
        "saving-ranges",
        "the modes' saving over the parameters' ranges",
        campaign=saving_ranges,
        cheap=False,
    ),
    Block(
        "plant-tracking",
        "the shipped scenarios on both plants",
        campaign=_alone(tracking_table),
        cheap=False,
    ),
    Block(
        "plant-saving",
        "the modes' saving, measured by the drives",
        campaign=_alone(saving_table),
        cheap=False,
    ),
    Block(
        "plant-noise",
        "the paper's noise on the dynamic plant",
        campaign=_alone(noise_table),
        cheap=False,
    ),
    Block(
        "energy-account",
        "the dynamic plant's energy account, and what the drives reported",
        campaign=_alone(account_table),
        cheap=False,
    ),
    Block(
        "energy-direction",
        "steady motion in each direction, energy from the drives",
        campaign=energy_direction,
        cheap=False,
        figures=("energy-direction.png",),
    ),
]


def main() -> None:
    for table in (tracking_table(), saving_table(), noise_table()):
        sys.stdout.write(table + "\n\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
