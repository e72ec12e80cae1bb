"""``mecanum-hil false-alarms``: each check's margin where nothing is wrong: the scenario with
its noise over seeds, on both plants, with and without ``robot.imu`` (lockstep runs)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mecanum_hil.deploy.commands import common


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "false-alarms",
        help="each check's margin where nothing is wrong: the scenario with its noise over "
        "seeds, on both plants, with and without robot.imu (lockstep)",
    )
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument(
        "--seeds", type=common.whole(1, 1000), default=20, help="seeds of the noise and the IMU"
    )
    common.add_duration(parser)
    parser.add_argument("--json", help="also write the runs to this file")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.tools.false_alarms import format_sweep, sweep

    scenario = common.scenario(args)
    name = Path(args.config).name

    def progress(case: str) -> None:
        print(f"false-alarms {name}: {case}", file=sys.stderr)

    cases = sweep(scenario, args.seeds, None, progress)
    print(format_sweep(cases))
    rows = [
        {
            "plant": c.plant,
            "seed": c.seed,
            "imu": c.imu,
            "ended_by": c.run.ended_by,
            "stop_reason": c.run.stop_reason,
            "warnings": list(c.run.warnings),
            "margins": c.run.margins,
        }
        for c in cases
    ]
    common.write_json(args.json, rows)
    return int(any(c.run.fired for c in cases))
