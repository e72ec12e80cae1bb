"""``mecanum-hil plot``: figure.png (and the noise figure) redrawn from a run's trace.csv."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mecanum_hil.mecanum.errors import ConfigError


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("plot", help="redraw figure.png from a run's trace.csv")
    parser.add_argument("dir")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure
    from mecanum_hil.deploy.record.outputs import FIGURE, TRACE, read_trace

    directory = Path(args.dir)
    trace_path = directory / TRACE
    if not trace_path.is_file():
        raise ConfigError(f"{directory}: no {TRACE} to plot")
    columns, rows = read_trace(trace_path)
    path = save_paper_figure(columns, rows, directory / FIGURE, directory.name)
    if path is None:
        raise ConfigError(f"{trace_path}: no rows to plot")
    print(f"wrote {path}")
    noise_path = save_noise_figure(columns, rows, directory / NOISE_FIGURE, directory.name)
    if noise_path is not None:
        print(f"wrote {noise_path}")
    return 0
