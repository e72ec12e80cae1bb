"""``mecanum-hil controller``: the controller node alone, in real time, on a bus the drives
are on (or one side of ``run --processes``)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from mecanum_hil.deploy.commands import common


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "controller",
        parents=[common.node_options()],
        help="the controller node alone, in real time",
    )
    parser.add_argument("--out", default="runs/controller", help="output directory")
    parser.add_argument(
        "--operator-port", type=common.port, default=None, help="override operator.port"
    )
    common.add_duration(parser)
    parser.add_argument(
        "--lean",
        action="store_true",
        help="no run.rrd and no figure.png (rerun and matplotlib stay unloaded: a small "
        "computer starts and ends sooner; mecanum-hil plot DIR draws the figure later)",
    )
    parser.add_argument("--ros", action="store_true", help=common.ROS_HELP)
    parser.add_argument("--part-of-run", action="store_true", help=argparse.SUPPRESS)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.deploy.runs.nodes import ControllerOptions, RealtimeController

    scenario = common.ros_scenario(args, common.scenario(args))
    common.check_operator_port(scenario, args.operator_port)
    out = RunDirectory(args.out)
    out.begin()
    options = ControllerOptions(
        args.interface or scenario.bus.interface,
        args.channel or scenario.bus.channel,
        args.start_at,
        args.operator_port,
        announce=common.announce,
        # One side of run --processes: that run logs the bus and records the merged trace.
        recording=not args.part_of_run and not args.lean,
        bus_log=not args.part_of_run,
        run_summary=not args.part_of_run,
        figures=not args.lean,
        ros=args.ros,
    )
    summary = RealtimeController(scenario, out, options).run().as_dict()
    return _report(summary, str(out.path), part_of_run=args.part_of_run)


def _report(summary: dict[str, Any], path: str, part_of_run: bool) -> int:
    """The controller's end in a line (and its warnings, unless the run it is a part of says
    them): its exit status, 0 when it ended with every drive confirmed IDLE."""
    idle = summary["idle_confirmed"]
    confirmed = sum(1 for at in idle.values() if at is not None)
    rolling = summary.get("rolling_reason")
    if summary["stop_reason"]:  # the stop and what it left, in one line
        silent = [wheel for wheel, at in idle.items() if at is None]
        unconfirmed = f"; no IDLE heartbeat from {', '.join(silent)}" if silent else ""
        left = f"; {rolling}" if rolling else ""
        print(f"stopped: {summary['stop_reason']}{left}{unconfirmed}", file=sys.stderr)
        return 1
    if rolling and not part_of_run:  # else the run says it
        print(f"warning: {rolling}", file=sys.stderr)
    print(
        f"controller: {summary['ended_by']} after {summary['simulated']:.2f} s of the scenario, "
        f"{confirmed} of {len(idle)} drives confirmed IDLE; outputs in {path}/"
    )
    if not part_of_run:  # else the run says it
        for warning in [summary.get("limited"), *(summary.get("warnings") or [])]:
            if warning:
                print(f"warning: {warning}", file=sys.stderr)
    if summary.get("limited"):
        return 1
    return 0 if summary["all_idle"] else 1
