"""The command's entry point: a signal is handled from the command's first instruction.

The command's own modules take a second or more to import (numpy, scipy, python-can); a Ctrl-C
or a SIGTERM meanwhile ends it with one line and the signal's exit status, not a traceback
from inside an import. Nothing has been opened or commanded yet.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from types import FrameType


class _TerminatedEarly(KeyboardInterrupt):
    """SIGTERM while the command's modules load."""


def _terminated(signum: int, frame: FrameType | None) -> None:
    raise _TerminatedEarly()


def main(argv: Sequence[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _terminated)
    try:
        from mecanum_hil.deploy.cli import main as command

        return command(argv)
    except KeyboardInterrupt as exc:  # before the command's own handling took over
        from mecanum_hil.deploy import lifetime
        from mecanum_hil.mecanum.errors import EXIT_INTERRUPTED, EXIT_TERMINATED

        terminated = type(exc).__name__ in ("_TerminatedEarly", "Terminated")
        if lifetime.PARENT in os.environ or lifetime.adopted:
            # A process a run started, ended by the run while it loads: the run says it, once
            # (as deploy.cli does for its children later on).
            return 0 if terminated else EXIT_INTERRUPTED
        name = "SIGTERM" if terminated else "SIGINT"
        sys.stderr.write(f"mecanum-hil: interrupted by {name} while starting\n")
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
