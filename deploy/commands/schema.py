"""``mecanum-hil schema``: the JSON schema of scenario (or sweep) files, or their key reference."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("schema", help="print the JSON schema of scenario files")
    parser.add_argument(
        "--markdown",
        action="store_true",
        help="the key reference (docs/scenario-reference.md) instead",
    )
    parser.add_argument("--sweep", action="store_true", help="of sweep files instead")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.mecanum import config, sweep
    from mecanum_hil.mecanum.reference import SECTIONS, SWEEP_SECTIONS, markdown_reference

    if args.markdown:
        print(markdown_reference(SWEEP_SECTIONS if args.sweep else SECTIONS), end="")
    else:
        model = sweep.Sweep if args.sweep else config.Scenario
        print(json.dumps(model.model_json_schema(), indent=2))
    return 0
