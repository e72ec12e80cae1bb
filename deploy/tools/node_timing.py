"""The controller node's whole period, timed: four encoder frames in, the law, four commands out."""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import numpy as np

from mecanum_hil.controller.node import ControllerNode, NodeState
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.protocol import AxisState, Codec, Command


def time_node_periods(
    scenario: config.Scenario,
    node_bus: can.BusABC,
    drive_bus: can.BusABC,
    periods: int,
    arrived: Callable[[int], None] | None = None,
    drain_timeout: float = 0.0,
) -> tuple[np.ndarray, ControllerNode]:
    """``periods`` running periods of a node on ``node_bus``, the drives played on ``drive_bus``.

    Each period the four drives send an encoder estimate; ``arrived(count)`` may wait until that
    many frames have reached the node (a serial line takes time); then ``ControllerNode.step`` is
    timed, and what it sent is drained from ``drive_bus``. Returns the times [ns] and the node.
    """
    codec = Codec()
    # Every timed period is one of control: a scenario that ended would time the stopped node.
    # The drives are played, not simulated (their speed is not their command's): no wheel watch.
    longer = config.override(
        scenario,
        {
            "duration": max(scenario.duration, periods * scenario.period + 1.0),
            "controller.watch_speed_error": None,
        },
        "node timing",
    )
    node = ControllerNode(longer, node_bus, codec)
    for view in node.drives.values():
        view.heartbeat_at, view.state = 0.0, int(AxisState.CLOSED_LOOP_CONTROL)
    node.state = NodeState.RUNNING
    nodes = [scenario.robot.node_id(w) for w in WHEELS]
    samples = np.empty(periods, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(periods):
        t = k * scenario.period
        for view in node.drives.values():
            view.heartbeat_at = t
        for n in nodes:
            signals = {"Pos_Estimate": 0.01 * k, "Vel_Estimate": 1.0}
            drive_bus.send(codec.encode(Command.GET_ENCODER_ESTIMATES, n, signals))
        if arrived is not None:
            arrived(len(nodes))
        start = clock()
        node.step(t)
        samples[k] = clock() - start
        while drive_bus.recv(timeout=drain_timeout) is not None:
            pass
    return samples, node
