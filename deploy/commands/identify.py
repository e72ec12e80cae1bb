"""``mecanum-hil identify``: the drives' lag, dead time and ramp, measured on the bus while the
robot drives ahead and back."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_hil.deploy.commands import common
from mecanum_hil.mecanum.errors import ConfigError

if TYPE_CHECKING:
    import can

    from mecanum_hil.deploy.bus.buslog import BusLog
    from mecanum_hil.mecanum import config


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "identify",
        parents=[common.node_options()],
        help="measure the drives' lag, dead time and ramp (the robot drives ahead and back)",
    )
    parser.add_argument(
        "--write",
        metavar="FILE",
        help="set the controller values in FILE; with --energy: write the scenario with the "
        "fitted losses and the energy proxy to FILE",
    )
    parser.add_argument(
        "--energy",
        action="store_true",
        help="identify the losses instead (steady motion within identification.area, and the "
        "wheels free on a stand first): their parameters, intervals and the energy proxy",
    )
    parser.add_argument("--out", help="directory for can.log")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.tools.identify import format_estimates, identify, write_controller
    from mecanum_hil.mecanum import config

    scenario = config.load(args.config)
    bus_log, tap = _bus_log(args.out)
    if args.energy:
        try:
            return _identify_energy(args, scenario, tap)
        finally:
            if bus_log is not None:
                bus_log.close()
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


def _identify_energy(args: argparse.Namespace, scenario: config.Scenario, tap: Any) -> int:
    """identify --energy: the losses' experiment, its fit and (--write) the scenario it gives."""
    from mecanum_hil.deploy.tools.identify_energy import (
        format_fit,
        identify_energy,
        write_scenario,
        written_values,
    )

    length, width = scenario.identification.area
    print(
        f"identify --energy {Path(args.config).name}: the robot drives forward, sideways, "
        f"diagonally and spins, each both ways, within {length:g} x {width:g} m centred on "
        "where it stands (clear that floor)",
        file=sys.stderr,
    )

    def between(on_stand: bool) -> None:
        where = "on its stand, the wheels free" if on_stand else "on the floor"
        try:
            input(f"identify --energy: put the robot {where}, then press Enter ")
        except EOFError:
            raise ConfigError(
                f"identify --energy: no operator to put the robot {where} (stdin closed)"
            ) from None

    def progress(line: str) -> None:
        print(f"identify --energy: {line}", file=sys.stderr)

    result = identify_energy(
        scenario, args.interface, args.channel, tap, between=between, progress=progress
    )
    print(format_fit(result, scenario))
    if args.write:
        values = written_values(result.fit, scenario)
        write_scenario(Path(args.config), Path(args.write), values)
        keys = ", ".join(f"{s}.{k}" for s, section in values.items() for k in section)
        print(f"wrote {args.write}: {Path(args.config).name} with {keys}")
    return 0 if result.confirmed_idle else 1


def _bus_log(
    out: str | None,
) -> tuple[BusLog | None, Callable[[can.BusABC], can.BusABC] | None]:
    """--out: the can.log of the bus and the tap that writes every frame into it."""
    if not out:
        return None, None
    from mecanum_hil.deploy.bus.buses import TappedBus
    from mecanum_hil.deploy.bus.buslog import CAN_LOG, BusLog
    from mecanum_hil.deploy.record.outputs import make_directory

    log = BusLog(make_directory(Path(out)) / CAN_LOG)

    def tap(bus: can.BusABC) -> can.BusABC:
        return TappedBus(bus, on_send=lambda m: log.record(m, rx=False), on_recv=log.record)

    return log, tap
