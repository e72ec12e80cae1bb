"""``mecanum-hil energy``: energy per metre of steady motion in each direction, over the bus."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_hil.deploy.commands import common

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config


def speeds(text: str) -> tuple[float, ...]:
    """--speeds: positive numbers separated by commas."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: numbers separated by commas") from None
    if not values or min(values) <= 0 or not all(math.isfinite(s) for s in values):
        raise argparse.ArgumentTypeError(f"{text!r}: speeds must be finite and > 0")
    return values


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "energy",
        help="energy per metre of steady motion forward, diagonally, sideways and spinning",
    )
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument(
        "--speeds", type=speeds, default=None, metavar="V,V,...", help="[m/s] (0.25,0.5,1.0)"
    )
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument(
        "--figure",
        metavar="FILE",
        help="also draw power and energy per metre against the direction of travel (0 to 180 "
        "deg in 15 deg steps: 13 runs a speed more)",
    )
    parser.add_argument(
        "--ranges",
        action="store_true",
        help="also the ratio and the saving over the parameters' ranges (each parameter at "
        "each end: minutes)",
    )
    parser.add_argument(
        "--workers", type=common.whole(1, 64), default=1, help="processes for --ranges (default 1)"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.tools.energy import SPEEDS, as_json, energy_table, format_table
    from mecanum_hil.deploy.tools.saving import saving
    from mecanum_hil.mecanum import config

    scenario = config.load(args.config)
    name = Path(args.config).name
    chosen = args.speeds or SPEEDS

    def progress(case: str) -> None:
        print(f"energy {name}: {case}", file=sys.stderr)

    rows = energy_table(scenario, chosen, progress=progress)
    print(format_table(rows))
    result = as_json(rows)
    progress("the modes' saving (the schedule against the run held dexterous)")
    result["saving"] = saving_line(saving(scenario), name)
    print(result["saving"])
    if args.ranges:
        result["ranges"] = _ranges(scenario, rows, args.workers, progress)
    common.write_json(args.json, result)
    if args.figure:
        from mecanum_hil.deploy.tools.energy import direction_figure, direction_sweep

        sweep = direction_sweep(scenario, chosen, progress=progress)
        path = direction_figure(sweep, Path(args.figure), f"{name}: steady motion over the bus")
        print(f"wrote {path}")
    return 0


def _ranges(scenario: config.Scenario, rows: Any, workers: int, progress: Any) -> dict[str, str]:
    """--ranges: the ratio at each speed and the modes' saving over the parameters' ranges."""
    from mecanum_hil.deploy.tools.energy import ratios
    from mecanum_hil.deploy.tools.energy_ranges import ratio_spreads, saving_spread

    progress(f"over the parameters' ranges ({workers} workers)")
    spreads = ratio_spreads(scenario, sorted(ratios(rows)), workers)
    ranges = {s.name: s.text() for s in spreads}
    for spread in spreads:
        print(f"sideways / forward at {spread.name}: {spread.text()}")
    ranges["saving"] = saving_spread(scenario, workers).text(1, 100.0, " %")
    print(f"the modes' saving: {ranges['saving']}")
    return ranges


def saving_line(result: Any, name: str) -> str:
    """One line of a Saving (deploy/tools/saving.py)."""
    if not result.reported:
        return f"the modes' saving on {name}: not reported (the held-dexterous run left the path)"
    span = "the whole run" if result.whole else f"{result.start:.1f} to {result.end:.1f} s"
    return (
        f"the modes' saving on {name}: {100 * result.share:.1f} % ({result.scheduled:.0f} J "
        f"against {result.held:.0f} J held dexterous, over {span}; the paths "
        f"{1e3 * result.apart:.1f} mm RMS apart)"
    )
