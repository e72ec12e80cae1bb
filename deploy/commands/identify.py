"""``mecanum-hil identify``: the drives' lag, dead time and ramp, measured on the bus while the
robot drives ahead and back."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from deploy.commands import common
from mecanum import config

if TYPE_CHECKING:
    import can

    from deploy.bus.buslog import BusLog


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "identify",
        parents=[common.node_options()],
        help="measure the drives' lag, dead time and ramp (the robot drives ahead and back)",
    )
    parser.add_argument("--write", metavar="FILE", help="set the controller values in FILE")
    parser.add_argument("--out", help="directory for can.log")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from deploy.tools.identify import format_estimates, identify, write_controller

    scenario = config.load(args.config)
    bus_log, tap = _bus_log(args.out)
    print(
        f"identify {Path(args.config).name}: the robot drives straight ahead and back "
        "(about 1 m each way: clear the floor, or put it on blocks)",
        file=sys.stderr,
    )

    def progress(line: str) -> None:
        print(f"identify: {line}", file=sys.stderr)

    try:
        result = identify(scenario, args.interface, args.channel, tap, progress=progress)
    finally:
        if bus_log is not None:
            bus_log.close()
    if bus_log is not None and bus_log.error is not None:
        print(f"mecanum-hil: cannot write {bus_log.error}", file=sys.stderr)
    print(format_estimates(result, scenario))
    if args.write and result.unconverged:
        print(f"not written into {args.write}: the fit did not converge", file=sys.stderr)
    elif args.write:
        write_controller(Path(args.write), result.controller_values())
        print(f"wrote the controller values into {args.write}")
    return 0 if result.confirmed_idle and not result.unconverged else 1


def _bus_log(
    out: str | None,
) -> tuple[BusLog | None, Callable[[can.BusABC], can.BusABC] | None]:
    """--out: the can.log of the bus and the tap that writes every frame into it."""
    if not out:
        return None, None
    from deploy.bus.buses import TappedBus
    from deploy.bus.buslog import CAN_LOG, BusLog
    from deploy.record.outputs import make_directory

    log = BusLog(make_directory(Path(out)) / CAN_LOG)

    def tap(bus: can.BusABC) -> can.BusABC:
        return TappedBus(bus, on_send=lambda m: log.record(m, rx=False), on_recv=log.record)

    return log, tap
