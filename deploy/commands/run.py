"""``mecanum-hil run``: the controller and the firmware simulator over a CAN bus, in lockstep,
in real time, as separate processes or behind a simulated SLCAN adapter."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from mecanum_hil.deploy.commands import common
from mecanum_hil.mecanum.errors import ConfigError

if TYPE_CHECKING:
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.mecanum import config


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("run", help="controller + firmware simulator over a CAN bus")
    parser.add_argument("config", help=common.CONFIG_HELP)
    parser.add_argument("--out", required=True, help="output directory")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="pace by the wall clock")
    mode.add_argument(
        "--processes", action="store_true", help="controller and firmware as separate processes"
    )
    mode.add_argument(
        "--slcan",
        action="store_true",
        help="real time, the drives behind a simulated SLCAN adapter in their own process",
    )
    parser.add_argument("--no-noise", action="store_true", help="ignore the scenario's noise")
    parser.add_argument("--viewer", choices=common.VIEWERS, default="none", help=common.VIEWER_HELP)
    parser.add_argument(
        "--operator-port", type=common.port, default=None, help="override operator.port"
    )
    common.add_duration(parser)
    parser.add_argument("--ros", action="store_true", help=common.ROS_HELP)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.outputs import RunDirectory

    scenario = common.ros_scenario(args, common.scenario(args))
    if (args.processes or args.realtime) and args.viewer != "none":
        raise ConfigError(
            f"--viewer {args.viewer}: live viewing is for lockstep runs; a real-time run writes "
            "run.rrd when it ends (open it with rerun)"
        )
    # A busy operator port refuses the run before it makes anything; a --slcan run's controller
    # takes a free port unless given one, a --processes run's always does.
    if not args.processes:
        common.check_operator_port(
            scenario, 0 if args.slcan and args.operator_port is None else args.operator_port
        )
    out = RunDirectory(args.out)
    out.begin()
    telemetry = None
    if args.processes or args.realtime or args.slcan:
        summary = _separate(args, scenario, out)
    else:
        summary, telemetry = _lockstep(args, scenario, out)
    print_summary(summary, out.path)
    common.hold_viewer(telemetry)
    return 0 if summary.get("stop_reason") is None and not summary.get("limited") else 1


def _separate(
    args: argparse.Namespace, scenario: config.Scenario, out: RunDirectory
) -> dict[str, Any]:
    """A run whose drives are another process's or paced by the wall clock: its summary."""
    if args.processes:
        from mecanum_hil.deploy.runs.separate import ProcessesOptions, run_processes

        return run_processes(scenario, out, ProcessesOptions(noise=not args.no_noise, ros=args.ros))
    from mecanum_hil.deploy.runs.separate import RealtimeOptions

    if args.realtime:
        from mecanum_hil.deploy.runs.separate import run_realtime

        options = RealtimeOptions(
            noise=not args.no_noise,
            operator_port=args.operator_port,
            announce=common.announce,
            ros=args.ros,
        )
        return run_realtime(scenario, out, options)
    from mecanum_hil.deploy.runs.slcan import run_slcan

    port = 0 if args.operator_port is None else args.operator_port
    return run_slcan(scenario, out, RealtimeOptions(not args.no_noise, port, ros=args.ros))


def _lockstep(
    args: argparse.Namespace, scenario: config.Scenario, out: RunDirectory
) -> tuple[dict[str, Any], Any]:
    """The run in one process on simulated time: its summary and its live telemetry."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun
    from mecanum_hil.deploy.tools.progress import progress_bar

    run = InProcessRun(
        scenario,
        out,
        noise=not args.no_noise,
        operator_port=args.operator_port,
        viewer=args.viewer,
        ros=args.ros,
    )
    telemetry = run.telemetry
    if run.operator_url:
        print(f"operator channel on {run.operator_url}", file=sys.stderr)
    if telemetry is not None and telemetry.url:
        print(f"viewer at {telemetry.url}", file=sys.stderr)
    with progress_bar(scenario.duration, f"run {Path(args.config).name}") as update:
        summary = run.run(progress=update)
    return summary, telemetry


def print_summary(summary: dict[str, object], path: Path) -> None:
    """A run's end: its figures in one line, how it stopped, its warnings and its outputs."""
    rms = summary.get("rms_position_error")
    rms_text = "n/a" if rms is None else f"{float(rms) * 1000:.1f} mm"  # type: ignore[arg-type]
    print(
        f"{summary['mode']}: {summary['duration']:.2f} s simulated in {summary['wall_time']:.2f} s "
        f"({summary['realtime_factor']:.1f}x), rms position error (true pose) {rms_text}, "
        f"frames tx {summary['frames_tx']}, bus load {100 * float(summary['bus_load']):.1f} %"  # type: ignore[arg-type]
    )
    rolling = summary.get("rolling_reason")
    if summary.get("stop_reason"):  # the stop and what it left, in one line
        print(f"stopped: {summary['stop_reason']}" + (f"; {rolling}" if rolling else ""))
    else:
        if summary.get("limited"):
            print(f"warning: {summary['limited']}", file=sys.stderr)
        if rolling:
            print(f"warning: {rolling}", file=sys.stderr)
    for warning in cast("list[str]", summary.get("warnings") or []):
        print(f"warning: {warning}", file=sys.stderr)
    print(f"outputs in {path}/: trace.csv summary.json can.log figure.png run.rrd")
