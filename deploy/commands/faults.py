"""``mecanum-hil faults``: the standard fault table of a scenario (lockstep runs), or with
``--seeds`` each fault's detection over seeds, with and without the IMU."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mecanum_hil.deploy.commands import common


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "faults", help="the standard fault table of a scenario (lockstep)"
    )
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument("--seed", type=common.whole(0), default=3, help="seed of the random faults")
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument(
        "--seeds",
        type=common.whole(1, 1000),
        default=None,
        help="the detection table instead: the drives' and the robot's faults over this many "
        "seeds with the scenario's noise, started on its path, the faults from half its "
        "duration (--duration)",
    )
    parser.add_argument(
        "--imu", choices=("no", "yes", "both"), default="both", help="with --seeds: robot.imu"
    )
    common.add_duration(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.seeds is not None:
        return detections(args)
    from mecanum_hil.deploy.tools.fault_table import fault_table, format_fault_table

    rows = fault_table(common.scenario(args), args.seed)
    print(format_fault_table(rows))
    common.write_json(args.json, rows)
    return 0


def detections(args: argparse.Namespace) -> int:
    """faults --seeds: each fault over seeds, with and without the IMU, and target 8's misses."""
    from mecanum_hil.deploy.tools.fault_table import (
        detection_table,
        format_detection_table,
        on_the_path,
        target_misses,
    )

    scenario = on_the_path(common.scenario(args))
    name = Path(args.config).name

    def progress(case: str) -> None:
        print(f"faults {name}: {case}", file=sys.stderr)

    found: dict[str, object] = {}
    for imu in {"no": (False,), "yes": (True,), "both": (False, True)}[args.imu]:
        table = detection_table(scenario, range(args.seeds), imu, progress)
        print(format_detection_table(table, imu))
        for fault, runs in table.items():
            for miss in target_misses(fault, runs):
                print(f"target missed{' (IMU)' if imu else ''}: {miss}")
        found["imu" if imu else "no_imu"] = {k: [asdict(r) for r in v] for k, v in table.items()}
    common.write_json(args.json, found)
    return 0
