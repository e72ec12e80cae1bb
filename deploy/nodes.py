"""Each node alone, in real time: for a robot (SocketCAN), a bench, or one side of --processes.

Both nodes take their time from ``time.monotonic()`` relative to ``start_at`` (a monotonic
instant shared by processes on one machine), so their traces line up.
"""

from __future__ import annotations

import csv
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.node import ControllerNode, NodeState
from deploy.buses import TappedBus, open_bus
from deploy.buslog import CAN_LOG, BusLog
from deploy.launcher import (
    COLLECT_EVERY,
    NODE_COLUMNS,
    LoopTiming,
    Terminated,
    paced_loop,
    quiet_collector,
    termination_as_interrupt,
    use_realtime_priority,
)
from deploy.operator import close_channels, start_channels
from deploy.outputs import BackgroundWriter, RunDirectory, TraceWriter
from firmware_sim.node import FirmwareNode
from mecanum import config

log = logging.getLogger(__name__)

PLANT_TRACE = "plant.csv"
CONTROLLER_TRACE = "controller.csv"
CONTROLLER_SUMMARY = "controller.json"


def run_controller(
    scenario: config.Scenario,
    interface: str,
    channel: str,
    out: RunDirectory,
    start_at: float | None = None,
    operator_port: int | None = None,
    trace_name: str = CONTROLLER_TRACE,
    announce: Callable[[str], None] = log.info,
) -> dict[str, Any]:
    """The controller node on a real-time loop until the scenario ends, a stop, or a signal."""
    import json

    use_realtime_priority(scenario.controller.realtime_priority)
    bus_log = BusLog(out.file(CAN_LOG))
    clock = {"t": 0.0}
    bus = TappedBus(
        open_bus(interface, channel),
        on_send=lambda m: bus_log.record(m, clock["t"], rx=False),
        on_recv=lambda m: bus_log.record(m, clock["t"], rx=True),
    )
    node = ControllerNode(scenario, bus)
    channels = start_channels(node, scenario.operator, operator_port)
    for channel_object in channels:
        if hasattr(channel_object, "url"):
            announce(f"operator channel on {channel_object.url}")
    trace = TraceWriter(out.file(trace_name), NODE_COLUMNS)
    writer = BackgroundWriter([trace])  # file I/O off the control path, as in InProcessRun
    timing = LoopTiming()
    start = time.monotonic() if start_at is None else start_at
    started = time.perf_counter()
    interrupted: str | None = None

    def step(t: float) -> bool:
        clock["t"] = t
        row = node.step(t)
        if row is not None:
            writer.write((*row, t))
        return node.state is not NodeState.STOPPED and node.tau < scenario.duration - 1e-9

    try:
        with termination_as_interrupt(), quiet_collector():
            paced_loop(scenario.period, start, step, timing, COLLECT_EVERY)
    except KeyboardInterrupt as exc:
        interrupted = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
        node.safe_stop(f"interrupted by {interrupted}", clock["t"])
    except BaseException as exc:
        node.safe_stop(f"error: {exc}", clock["t"])
        raise
    finally:
        close_channels(channels)
        writer.drain()
        trace.close()
        bus_log.close()
        bus.shutdown()
        wall = time.perf_counter() - started
        counters = node.counters
        summary = {
            "frames_tx": counters.frames_tx,
            "frames_rx": counters.frames_rx,
            "clipped_commands": counters.clipped_commands,
            "send_retries": counters.send_retries,
            "bad_frames": dict(counters.bad_frames),
            "bus_bits": bus_log.bits,
            "wall_time": wall,
            "simulated": node.tau,
            "stop_reason": node.stop_reason,
            "stop_time": node.stop_time,
            "events": [e.as_dict() for e in node.supervisor.events],
            "interrupted": interrupted,
            **timing.figures(),
        }
        out.file(CONTROLLER_SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt(interrupted)
    return summary


def run_firmware(
    scenario: config.Scenario,
    interface: str,
    channel: str,
    out: RunDirectory | None,
    start_at: float | None = None,
    noise: bool = True,
    duration: float | None = None,
) -> None:
    """The firmware simulator until SIGTERM/SIGINT (or ``duration`` [s] of node time)."""
    bus = open_bus(interface, channel)
    node = FirmwareNode(scenario, bus, noise=noise)
    start = time.monotonic() if start_at is None else start_at
    plant_file = out.file(PLANT_TRACE).open("w", newline="") if out else None
    plant = csv.writer(plant_file) if plant_file else None
    if plant:
        plant.writerow(("t_node", "x_true", "y_true", "theta_true", "n1", "n2", "n3"))
    sample_every = max(1, round(scenario.drive.encoder_period / scenario.drive.physics_step))
    tick = max(scenario.drive.physics_step, 0.001)

    def step(t: float) -> bool:
        node.step(t)
        if plant is not None and node.ticks % sample_every < max(1, round(tick / node.dt)):
            plant.writerow((repr(t), *map(repr, (*node.plant.pose, *node.noise_value))))
        return duration is None or t < duration

    try:
        with termination_as_interrupt():
            paced_loop(tick, start, step)
    except KeyboardInterrupt:
        pass
    finally:
        if plant_file is not None:
            plant_file.close()
        bus.shutdown()


def read_plant(path: Path) -> list[tuple[float, ...]]:
    """(t_node, x_true, y_true, theta_true, n1, n2, n3) rows; a torn last row is skipped."""
    with path.open() as handle:
        rows = list(csv.reader(handle))[1:]
    return [tuple(float(v) for v in row) for row in rows if len(row) == 7]
