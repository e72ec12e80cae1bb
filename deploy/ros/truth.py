"""The simulator's true pose on ROS 2 in the real-time runners (``sim/true_pose``), published from
the simulated drives' process, never from the controller's: a node of its own
(``ros.node_name`` + ``_sim``, in ``ros.namespace``) in a process of its own, fed through a
bounded shared-memory ring as the controller's bridge is (deploy/ros/bridge.py). The drives'
loop never waits on DDS: a full ring drops the pose (counted in firmware.json's ``ros``).

In lockstep the run's one process is the simulator's too: its bridge publishes the true pose
itself (``RosBridge(truth=True)``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mecanum_hil.deploy.lifetime import (
    group_signals_blocked,
    ignore_group_signals,
    parent_death_signal,
)
from mecanum_hil.deploy.record.rings import SharedRing
from mecanum_hil.deploy.ros import require
from mecanum_hil.deploy.ros.node import POLL, ROS_NICE, STREAM_DEPTH, _pose, to_stamp
from mecanum_hil.mecanum import config

log = logging.getLogger(__name__)

TRUTH_DTYPE = np.dtype([("t", "f8"), ("pose", "f8", 3)])
"""node time [s]; true x [m], y [m], theta [rad]."""
TOPIC = "sim/true_pose"
STARTUP_TIMEOUT = 30.0
CLOSE_TIMEOUT = 5.0


@dataclass(frozen=True)
class TruthSpec:
    scenario: dict[str, Any]
    ring: str
    capacity: int
    stamp_offset: float
    """ROS time [s] of node time 0 (the wall clock at the runners' shared start)."""


class TruthPublisher:
    """The simulator's side: a pose every control period into the ring."""

    def __init__(self, scenario: config.Scenario, start: float) -> None:
        """``start``: the monotonic instant of node time 0 [s]."""
        require()
        capacity = max(16, int(scenario.ros.queue_seconds * scenario.controller.rate_hz))
        self.ring = SharedRing(TRUTH_DTYPE, capacity)
        self.every = scenario.period if scenario.ros.rate_hz is None else 1 / scenario.ros.rate_hz
        self._next = 0.0
        spec = TruthSpec(
            scenario.model_dump(mode="json"), self.ring.name, capacity,
            time.time() - time.monotonic() + start,
        )  # fmt: skip
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(target=serve, args=(spec, child), name="ros-sim")
        self.process.daemon = True
        with group_signals_blocked():
            self.process.start()
        child.close()
        self.figures: dict[str, Any] = {}
        self.ready = False
        """Not waited for: the drives start on time, and the poses before the node is ready
        (``ros.wait_for_subscriber`` included) are not published (counted in
        ``before_ready``)."""
        self.before_ready = 0
        self.error: str | None = None

    def put(self, t: float, pose: tuple[float, float, float] | Any) -> None:
        """The true pose at node time ``t`` [s], once a period (never waits)."""
        if t < self._next - 1e-9:
            return
        self._next = (math.floor(t / self.every + 1e-9) + 1) * self.every  # on the periods' grid
        if not self.ready and not self._became_ready():
            self.before_ready += 1
            return
        self.ring.put((t, (pose[0], pose[1], pose[2])))

    def _became_ready(self) -> bool:
        """Whether the node said it is ready (one poll of the pipe, until it has)."""
        if self.error is not None:
            return False
        try:
            if self._conn.poll(0):
                message = self._conn.recv()
                self.ready = message == "ready"
                if not self.ready:
                    self.error = str(message)
                    log.error("--ros: the simulator's ROS 2 node did not start: %s", message)
        except (EOFError, OSError) as exc:
            self.error = f"the simulator's ROS 2 process ended: {exc}"
        return self.ready

    def close(self) -> dict[str, Any]:
        """End the node once it published what the ring holds; its figures (``error``: why it
        did not start)."""
        with contextlib.suppress(EOFError, OSError):
            if self.process.is_alive():
                self._conn.send("close")
            deadline = time.monotonic() + STARTUP_TIMEOUT
            while self.error is None and time.monotonic() < deadline:
                if not self._conn.poll(CLOSE_TIMEOUT):
                    break
                message = self._conn.recv()
                if isinstance(message, dict):
                    self.figures = dict(message)
                    break
                if message != "ready":
                    self.error = str(message)
            self.process.join(timeout=CLOSE_TIMEOUT)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=CLOSE_TIMEOUT)
        self.figures.update(dropped=self.ring.lost, before_ready=self.before_ready)
        self.figures["error"] = self.error
        self._conn.close()
        self.ring.release()
        return self.figures


def serve(spec: TruthSpec, conn: Any) -> None:
    """The process: publish the ring's poses on sim/true_pose until told to close."""
    ignore_group_signals()
    parent_death_signal(signal.SIGKILL)
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:
        return
    os.nice(ROS_NICE)
    ring = SharedRing(TRUTH_DTYPE, spec.capacity, spec.ring)
    published = 0
    try:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.context import Context
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        settings = config.Scenario.model_validate(spec.scenario).ros
        context = Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(
            f"{settings.node_name}_sim", context=context,
            namespace=settings.namespace or None, start_parameter_services=False,
        )  # fmt: skip
        stream = QoSProfile(depth=STREAM_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        publisher = node.create_publisher(PoseStamped, TOPIC, stream)
        deadline = time.monotonic() + settings.wait_for_subscriber  # as the controller's does
        while time.monotonic() < deadline and publisher.get_subscription_count() == 0:
            time.sleep(0.02)
    except Exception as exc:  # a missing library, a bad name: the run says it, in one line
        ring.release()
        with contextlib.suppress(OSError):
            conn.send(f"{type(exc).__name__}: {exc}")
        return
    try:
        conn.send("ready")
        ending = False
        while not ending:
            try:
                ending = bool(conn.poll(POLL))
            except (EOFError, OSError):
                ending = True
            for record in ring.take():
                message = PoseStamped()
                message.header.frame_id = settings.odom_frame_id
                message.header.stamp.sec, message.header.stamp.nanosec = to_stamp(
                    float(record["t"]) + spec.stamp_offset
                )
                _pose(message.pose, *(float(v) for v in record["pose"]))
                publisher.publish(message)
                published += 1
        time.sleep(0.05)
    finally:
        with contextlib.suppress(Exception):
            node.destroy_node()
            rclpy.try_shutdown(context=context)
        ring.release()
        with contextlib.suppress(OSError):
            conn.send({"published": {TOPIC: published}})
