"""--processes: controller and firmware simulator as separate OS processes, in real time.

They meet on a python-can-remote server bound to 127.0.0.1 over a private virtual channel; the
launcher logs the bus as a third client, then merges the plant's true pose into the trace.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from deploy.buses import open_bus, unique_channel
from deploy.buslog import CAN_LOG, BusLog
from deploy.launcher import HIL_COLUMNS, NODE_COLUMNS
from deploy.metrics import summarize
from deploy.nodes import CONTROLLER_SUMMARY, CONTROLLER_TRACE, PLANT_TRACE, read_plant
from deploy.outputs import FIGURE, RunDirectory, read_trace
from mecanum import config
from mecanum.errors import MecanumHilError

STARTUP_GRACE = 1.5
"""Seconds between launching the processes and their shared t = 0 (imports take time)."""


class _LoopbackServer:
    """python-can-remote's server on 127.0.0.1, an ephemeral port, a private virtual channel."""

    def __init__(self) -> None:
        import logging

        from can_remote.server import RemoteServer

        logging.getLogger("can_remote").setLevel(logging.WARNING)
        self.server = RemoteServer(
            host="127.0.0.1", port=0, interface="virtual", channel=unique_channel()
        )
        self.url = f"ws://127.0.0.1:{self.server.server_port}/"
        self.thread = threading.Thread(
            target=self.server.serve_forever, name="can-remote", daemon=True
        )
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def run_processes(
    scenario: config.Scenario, config_path: Path, out: RunDirectory, noise: bool = True
) -> dict[str, Any]:
    server = _LoopbackServer()
    bus_log = BusLog(out.file(CAN_LOG))
    start_at = time.monotonic() + STARTUP_GRACE
    logger_bus = open_bus("remote", server.url)
    notifier = can.Notifier(logger_bus, [lambda m: bus_log.record(m, time.monotonic() - start_at)])
    common = [
        "--interface",
        "remote",
        "--channel",
        server.url,
        "--out",
        str(out.path),
        "--start-at",
        repr(start_at),
    ]
    command = [sys.executable, "-m", "deploy"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # Our own interpreter and module with arguments we built: no shell, no outside input.
    firmware = subprocess.Popen(  # noqa: S603
        [*command, "firmware-sim", str(config_path), *common, *([] if noise else ["--no-noise"])],
        env=env,
    )
    controller = subprocess.Popen(  # noqa: S603
        [*command, "controller", str(config_path), *common, "--operator-port", "0"],
        env=env,
        stdout=subprocess.DEVNULL,
    )
    started = time.perf_counter()
    try:
        timeout = STARTUP_GRACE + scenario.duration * 2 + 30
        controller_code = controller.wait(timeout=timeout)
    except BaseException:
        controller.send_signal(signal.SIGTERM)
        controller.wait(timeout=10)
        raise
    finally:
        firmware.send_signal(signal.SIGTERM)
        try:
            firmware.wait(timeout=10)
        except subprocess.TimeoutExpired:
            firmware.kill()
        notifier.stop()
        logger_bus.shutdown()
        bus_log.close()
        server.close()
    wall = time.perf_counter() - started
    if controller_code not in (0, 1):
        raise MecanumHilError(f"the controller process exited with code {controller_code}")
    return _merge(
        scenario, out, wall, {"controller": controller.pid, "firmware": firmware.pid}, bus_log
    )


def _merge(
    scenario: config.Scenario, out: RunDirectory, wall: float, pids: dict[str, int], bus_log: BusLog
) -> dict[str, Any]:
    """trace.csv = the controller's rows + the true pose interpolated at their node times."""
    columns, rows = read_trace(out.file(CONTROLLER_TRACE))
    if columns != NODE_COLUMNS:
        raise MecanumHilError(f"{CONTROLLER_TRACE}: unexpected columns")
    plant = np.array(read_plant(out.file(PLANT_TRACE)))
    node_summary = json.loads(out.file(CONTROLLER_SUMMARY).read_text())
    t_node = rows[:, columns.index("t_node")] if rows.size else np.empty(0)
    plant_columns = len(HIL_COLUMNS) - len(NODE_COLUMNS)
    truth = (
        np.column_stack(
            [np.interp(t_node, plant[:, 0], plant[:, i]) for i in range(1, plant_columns + 1)]
        )
        if rows.size
        else np.empty((0, plant_columns))
    )
    merged = np.column_stack([rows, truth]) if rows.size else np.empty((0, len(HIL_COLUMNS)))
    writer = out.trace_writer(HIL_COLUMNS)
    writer.write_all(merged)
    writer.close()
    summary: dict[str, Any] = {"controller": "unified", "mode": "processes"}
    if merged.size:
        summary.update(summarize(scenario, merged, [], None, HIL_COLUMNS, "_true"))
        from deploy.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure

        save_paper_figure(HIL_COLUMNS, merged, out.file(FIGURE), "HIL run (processes)")
        save_noise_figure(HIL_COLUMNS, merged, out.file(NOISE_FIGURE), "HIL run (processes)")
    from controller.supervisor import SwitchEvent
    from deploy.telemetry import RECORDING, record_trace

    events = [SwitchEvent.from_dict(e) for e in node_summary["events"]]
    stop = (node_summary["stop_reason"], node_summary["stop_time"])
    record_trace(
        out.file(RECORDING),
        scenario,
        HIL_COLUMNS,
        merged,
        events,
        "none",
        "HIL run (processes)",
        stop,
    )
    summary["switches"] = node_summary["events"]
    elapsed = float(t_node[-1]) if t_node.size else wall
    summary.update(
        {
            "frames_tx": node_summary["frames_tx"],
            "frames_rx": node_summary["frames_rx"],
            "bus_load": bus_log.bits / (elapsed * scenario.bus.bitrate) if elapsed > 0 else 0.0,
            "deadline_misses": node_summary["deadline_misses"],
            "jitter_ms": node_summary.get("jitter_ms"),
            "clipped_commands": node_summary["clipped_commands"],
            "bad_frames": node_summary["bad_frames"],
            "wall_time": wall,
            "realtime_factor": node_summary["simulated"] / wall if wall > 0 else 0.0,
            "stop_reason": node_summary["stop_reason"],
            "stop_time": node_summary["stop_time"],
            "pids": pids,
        }
    )
    out.write_summary(summary)
    return summary
