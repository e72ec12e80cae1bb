"""``run --slcan``: the controller through python-can's slcan driver, the drives behind a
simulated adapter in a process of their own, in real time.

The firmware process (``firmware-sim --slcan-server 127.0.0.1:0``) prints the adapter's address;
the controller runs here, as ``mecanum-hil controller --interface slcan`` would, as in every
real-time run (:func:`deploy.runs.separate.run_realtime`). The adapter's own counts join the
summary.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from deploy.record.outputs import RunDirectory
from deploy.runs.separate import DriveLink, run_realtime
from deploy.slcan.bridge import ADAPTER_SUMMARY
from mecanum import config

ANNOUNCE = "slcan adapter on "
SLCAN_LINK = DriveLink("slcan", "slcan", ("--slcan-server", "127.0.0.1:0"), ANNOUNCE)
"""The drives behind a simulated SLCAN adapter on TCP; python-can's slcan driver joins it."""


def run_slcan(
    scenario: config.Scenario,
    config_path: Path,
    out: RunDirectory,
    noise: bool = True,
    operator_port: int | None = None,
    announce: Callable[[str], None] = print,
    ros: bool = False,
) -> dict[str, Any]:
    """Both nodes with the simulated adapter between them; returns the run's summary."""
    summary = run_realtime(
        scenario, config_path, out, noise, operator_port, announce, link=SLCAN_LINK, ros=ros
    )
    adapter = out.file(ADAPTER_SUMMARY)
    summary["adapter"] = json.loads(adapter.read_text()) if adapter.is_file() else None
    out.write_summary(summary)
    return summary
