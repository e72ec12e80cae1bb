"""``run --slcan``: the controller through python-can's slcan driver, the drives behind a
simulated adapter in a process of their own, in real time.

The firmware process (``firmware-sim --slcan-server 127.0.0.1:0``) prints the adapter's address;
the controller runs here, as ``mecanum-hil controller --interface slcan`` would, as in every
real-time run (:class:`deploy.runs.separate.RealtimeRun`). The adapter's own counts join the
summary (``adapter``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.separate import DriveLink, RealtimeOptions, run_realtime
from mecanum_hil.deploy.slcan.bridge import ADAPTER_SUMMARY
from mecanum_hil.mecanum import config

ANNOUNCE = "slcan adapter on "
SLCAN_LINK = DriveLink(
    "slcan", "slcan", ("--slcan-server", "127.0.0.1:0"), ANNOUNCE, (("adapter", ADAPTER_SUMMARY),)
)
"""The drives behind a simulated SLCAN adapter on TCP; python-can's slcan driver joins it."""


def run_slcan(
    scenario: config.Scenario, out: RunDirectory, options: RealtimeOptions
) -> dict[str, Any]:
    """Both nodes with the simulated adapter between them; returns the run's summary."""
    return run_realtime(scenario, out, replace(options, link=SLCAN_LINK))
