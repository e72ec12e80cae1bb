"""The ``mecanum-hil`` command line: the parser of the subcommands (deploy/commands/, one module
each) and what their ends mean as exit statuses.

Errors of the stack print one line and exit with code 2; ``--debug`` shows the traceback; a
command SIGINT or SIGTERM ended exits 130 or 143.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence

from mecanum_hil.deploy.commands import COMMANDS, DRIVING
from mecanum_hil.deploy.commands.common import resolve_builtins
from mecanum_hil.mecanum import __version__
from mecanum_hil.mecanum.errors import (
    ERROR_EXIT_STATUS,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    MecanumHilError,
    ReportedError,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mecanum-hil",
        description="Unified feedback-linearizing control of a Mecanum robot, offline and on CAN.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from mecanum_hil.deploy.lifetime import adopt_child_role
    from mecanum_hil.deploy.pacing import Terminated, signal_name, terminate_as_interrupt

    child = adopt_child_role()  # in a process a run started: it dies with the run
    if child:
        from mecanum_hil.deploy.record.outputs import quiet_output_failures

        quiet_output_failures()  # the run says what could not be written, once
    args = build_parser().parse_args(argv)
    if args.debug:
        _debug_logging()
    if args.command in DRIVING:
        terminate_as_interrupt()  # systemctl stop during start-up ends the run like Ctrl-C
    try:
        resolve_builtins(args)
        return int(args.handler(args))
    except MecanumHilError as exc:
        _traceback(args)
        if not isinstance(exc, ReportedError):  # else said by a process of the run already
            print(f"mecanum-hil: error: {exc}", file=sys.stderr)
        return ERROR_EXIT_STATUS
    except KeyboardInterrupt as exc:
        _traceback(args)
        terminated = isinstance(exc, Terminated)
        if child:  # a part of a run, ended by the run: the run reports, in one line
            return 0 if terminated else EXIT_INTERRUPTED
        where = f": outputs in {args.out}/" if getattr(args, "out", None) else ""
        print(f"mecanum-hil: interrupted by {signal_name(exc)}{where}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def _traceback(args: argparse.Namespace) -> None:
    """--debug: the traceback of what ended the command, before its usual line and exit status."""
    if args.debug:
        traceback.print_exc()


def _debug_logging() -> None:
    """--debug: the stack's own debug log on stderr (the libraries' stays at warnings)."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    for name in ("mecanum_hil",):
        logger = logging.getLogger(name)
        logger.setLevel(logging.DEBUG)
        logger.addHandler(handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
