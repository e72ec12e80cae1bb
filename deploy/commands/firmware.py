"""``mecanum-hil firmware-sim``: the simulated motor drives alone, in real time, on a bus, or
hosting one, or behind a simulated SLCAN adapter."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_hil.deploy.commands import common
from mecanum_hil.mecanum.errors import ConfigError

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "firmware-sim",
        parents=[common.node_options()],
        help="the simulated motor drives alone, in real time",
    )
    parser.add_argument("--out", help="directory for plant.csv (the true pose)")
    parser.add_argument("--no-noise", action="store_true")
    parser.add_argument(
        "--duration", type=common.seconds, metavar="SECONDS", help="stop after this many seconds"
    )
    parser.add_argument(
        "--serve",
        action="store_true",
        help="host the bus: a python-can-remote server on 127.0.0.1 (its URL is printed)",
    )
    parser.add_argument(
        "--serve-datagram",
        action="store_true",
        help="host a two-node bus on 127.0.0.1, one UDP datagram a frame (its URL is printed; "
        "the controller joins it with --interface datagram)",
    )
    parser.add_argument(
        "--slcan-server",
        metavar="[HOST:]PORT",
        help="serve the drives behind a simulated SLCAN adapter on TCP (loopback; 0: a free port)",
    )
    parser.add_argument("--ros", action="store_true", help=argparse.SUPPRESS)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.outputs import RunDirectory, make_directory
    from mecanum_hil.deploy.runs.nodes import DrivesOptions, RealtimeDrives
    from mecanum_hil.mecanum import config

    scenario = config.load(args.config)
    address = _bus_options(args)  # refused before the output directory is made
    if args.ros:  # a part of a --ros run: the drives report what the bridge publishes
        from mecanum_hil.deploy.ros import with_drive_reports

        scenario = with_drive_reports(scenario)
    out = None
    if args.out:
        out = RunDirectory(make_directory(Path(args.out)))
    if address is not None:
        return _serve_slcan(args, scenario, out, *address)
    serve = None
    if args.serve or args.serve_datagram:

        def serve(url: str) -> None:
            print(f"{'datagram bus' if args.serve_datagram else 'bus server'} on {url}", flush=True)

    options = DrivesOptions(
        args.interface or scenario.bus.interface,
        args.channel or scenario.bus.channel,
        args.start_at,
        not args.no_noise,
        args.duration,
        serve=serve,
        datagram=args.serve_datagram,
        ros=args.ros,
    )
    RealtimeDrives(scenario, out, options).run()
    return 0


def _bus_options(args: argparse.Namespace) -> tuple[str, int] | None:
    """The bus options' conflicts refused (ConfigError); --slcan-server's host and port."""
    if args.slcan_server:
        from mecanum_hil.deploy.slcan.server import parse_address

        if args.interface or args.channel:
            raise ConfigError("--slcan-server serves its own bus: no --interface/--channel")
        return parse_address(args.slcan_server)
    if args.serve and args.serve_datagram:
        raise ConfigError("--serve and --serve-datagram: one bus at a time")
    return None


def _serve_slcan(
    args: argparse.Namespace, scenario: config.Scenario, out: Any, host: str, port: int
) -> int:
    """--slcan-server: the drives behind a simulated SLCAN adapter on TCP, until the run ends."""
    from mecanum_hil.deploy.slcan.bridge import serve_firmware

    serve_firmware(
        scenario,
        host,
        port,
        out,
        args.start_at,
        not args.no_noise,
        args.duration,
        announce=lambda text: print(text, flush=True),
        ros=args.ros,
    )
    return 0
