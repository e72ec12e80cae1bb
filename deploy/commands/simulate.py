"""``mecanum-hil simulate``: the offline closed loop (scipy), no bus."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mecanum_hil.deploy.commands import common


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("simulate", help="offline closed loop (scipy), no bus")
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--controller", choices=("unified", "naive"), default="unified")
    parser.add_argument("--no-noise", action="store_true", help="ignore the scenario's noise")
    parser.add_argument("--viewer", choices=common.VIEWERS, default="none", help=common.VIEWER_HELP)
    common.add_duration(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.columns import TRACE_COLUMNS
    from mecanum_hil.deploy.record.figures import NOISE_FIGURE, save_noise_figure
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.deploy.record.telemetry import RECORDING, record_trace
    from mecanum_hil.deploy.tools.progress import progress_bar
    from mecanum_hil.deploy.tools.simulate import simulate

    scenario = common.scenario(args)
    out = RunDirectory(args.out)
    out.begin()
    with progress_bar(scenario.duration, f"simulate {Path(args.config).name}") as update:
        result = simulate(scenario, args.controller, noise=not args.no_noise, progress=update)
    title = f"{Path(args.config).stem}: {args.controller} law"
    result.write_trace_and_figure(out, title)
    save_noise_figure(TRACE_COLUMNS, result.trace, out.file(NOISE_FIGURE), title)
    telemetry = record_trace(
        out.file(RECORDING),
        scenario,
        TRACE_COLUMNS,
        result.trace,
        result.events,
        args.viewer,
        title,
    )
    result.summary["scenario"] = str(args.config)
    out.write_summary(result.summary)
    _print_summary(args.controller, scenario.settle_time, result.summary)
    written = ["trace.csv", "summary.json", "figure.png", "run.rrd"]
    if not len(result.trace):
        written.remove("figure.png")  # no row to draw
    print(f"outputs in {out.path}/: {' '.join(written)}")
    if result.summary["stop_reason"]:
        print(f"stopped: {result.summary['stop_reason']}")
    common.hold_viewer(telemetry)
    return 0 if result.summary["stop_reason"] is None else 1


def _print_summary(controller: str, settle_time: float, summary: dict[str, Any]) -> None:
    """The run's figures in one line (n/a where the run has none)."""

    def figure(key: str, scale: float, unit: str, digits: int) -> str:
        value = summary.get(key)
        return "n/a" if value is None else f"{value * scale:.{digits}f} {unit}"

    print(
        f"{controller}: rms position error {figure('rms_position_error', 1e3, 'mm', 2)} "
        f"after {settle_time:g} s, peak wheel speed "
        f"{figure('peak_wheel_speed', 1, 'rad/s', 1)}, max v2 jump "
        f"{figure('max_v2_jump', 1, 'm/s', 3)}, energy {figure('energy', 1, 'J', 0)} "
        f"(dexterous only {figure('energy_dexterous_only', 1, 'J', 0)})"
    )
