"""``mecanum-hil compare``: two runs side by side, and their figures."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("compare", help="two runs side by side, and their figures")
    parser.add_argument("dir_a")
    parser.add_argument("dir_b")
    parser.add_argument(
        "--out", metavar="DIR", help="folder of compare-A-B.png (default: the first run's)"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.outputs import make_directory
    from mecanum_hil.deploy.tools.compare import compare_figure, load_run, table

    directories = [Path(args.dir_a), Path(args.dir_b)]
    runs = [(d.resolve().name, *load_run(d)) for d in directories]
    print(table([(name, summary) for name, summary, _, _ in runs]))
    out = make_directory(Path(args.out)) if args.out else directories[0]
    path = compare_figure(
        [(name, columns, rows) for name, _, columns, rows in runs],
        out / f"compare-{runs[0][0]}-{runs[1][0]}.png",
    )
    print(f"wrote {path}")
    return 0
