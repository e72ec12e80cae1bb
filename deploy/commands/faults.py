"""``mecanum-hil faults``: the standard fault table of a scenario (lockstep runs)."""

from __future__ import annotations

import argparse
from typing import Any

from deploy.commands import common


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "faults", help="the standard fault table of a scenario (lockstep)"
    )
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument("--seed", type=common.whole(0), default=3, help="seed of the random faults")
    parser.add_argument("--json", help="also write the rows to this file")
    common.add_duration(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from deploy.tools.fault_table import fault_table, format_fault_table

    rows = fault_table(common.scenario(args), args.seed)
    print(format_fault_table(rows))
    common.write_json(args.json, rows)
    return 0
