"""``mecanum-hil check``: validate a scenario and print it resolved (or some of its values)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from mecanum_hil.deploy.commands import common
from mecanum_hil.mecanum.errors import ConfigError


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("check", help="validate a scenario and print it resolved")
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument(
        "--get",
        metavar="KEY.PATH",
        action="append",
        help="print one resolved value as JSON (for scripts); repeated: one a line, in order",
    )
    parser.add_argument("--raw", action="store_true", help="with --get: strings without quotes")
    common.add_duration(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.controller.feasibility import check

    scenario = common.scenario(args)
    for line in check(scenario, Path(args.config).name):
        print(f"warning: {line}", file=sys.stderr)
    resolved = scenario.model_dump(mode="json")
    if not args.get:
        print(json.dumps(resolved, indent=2))
        return 0
    for path in args.get:
        value = value_at(resolved, path)
        print(value if args.raw and isinstance(value, str) else json.dumps(value))
    return 0


def value_at(resolved: dict[str, Any], path: str) -> object:
    """The value at the dotted ``path`` of the resolved scenario, or a ConfigError."""
    value: object = resolved
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise ConfigError(f"--get {path}: no such key")
        value = value[key]
    return value
