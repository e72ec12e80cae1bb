"""``mecanum-hil copy``: a built-in scenario, sweep or the DBC written out to edit."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mecanum_hil.mecanum import catalog
from mecanum_hil.mecanum.errors import ConfigError


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "copy", help="write a built-in scenario, sweep or the DBC out to edit"
    )
    parser.add_argument("name", help="a name of mecanum-hil list, or dbc")
    parser.add_argument("dest", nargs="?", default=".", help="file or folder (default: here)")
    parser.add_argument("--force", action="store_true", help="replace an existing file")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    builtin = None
    if args.name in ("dbc", catalog.DBC, Path(catalog.DBC).stem):
        source = catalog.dbc_path()
    else:
        builtin = catalog.find(args.name.removesuffix(catalog.SUFFIX))
        if builtin is None:
            names = ", ".join(b.name for b in catalog.builtins())
            raise ConfigError(f"{args.name}: no built-in of that name ({names}, dbc)")
        source = builtin.path
    target = Path(args.dest)
    if target.is_dir():
        target = target / source.name
    if target.exists() and not args.force:
        raise ConfigError(f"{target}: exists (--force replaces it)")
    target.write_bytes(source.read_bytes())
    print(f"wrote {target}")
    if builtin is not None:
        print(f"edit it, then: {catalog.USAGE[builtin.kind].replace('NAME', str(target))}")
    return 0
