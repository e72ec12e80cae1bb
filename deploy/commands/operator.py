"""``mecanum-hil operator``: one command to a running controller's operator channel."""

from __future__ import annotations

import argparse
from typing import Any

from mecanum_hil.deploy.operator import DEFAULT_URL
from mecanum_hil.mecanum.modes import MODE_NAMES

ACTIONS = (
    ("status", "print the controller's state"),
    ("stop", "hold the wheels at zero"),
    ("resume", "resume the trajectory"),
)
"""The actions without an argument and their help, after ``mode``."""


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("operator", help="send a command to a running controller")
    parser.add_argument("--connect", default=DEFAULT_URL, help="tcp://HOST:PORT or a pyserial URL")
    parser.add_argument("--token", help="shared token (AUTH) for a channel off loopback")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    mode = actions.add_parser("mode", help="request a mode")
    mode.add_argument("mode", choices=tuple(reversed(MODE_NAMES.values())))
    for name, text in ACTIONS:
        actions.add_parser(name, help=text)
    parser.set_defaults(handler=run)


def line(args: argparse.Namespace) -> str:
    """The channel's line of the action asked for."""
    if args.action == "mode":
        return "MODE " + args.mode.upper().replace("-", "_")
    return str(args.action).upper()


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.operator import send_command

    reply = send_command(args.connect, line(args), token=args.token)
    print(reply)
    return 0 if reply.startswith("OK") else 1
