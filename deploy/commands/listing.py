"""``mecanum-hil list``: the built-in scenarios and sweeps, by name, and where their files are."""

from __future__ import annotations

import argparse
from typing import Any

from mecanum_hil.mecanum import catalog


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "list", help="the built-in scenarios and sweeps, by name (any CONFIG or SWEEP argument)"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    kinds: tuple[tuple[catalog.Kind, str], ...] = (("scenario", "scenarios"), ("sweep", "sweeps"))
    for kind, heading in kinds:
        found = catalog.builtins(kind)
        width = max(len(b.name) for b in found)
        print(f"{heading} ({catalog.USAGE[kind]}):")
        for builtin in found:
            print(f"  {builtin.name:<{width}}  {builtin.description}")
    print(f"dbc: {catalog.DBC}, the project's DBC of CAN Simple 0.6")
    print(f"files in {catalog.directory()}/; mecanum-hil copy NAME writes one out to edit")
    return 0
