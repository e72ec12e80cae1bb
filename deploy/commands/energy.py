"""``mecanum-hil energy``: energy per metre of steady motion in each direction, over the bus."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from deploy.commands import common
from mecanum import config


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
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from deploy.tools.energy import SPEEDS, as_json, energy_table, format_table

    scenario = config.load(args.config)
    name = Path(args.config).name
    chosen = args.speeds or SPEEDS

    def progress(case: str) -> None:
        print(f"energy {name}: {case}", file=sys.stderr)

    rows = energy_table(scenario, chosen, progress=progress)
    print(format_table(rows))
    common.write_json(args.json, as_json(rows))
    if args.figure:
        from deploy.tools.energy import direction_figure, direction_sweep

        sweep = direction_sweep(scenario, chosen, progress=progress)
        path = direction_figure(sweep, Path(args.figure), f"{name}: steady motion over the bus")
        print(f"wrote {path}")
    return 0
