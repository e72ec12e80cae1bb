"""The serial path's cost: frames per second through the simulated adapter, and the controller
node's period through python-can's slcan driver against the same period on the virtual bus."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from controller.node import ControllerNode, NodeState
from deploy.bus.buses import open_bus
from deploy.slcan.bridge import SlcanAdapterServer
from deploy.slcan.host import SerialLineBus
from mecanum import config
from mecanum.kinematics import WHEELS
from mecanum.protocol import AxisState, Codec, Command, frame_bits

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
    codec = Codec()
    node = ControllerNode(scenario, node_bus, codec)
    for view in node.drives.values():
        view.heartbeat_at, view.state = 0.0, int(AxisState.CLOSED_LOOP_CONTROL)
    node.state = NodeState.RUNNING
    nodes = [scenario.robot.node_id(w) for w in WHEELS]
    samples = np.empty(periods, dtype=np.int64)
    clock = time.perf_counter_ns
    try:
        for k in range(periods):
            t = k * scenario.period
            for view in node.drives.values():
                view.heartbeat_at = t
            for n in nodes:
                signals = {"Pos_Estimate": 0.01 * k, "Vel_Estimate": 1.0}
                drive_bus.send(codec.encode(Command.GET_ENCODER_ESTIMATES, n, signals))
            deadline = time.monotonic() + 1.0
            while node_bus._frames.qsize() < len(nodes) and time.monotonic() < deadline:
                time.sleep(0.0001)
            start = clock()
            node.step(t)
            samples[k] = clock() - start
            while drive_bus.recv(timeout=0.002) is not None:
                pass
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
