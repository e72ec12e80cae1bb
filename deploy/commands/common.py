"""What several subcommands share: their help texts, option parsers, the scenario of CONFIG
shortened to ``--duration``, the operator port's check, the --json file and the live viewer."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_hil.mecanum import catalog

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config

VIEWERS = ("none", "spawn", "web")
VIEWER_HELP = "none: write run.rrd; spawn: native viewer; web: web viewer on 127.0.0.1"
CONFIG_HELP = "scenario YAML file, or a built-in scenario's name (mecanum-hil list)"
ROS_HELP = (
    "publish odometry, joint states, diagnostics, mode and sigma on ROS 2, and take sigma, "
    "STOP and RESUME from it (ros: in the scenario; pip install 'mecanum-hil[ros]')"
)


def seconds(text: str) -> float:
    """A duration option: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a number of seconds") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: seconds must be finite and > 0")
    return value


def port(text: str) -> int:
    """--operator-port: a TCP port, 0 to 65535 (0: a free one)."""
    try:
        number = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a port number") from None
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: a port is 0 to 65535 (0: a free one)")
    return number


def whole(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An option's whole number from ``minimum`` to ``maximum`` (if any), refused by the parser
    otherwise (a seed, a count, a priority): before the command reads or makes anything."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: a whole number") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"{minimum} to {maximum}" if maximum is not None else f"at least {minimum}"
            raise argparse.ArgumentTypeError(f"{text!r}: {bound}")
        return value

    return parse


DURATION_OPTION: dict[str, Any] = {
    "type": seconds,
    "metavar": "SECONDS",
    "help": "shorten the scenario to this many seconds (settle_time at most half of them, "
    "the sigma switches after them dropped)",
}
"""--duration of the commands that run a scenario (config.shortened)."""


def add_duration(parser: argparse.ArgumentParser) -> None:
    """--duration [s]: the scenario shortened, as :func:`scenario` reads it."""
    parser.add_argument("--duration", **DURATION_OPTION)


def node_options() -> argparse.ArgumentParser:
    """The options of a command that joins a bus as one node (a parent parser)."""
    options = argparse.ArgumentParser(add_help=False)
    options.add_argument("config", help=CONFIG_HELP)
    options.add_argument("--interface", help="python-can interface (default: bus.interface)")
    options.add_argument("--channel", help="python-can channel (default: bus.channel)")
    options.add_argument("--start-at", type=float, help=argparse.SUPPRESS)
    return options


def resolve_builtins(args: argparse.Namespace) -> None:
    """A CONFIG or SWEEP argument that names no file but a built-in: the built-in's path."""
    if getattr(args, "config", None) is not None:
        args.config = str(catalog.resolve(args.config, "scenario"))
    if getattr(args, "sweep", None) is not None and args.command == "sweep":
        args.sweep = str(catalog.resolve(args.sweep, "sweep"))


def scenario(args: argparse.Namespace) -> config.Scenario:
    """The scenario of CONFIG, shortened to ``--duration`` where the command has it."""
    from mecanum_hil.mecanum import config

    loaded = config.load(args.config)
    duration = getattr(args, "duration", None)
    if duration is None:
        return loaded
    try:
        return config.shortened(loaded, duration)
    except config.ConfigError as exc:
        raise config.ConfigError(f"--duration {duration:g}: {exc}") from None


def ros_scenario(args: argparse.Namespace, loaded: config.Scenario) -> config.Scenario:
    """--ros: the wheels are there (else one line, exit 2, before the run makes anything), and
    the simulated drives report what the bridge publishes."""
    if not getattr(args, "ros", False):
        return loaded
    from mecanum_hil.deploy.ros import require, with_drive_reports

    require()
    return with_drive_reports(loaded)


def check_operator_port(loaded: config.Scenario, number: int | None) -> None:
    """A busy operator port refuses the run before it makes its output directory."""
    from mecanum_hil.deploy.operator import check_port

    check_port(loaded.operator, number)


def announce(text: str) -> None:
    """A run's line for the person at the terminal, on stderr at once."""
    print(text, file=sys.stderr, flush=True)


def write_json(path: str | None, data: object) -> None:
    """The --json file of a command, when one was asked for."""
    if path:
        from mecanum_hil.deploy.record.outputs import OutputError

        try:
            Path(path).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{path}: not written: {exc.strerror}") from None


def hold_viewer(telemetry: object) -> None:
    """Keep a live viewer up after the run until Ctrl-C, when someone is at the terminal."""
    url = getattr(telemetry, "url", None)
    if url is None:
        return
    try:
        if sys.stdin.isatty():
            print(f"viewer at {url} (Ctrl-C to stop it)")
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        telemetry.close_viewer()  # type: ignore[attr-defined]
