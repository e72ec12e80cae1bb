"""The subcommands of ``mecanum-hil``, one module each: its ``add_parser(subparsers)`` and its
``run(args) -> int``; what several share is in :mod:`deploy.commands.common`."""

from __future__ import annotations

from types import ModuleType

from mecanum_hil.deploy.commands import (
    bench,
    check,
    compare,
    controller_node,
    copy,
    energy,
    false_alarms,
    faults,
    firmware,
    identify,
    listing,
    operator,
    plot,
    run,
    schema,
    simulate,
    sweep,
)

COMMANDS: tuple[ModuleType, ...] = (
    simulate,
    run,
    controller_node,
    firmware,
    operator,
    compare,
    faults,
    false_alarms,
    energy,
    identify,
    bench,
    sweep,
    check,
    schema,
    listing,
    copy,
    plot,
)
"""In the order ``mecanum-hil --help`` lists them."""

DRIVING = ("run", "controller", "firmware-sim", "identify")
"""Commands that drive the robot: SIGTERM stops them as Ctrl-C does, from their first line."""
