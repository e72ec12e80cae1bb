"""The serial path's cost: frames per second through the simulated adapter, and the controller
node's period through python-can's slcan driver against the same period on the virtual bus."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from mecanum_hil.deploy.bus.buses import open_bus
from mecanum_hil.deploy.slcan.bridge import SlcanAdapterServer
from mecanum_hil.deploy.slcan.host import SerialLineBus
from mecanum_hil.deploy.tools.node_timing import time_node_periods
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.protocol import Codec, Command, frame_bits

BITRATE = 1_000_000


BATCH = 16
"""Frames sent before waiting for them: half the adapter's transmit FIFO, so none is refused."""


def _through(count: int, send: Any, recv: Any) -> float:
    """Sustained frames per second of ``count`` frames sent in batches and all received [1/s]."""
    codec = Codec()
    message = codec.encode(Command.SET_INPUT_VEL, 0, {"Input_Vel": 1.0, "Input_Torque_FF": 0.0})
    started = time.perf_counter()
    received = 0
    for sent in range(0, count, BATCH):
        for _ in range(min(BATCH, count - sent)):
            send(message)
        while received < min(sent + BATCH, count):
            if recv(1.0) is None:
                return math.nan  # a frame lost: no sustained rate to report
            received += 1
    return received / (time.perf_counter() - started)


def bench_throughput(frames: int) -> dict[str, Any]:
    """Eight-byte frames through the adapter each way, paced at 1 Mbit/s, none refused."""
    server = SlcanAdapterServer("127.0.0.1", 0, BITRATE)
    host = open_bus("slcan", server.url, bitrate=BITRATE)
    peer = open_bus("virtual", server.channel)
    try:
        to_drives = _through(frames, host.send, peer.recv)
        to_host = _through(frames, peer.send, host.recv)
        lost = server.figures()["lost"]
    finally:
        host.shutdown()
        peer.shutdown()
        server.close()
    return {
        "frames": frames,
        "to_drives_per_s": to_drives,
        "to_host_per_s": to_host,
        "bus_limit_per_s": BITRATE / frame_bits(8),
        "lost": lost,
    }


def bench_node_period(scenario: config.Scenario, periods: int) -> dict[str, Any]:
    """ControllerNode.step through slcan: four fresh encoder frames waiting, four sent."""
    server = SlcanAdapterServer("127.0.0.1", 0, BITRATE)
    node_bus = open_bus("slcan", server.url, bitrate=BITRATE)
    drive_bus = open_bus("virtual", server.channel)
    assert isinstance(node_bus, SerialLineBus)

    def arrived(count: int) -> None:
        deadline = time.monotonic() + 1.0
        while node_bus.pending() < count and time.monotonic() < deadline:
            time.sleep(0.0001)

    try:
        samples, node = time_node_periods(
            scenario, node_bus, drive_bus, periods, arrived, drain_timeout=0.002
        )
    finally:
        node_bus.shutdown()
        drive_bus.shutdown()
        server.close()
    values = samples / 1000.0
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "periods": periods,
        "stop_reason": node.stop_reason,
    }


def bench_slcan(scenario: config.Scenario, quick: bool) -> dict[str, Any]:
    return {
        "throughput": bench_throughput(500 if quick else 5_000),
        "node_period_us": bench_node_period(scenario, 200 if quick else 2_000),
    }
