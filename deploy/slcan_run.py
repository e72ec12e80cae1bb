"""``run --slcan``: the controller through python-can's slcan driver, the drives behind a
simulated adapter in a process of their own, in real time.

The firmware process (``firmware-sim --slcan-server 127.0.0.1:0``) prints the adapter's address;
the controller runs here, as ``mecanum-hil controller --interface slcan`` would, so its process
is shared with nothing but the operator channel. The true pose is merged into the trace after.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from deploy.buslog import BusLog
from deploy.nodes import CONTROLLER_SUMMARY, run_controller
from deploy.outputs import RunDirectory
from deploy.processes import STARTUP_GRACE, _merge
from deploy.slcan_bridge import ADAPTER_SUMMARY
from mecanum import config
from mecanum.errors import MecanumHilError

ANNOUNCE = "slcan adapter on "
ADDRESS_TIMEOUT = 30.0
"""How long the firmware process may take to import and listen [s]."""


@dataclass
class _Bits:
    """What :func:`deploy.processes._merge` reads of a bus log: its bit count."""

    bits: int


def _adapter_url(process: subprocess.Popen[str]) -> str:
    """The ``socket://`` address the firmware process announces on its first line."""
    assert process.stdout is not None
    deadline = time.monotonic() + ADDRESS_TIMEOUT
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stdout], [], [], 0.1)
        if ready:
            line = process.stdout.readline()
            if line.startswith(ANNOUNCE):
                return line[len(ANNOUNCE) :].strip()
            if not line:
                break
        if process.poll() is not None:
            break
    raise MecanumHilError(
        f"the firmware process did not announce its slcan adapter (exit code {process.poll()})"
    )


def run_slcan(
    scenario: config.Scenario,
    config_path: Path,
    out: RunDirectory,
    noise: bool = True,
    operator_port: int | None = None,
) -> dict[str, Any]:
    """Both nodes with the simulated adapter between them; returns the run's summary."""
    start_at = time.monotonic() + STARTUP_GRACE
    command = [sys.executable, "-m", "deploy", "firmware-sim", str(config_path)]
    # Our own interpreter and module with arguments we built: no shell, no outside input.
    firmware = subprocess.Popen(  # noqa: S603
        [
            *command,
            "--slcan-server",
            "127.0.0.1:0",
            "--out",
            str(out.path),
            "--start-at",
            repr(start_at),
            *([] if noise else ["--no-noise"]),
        ],
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        stdout=subprocess.PIPE,
        text=True,
    )
    started = time.perf_counter()
    try:
        url = _adapter_url(firmware)
        run_controller(scenario, "slcan", url, out, start_at, operator_port)
    finally:
        firmware.send_signal(signal.SIGTERM)
        try:
            firmware.wait(timeout=10)
        except subprocess.TimeoutExpired:
            firmware.kill()
            firmware.wait()
    wall = time.perf_counter() - started
    node = json.loads(out.file(CONTROLLER_SUMMARY).read_text())
    pids = {"controller": os.getpid(), "firmware": firmware.pid}
    # The bus as the controller saw it (its can.log): the bits it sent and received.
    summary = _merge(scenario, out, wall, pids, cast(BusLog, _Bits(node["bus_bits"])))
    summary["mode"] = "slcan"
    adapter = out.file(ADAPTER_SUMMARY)
    summary["adapter"] = json.loads(adapter.read_text()) if adapter.is_file() else None
    summary["send_retries"] = node["send_retries"]
    out.write_summary(summary)
    return summary
