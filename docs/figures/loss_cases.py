"""The README's table of the losses identified: ``identify --energy`` against simulated robots
whose losses it was not told, and what the scenario it writes predicts.

    .venv/bin/python docs/generate.py identify-energy

The identifier is told config/circle.yaml's robot (the literature's losses) and runs its default
experiment (``identification``) in lockstep against the same robot with other losses; the
scenario it writes and the true robot are then measured alike by ``mecanum-hil energy``'s
steady motion (deploy/tools/energy.py) forward and sideways.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT))

from docs.blocks import Block  # noqa: E402
from mecanum_hil.mecanum import config  # noqa: E402

SETS: dict[str, tuple[dict[str, float], dict[str, float]]] = {
    "Coulomb x0.5, bearing x2": ({"coulomb_friction": 0.015}, {"roller_bearing_friction": 0.30}),
    "Coulomb x2, bearing x0.5": ({"coulomb_friction": 0.06}, {"roller_bearing_friction": 0.075}),
    "viscous x2, rolling x1.5, bearing x1.5": (
        {"viscous_friction": 2e-4},
        {"rolling_resistance": 0.015, "roller_bearing_friction": 0.225},
    ),
    "viscous x0.5, Coulomb x1.5, rolling x0.5": (
        {"viscous_friction": 5e-5, "coulomb_friction": 0.045},
        {"rolling_resistance": 0.005},
    ),
}
"""The simulated robots: circle.yaml's with these drive and plant keys."""
SPEEDS = (0.25, 0.5, 1.0)
BOTH: dict[str, float | None] = {"forward": 0.0, "sideways": 90.0}


def true_parameters(robot: config.Scenario) -> dict[str, float]:
    from mecanum_hil.deploy.tools.losses import true_bearing

    return {
        "viscous_friction": robot.drive.viscous_friction,
        "coulomb_friction": robot.drive.coulomb_friction,
        "rolling_resistance": robot.plant.rolling_resistance,
        "roller_bearing": true_bearing(robot.plant),
    }


def loss_tables() -> str:
    """The recovered parameters against the true ones, and the energy the written scenario
    predicts against the true robot's, for each set."""
    from mecanum_hil.deploy.tools.energy import energy_table, ratios
    from mecanum_hil.deploy.tools.identify_energy import (
        identify_energy,
        write_scenario,
        written_values,
    )
    from mecanum_hil.deploy.tools.losses import UNITS

    source = ROOT / "config" / "circle.yaml"
    told = config.load(source)
    parameters = [
        "| robot | parameter | true | recovered | 95 % interval | error |",
        "|---|---|---|---|---|---|",
    ]
    energy = [
        "| robot | speed [m/s] | forward true / predicted [J/m] | sideways true / predicted "
        "[J/m] | sideways / forward true / predicted |",
        "|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as folder:
        for name, (drive, plant) in SETS.items():
            robot = told.model_copy(
                update={
                    "drive": told.drive.model_copy(update=drive),
                    "plant": told.plant.model_copy(update=plant),
                }
            )
            result = identify_energy(told, simulated=robot).fit
            truth = true_parameters(robot)
            for key, estimate in result.estimates.items():
                assert estimate is not None
                error = 100 * (estimate.value / truth[key] - 1)
                parameters.append(
                    f"| {name} | `{key}` [{UNITS[key]}] | {truth[key]:.4g} | {estimate.value:.4g} "
                    f"| +/- {estimate.half_width:.1g} | {error:+.2f} % |"
                )
            out = Path(folder) / "fitted.yaml"
            write_scenario(source, out, written_values(result, told))
            predicted = config.load(out)
            rows = [energy_table(s, SPEEDS, BOTH) for s in (robot, predicted)]
            by = [{(r.direction, r.speed): r.per_unit for r in table} for table in rows]
            ratio = [ratios(table) for table in rows]
            for speed in SPEEDS:
                cells = []
                for direction in BOTH:
                    a, b = by[0][(direction, speed)], by[1][(direction, speed)]
                    cells.append(f"{a:.2f} / {b:.2f} ({100 * (b / a - 1):+.2f} %)")
                a, b = ratio[0][speed], ratio[1][speed]
                cells.append(f"{a:.3f} / {b:.3f} ({100 * (b / a - 1):+.2f} %)")
                energy.append(f"| {name} | {speed:g} | " + " | ".join(cells) + " |")
    return "\n".join(parameters) + "\n\n" + "\n".join(energy) + "\n"


def _campaign(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    return loss_tables(), []


BLOCKS = [
    Block(
        "identify-energy",
        "identify --energy against robots it was not told",
        campaign=_campaign,
        cheap=False,
    ),
]


if __name__ == "__main__":
    sys.stdout.write(loss_tables())
