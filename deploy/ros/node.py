"""The ROS 2 process of ``--ros``: a node that publishes the records the control loop puts in its
ring, and serves what ROS 2 asks of the controller (the topic and service table:
docs/ros2.md).

Only this process imports rclpy. Its main thread takes the ring every few milliseconds and
publishes; an executor in a thread of its own serves the subscriptions and the services, whose
requests go to the controller's process as operator lines (:mod:`deploy.ros.bridge`) and come
back answered by the operator channel's rules.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_hil.controller.drive_bank import state_name
from mecanum_hil.controller.node import NodeState
from mecanum_hil.controller.replacement import path_refusal
from mecanum_hil.deploy.lifetime import ignore_group_signals, parent_death_signal
from mecanum_hil.deploy.record.rings import SharedRing
from mecanum_hil.deploy.ros.records import RECORD_DTYPE, STATES
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.modes import MODE_NAMES
from mecanum_hil.mecanum.protocol import AxisState, error_names

log = logging.getLogger(__name__)

POLL = 0.002
"""How often the ring is taken [s] where nothing says a record waits (the simulator's truth)."""
IDLE_POLL = 0.05
"""How often the ROS process takes the controller's ring without a nudge [s]: each record's
put wakes it (``wake``); this only bounds a nudge lost to a full pipe."""
ANSWER_TIMEOUT = 2.0
"""How long a service waits for the controller's answer [s]."""
ROS_NICE = 5
"""How much lower than the run's the ROS process's scheduling priority is (nice increment)."""
STREAM_DEPTH = 100
"""History of the streamed topics (reliable): a reader a second behind at 100 Hz loses none."""
JOINTS = tuple(f"wheel_{w.key}_joint" for w in WHEELS)
TOPICS = (
    "odom", "joint_states", "/diagnostics", "mode", "sigma", "reference_pose",
    "sim/true_pose", "/clock", "reference_status",
)  # fmt: skip
"""What the node publishes (relative names are in ``ros.namespace``)."""
SERVICES = ("set_dexterous", "stop", "resume")
SUBSCRIPTIONS = ("sigma_request", "path", "reference_twist")
STATUS_TOPIC = "reference_status"
"""std_msgs/String: one line for each path taken or refused, and for each twist refused."""
PROCESS_NAME = "mecanum-ros"
"""This process's name (/proc/PID/comm): deploy.tools.cpu's ROS_PROCESS_NAME."""
STALE_HEARTBEAT = 1.0
"""A drive whose last heartbeat is older than this is STALE in /diagnostics [s]."""
_CLOSED_LOOP = int(AxisState.CLOSED_LOOP_CONTROL)


@dataclass(frozen=True)
class BridgeSpec:
    """What the ROS process needs, in picklable form."""

    scenario: dict[str, Any]
    ring: str
    capacity: int
    clock: bool
    """Publish /clock (lockstep: the stamps are simulated time)."""
    stamp_offset: float
    """ROS time [s] of node time 0 (0 in lockstep; the epoch of the run's start in real time)."""
    truth: bool
    """The records carry the simulator's true pose: publish sim/true_pose."""


def to_stamp(seconds: float) -> tuple[int, int]:
    """(sec, nanosec) of a time [s], to the nearest nanosecond."""
    sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    return int(sec), int(nanosec)


def reply_parts(reply: str) -> tuple[bool, str]:
    """An operator reply ``OK text`` / ``ERR reason`` as (success, text)."""
    ok = reply.startswith("OK")
    return ok, reply[3:] if ok else reply.removeprefix("ERR").strip()


class Publisher:
    """The rclpy node: its publishers, subscriptions and services."""

    def __init__(self, spec: BridgeSpec, commands: Any) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from nav_msgs.msg import Odometry, Path
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String, UInt8
        from std_srvs.srv import SetBool, Trigger

        self.spec = spec
        scenario = config.Scenario.model_validate(spec.scenario)
        self.scenario = scenario
        settings = scenario.ros
        self.settings = settings
        self.commands = commands
        self._lock = threading.Lock()
        self.msg = {
            "Odometry": Odometry, "JointState": JointState, "DiagnosticArray": DiagnosticArray,
            "DiagnosticStatus": DiagnosticStatus, "KeyValue": KeyValue, "String": String,
            "UInt8": UInt8, "PoseStamped": PoseStamped, "Clock": Clock,
        }  # fmt: skip
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(
            settings.node_name,
            context=self.context,
            namespace=settings.namespace or None,
            start_parameter_services=False,
        )
        stream = QoSProfile(depth=STREAM_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = self._create_publishers(stream)
        self.published: Counter[str] = Counter()
        self.requests: Counter[str] = Counter()
        self.refused = 0
        self._take_requests(Path, TwistStamped, SetBool, Trigger)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name="ros-executor", daemon=True)
        self._set_publishing_state(scenario.controller.rate_hz)

    def _create_publishers(self, stream: Any) -> dict[str, Any]:
        """The publishers of TOPICS, by topic (sim/true_pose and /clock where the spec asks),
        the streamed ones with the QoS ``stream``."""
        node, msg, spec = self.node, self.msg, self.spec
        publishers = {
            "odom": node.create_publisher(msg["Odometry"], "odom", stream),
            "joint_states": node.create_publisher(msg["JointState"], "joint_states", stream),
            "/diagnostics": node.create_publisher(msg["DiagnosticArray"], "/diagnostics", stream),
            "mode": node.create_publisher(msg["String"], "mode", stream),
            "sigma": node.create_publisher(msg["UInt8"], "sigma", stream),
            "reference_pose": node.create_publisher(msg["PoseStamped"], "reference_pose", stream),
            STATUS_TOPIC: node.create_publisher(msg["String"], STATUS_TOPIC, 10),
        }
        if spec.truth:
            publishers["sim/true_pose"] = node.create_publisher(
                msg["PoseStamped"], "sim/true_pose", stream
            )
        if spec.clock:
            publishers["/clock"] = node.create_publisher(msg["Clock"], "/clock", stream)
        return publishers

    def _take_requests(self, path: Any, twist_stamped: Any, set_bool: Any, trigger: Any) -> None:
        """The subscriptions of SUBSCRIPTIONS and the services of SERVICES (their message and
        service types: nav_msgs/Path, geometry_msgs/TwistStamped, std_srvs' SetBool and
        Trigger)."""
        node = self.node
        node.create_subscription(self.msg["UInt8"], "sigma_request", self._sigma_request, 10)
        node.create_subscription(path, "path", self._path, 10)
        node.create_subscription(twist_stamped, "reference_twist", self._twist, 10)
        node.create_service(set_bool, "set_dexterous", self._set_dexterous)
        node.create_service(trigger, "stop", self._trigger("STOP"))
        node.create_service(trigger, "resume", self._trigger("RESUME"))

    def _set_publishing_state(self, control_rate: float) -> None:
        """What publishing keeps from one record to the next: which rows it publishes (of the
        control loop's at ``control_rate`` [Hz]), when /diagnostics is due, the covariances,
        the worst lateness since the last /diagnostics, the stamps' offset, the reference."""
        settings = self.settings
        self._every = (
            1 if settings.rate_hz is None else max(1, round(control_rate / settings.rate_hz))
        )
        self._diagnostics_every = 1.0 / settings.diagnostics_rate_hz
        self._next_diagnostics: float | None = None
        self._rows = 0
        self._pose_covariance = _diagonal(settings.pose_covariance_diagonal)
        self._twist_covariance = _diagonal(settings.twist_covariance_diagonal)
        self._worst_lateness = math.nan
        self.stamp_offset = self.spec.stamp_offset
        self._reference_status = "the scenario's trajectory"
        """The last path or twist taken or refused: the controller's status in /diagnostics."""

    def start(self) -> None:
        self._spinner.start()

    def _spin(self) -> None:
        with contextlib.suppress(Exception):  # the context's shutdown ends the spin
            self.executor.spin()

    # -- what it takes ---------------------------------------------------------------------
    def forward(self, line: str | tuple[Any, ...]) -> str:
        """Send an operator line (or a reference: :func:`path_request`, :func:`twist_request`)
        to the controller's process; its one-line answer."""
        with self._lock:
            try:
                self.commands.send(line)
                if self.commands.poll(ANSWER_TIMEOUT):
                    reply = str(self.commands.recv())
                else:
                    reply = f"ERR the controller did not answer within {ANSWER_TIMEOUT:g} s"
            except (EOFError, OSError):
                reply = "ERR the controller's run has ended"
        if reply.startswith("ERR"):
            self.refused += 1
        return reply

    def _sigma_request(self, message: Any) -> None:
        self.requests["sigma_request"] += 1
        value = int(message.data)
        if value not in MODE_NAMES:
            self.refused += 1
            self.node.get_logger().warning(
                f"sigma_request {value}: refused, sigma is 0 (energy-saving) or 1 (dexterous)"
            )
            return
        reply = self.forward("MODE " + MODE_NAMES[value].upper().replace("-", "_"))
        if reply.startswith("ERR"):
            self.node.get_logger().warning(f"sigma_request {value}: {reply_parts(reply)[1]}")

    def _status(self, line: str, refused: bool) -> None:
        """A path's or a twist's outcome: in the node's log and on reference_status."""
        if refused:
            self.refused += 1
            self.node.get_logger().warning(line)
        else:
            self.node.get_logger().info(line)
        self._reference_status = line
        message = self.msg["String"]()
        message.data = line
        self._send(STATUS_TOPIC, message)

    def _path(self, message: Any) -> None:
        self.requests["path"] += 1
        request = path_request(message, self.settings.odom_frame_id)
        if isinstance(request, str):
            self._status(f"path refused: {request}", refused=True)
            return
        ok, text = reply_parts(self.forward(request))
        self._status(f"path {'taken' if ok else 'refused'}: {text}", refused=not ok)

    def _twist(self, message: Any) -> None:
        self.requests["reference_twist"] += 1
        request = twist_request(message, self.settings)
        if isinstance(request, str):
            self._status(f"reference_twist refused: {request}", refused=True)
            return
        ok, text = reply_parts(self.forward(request))
        if not ok:
            self._status(f"reference_twist refused: {text}", refused=True)

    def _set_dexterous(self, request: Any, response: Any) -> Any:
        self.requests["set_dexterous"] += 1
        mode = MODE_NAMES[1 if request.data else 0]
        response.success, response.message = reply_parts(
            self.forward("MODE " + mode.upper().replace("-", "_"))
        )
        return response

    def _trigger(self, verb: str) -> Any:
        def serve(request: Any, response: Any) -> Any:
            self.requests[verb.lower()] += 1
            response.success, response.message = reply_parts(self.forward(verb))
            return response

        return serve

    # -- what it publishes -----------------------------------------------------------------
    def publish(self, records: np.ndarray) -> None:
        for record in records:
            self._publish(record)

    def _stamp(self, message: Any, seconds: float, frame: str) -> None:
        message.header.stamp.sec, message.header.stamp.nanosec = to_stamp(
            seconds + self.stamp_offset
        )
        message.header.frame_id = frame

    def _publish(self, record: Any) -> None:
        t = float(record["t"])
        lateness = float(record["lateness"])
        if not math.isnan(lateness) and not lateness <= self._worst_lateness:
            self._worst_lateness = lateness
        if "/clock" in self.publishers:
            clock = self.msg["Clock"]()
            clock.clock.sec, clock.clock.nanosec = to_stamp(t)
            self._send("/clock", clock)
        if record["row"]:
            if self._rows % self._every == 0:
                self._publish_state(record)
            self._rows += 1
        if self._next_diagnostics is None or t >= self._next_diagnostics - 1e-9:
            self._next_diagnostics = t + self._diagnostics_every
            self._publish_diagnostics(record)

    def _send(self, topic: str, message: Any) -> None:
        self.publishers[topic].publish(message)
        self.published[topic] += 1

    def _publish_state(self, record: Any) -> None:
        settings = self.settings
        stamp = float(record["stamp"])
        x, y, theta = (float(v) for v in record["pose"])
        vx, vy, wz = (float(v) for v in record["twist"])
        odom = self.msg["Odometry"]()
        self._stamp(odom, stamp, settings.odom_frame_id)
        odom.child_frame_id = settings.base_frame_id
        _pose(odom.pose.pose, x, y, theta)
        odom.pose.covariance = self._pose_covariance
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = vx, vy
        odom.twist.twist.angular.z = wz
        odom.twist.covariance = self._twist_covariance
        self._send("odom", odom)
        joints = self.msg["JointState"]()
        self._stamp(joints, stamp, "")
        joints.name = list(JOINTS)
        joints.position = [float(v) for v in record["wheel_position"]]
        joints.velocity = [float(v) for v in record["wheel_velocity"]]
        effort = [float(v) for v in record["effort"]]
        # Not every drive reports its Iq (Get_Iq off): the field is empty, as REP 'not reported'.
        joints.effort = effort if all(math.isfinite(v) for v in effort) else []
        self._send("joint_states", joints)
        t = float(record["t"])
        sigma = int(record["sigma"])
        mode = self.msg["String"]()
        mode.data = MODE_NAMES.get(sigma, "unknown")
        self._send("mode", mode)
        sigma_message = self.msg["UInt8"]()
        sigma_message.data = max(0, sigma)
        self._send("sigma", sigma_message)
        reference = self.msg["PoseStamped"]()
        self._stamp(reference, t, settings.odom_frame_id)
        _pose(reference.pose, *(float(v) for v in record["reference"]))
        self._send("reference_pose", reference)
        if "sim/true_pose" in self.publishers and math.isfinite(float(record["truth"][0])):
            truth = self.msg["PoseStamped"]()
            self._stamp(truth, t, settings.odom_frame_id)
            _pose(truth.pose, *(float(v) for v in record["truth"]))
            self._send("sim/true_pose", truth)

    def _publish_diagnostics(self, record: Any) -> None:
        """/diagnostics of ``record``: one status for each drive, in wheel order, then the
        controller's."""
        array = self.msg["DiagnosticArray"]()
        self._stamp(array, float(record["t"]), "")
        state = STATES[int(record["state"])]
        running = state.value in ("running", "paused")
        for i, wheel in enumerate(WHEELS):
            array.status.append(self._drive_status(record, i, wheel, running))
        array.status.append(self._controller_status(record, state))
        self._send("/diagnostics", array)

    def _drive_status(self, record: Any, i: int, wheel: Wheel, running: bool) -> Any:
        """Drive i's (``wheel``'s) diagnostic status: STALE without a recent heartbeat, ERROR
        with errors, WARN out of closed loop while the controller is ``running`` (or paused),
        OK otherwise."""
        status_type, key_value = self.msg["DiagnosticStatus"], self.msg["KeyValue"]
        node_id = self.scenario.robot.node_id(wheel)
        status = status_type()
        status.name = f"{self.settings.node_name}: drive {wheel.key}"
        status.hardware_id = f"odrive node {node_id}"
        axis_state, errors = int(record["axis_state"][i]), int(record["axis_error"][i])
        age = float(record["heartbeat_age"][i])
        if math.isnan(age) or age > STALE_HEARTBEAT:
            status.level = status_type.STALE
            status.message = "no heartbeat" if math.isnan(age) else f"silent for {age:.2f} s"
        elif errors:
            status.level = status_type.ERROR
            status.message = f"{state_name(axis_state)}: {error_names(errors)}"
        elif running and axis_state != _CLOSED_LOOP:
            status.level = status_type.WARN
            status.message = f"{state_name(axis_state)} while the controller runs"
        else:
            status.level = status_type.OK
            status.message = state_name(axis_state)
        values = {
            "node_id": str(node_id),
            "axis_state": state_name(axis_state),
            "axis_error": error_names(errors),
            "heartbeat_age_s": _reported(age, "{:.3f}"),
            "fet_temperature_degC": _reported(float(record["fet_temperature"][i])),
            "motor_temperature_degC": _reported(float(record["motor_temperature"][i])),
            "bus_voltage_V": _reported(float(record["bus_voltage"][i])),
            "effort_Nm": _reported(float(record["effort"][i]), "{:.4f}"),
        }
        status.values = [key_value(key=k, value=v) for k, v in values.items()]
        return status

    def _controller_status(self, record: Any, state: NodeState) -> Any:
        """The controller's diagnostic status, in ``state``: ERROR once stopped for a reason,
        OK otherwise; the worst lateness since the last one is reported and starts over."""
        status_type, key_value = self.msg["DiagnosticStatus"], self.msg["KeyValue"]
        status = status_type()
        status.name = f"{self.settings.node_name}: controller"
        status.hardware_id = "mecanum-hil"
        reason = bytes(record["stop_reason"]).decode("utf-8", "replace")
        sigma, requested = int(record["sigma"]), int(record["sigma_requested"])
        if reason:
            status.level, status.message = status_type.ERROR, f"stopped: {reason}"
        else:
            status.level, status.message = status_type.OK, state.value
        lateness = self._worst_lateness
        self._worst_lateness = math.nan
        values = {
            "state": state.value,
            "mode": MODE_NAMES.get(sigma, "none yet"),
            "sigma": str(sigma) if sigma >= 0 else "none yet",
            "sigma_requested": str(requested) if requested >= 0 else "none yet",
            "stop_reason": reason or "none",
            "reference": self._reference_status,
            "lateness_max_ms": "lockstep" if math.isnan(lateness) else f"{lateness * 1e3:.3f}",
            "t_s": f"{float(record['t']):.3f}",
        }
        status.values = [key_value(key=k, value=v) for k, v in values.items()]
        return status

    def wait_for_subscriber(self) -> None:
        """Up to ``ros.wait_for_subscriber`` [s] for a subscriber of odom to be matched."""
        deadline = time.monotonic() + self.settings.wait_for_subscriber
        odom = self.publishers["odom"]
        while time.monotonic() < deadline and odom.get_subscription_count() == 0:
            time.sleep(0.02)

    def figures(self) -> dict[str, Any]:
        return {
            "published": dict(self.published),
            "requests": dict(self.requests),
            "refused": self.refused,
        }

    def close(self) -> None:
        import rclpy

        with contextlib.suppress(Exception):
            self.executor.shutdown(timeout_sec=1.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        with contextlib.suppress(Exception):
            rclpy.try_shutdown(context=self.context)
        self._spinner.join(timeout=2.0)


def _seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _yaw(orientation: Any) -> float:
    """The yaw of a quaternion [rad] (REP 103: about z up)."""
    q = orientation
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def path_request(message: Any, frame: str) -> tuple[Any, ...] | str:
    """A nav_msgs/Path as the request the controller's process takes (("path", times [s]
    relative to the first stamp, [(x, y, yaw)])), or why it is refused (one line)."""
    if message.header.frame_id != frame:
        return f"its frame is {message.header.frame_id!r}, not {frame!r}"
    poses = list(message.poses)
    for i, pose in enumerate(poses):
        if pose.header.frame_id not in ("", frame):
            return f"pose {i}'s frame is {pose.header.frame_id!r}, not {frame!r}"
    stamps = [_seconds(p.header.stamp) for p in poses]
    times = [s - stamps[0] for s in stamps] if stamps else []
    points = [(p.pose.position.x, p.pose.position.y, _yaw(p.pose.orientation)) for p in poses]
    reason = path_refusal(times, points)
    return ("path", times, points) if reason is None else reason


def twist_request(message: Any, settings: config.Ros) -> tuple[Any, ...] | str:
    """A geometry_msgs/TwistStamped as the request the controller's process takes (("twist",
    "world" in odom's frame or "body" in base_link's, (vx, vy, wz))), or why it is refused."""
    frame = message.header.frame_id
    frames = {settings.odom_frame_id: "world", settings.base_frame_id: "body"}
    if frame not in frames:
        return (
            f"its frame is {frame!r}, not {settings.base_frame_id!r} or {settings.odom_frame_id!r}"
        )
    twist = message.twist
    values = (float(twist.linear.x), float(twist.linear.y), float(twist.angular.z))
    if not all(math.isfinite(v) for v in values):
        return "its twist must be finite"
    return ("twist", frames[frame], values)


def _diagonal(values: tuple[float, ...]) -> list[float]:
    """A row-major 6x6 covariance with ``values`` on its diagonal."""
    matrix = [0.0] * 36
    for i, value in enumerate(values):
        matrix[7 * i] = float(value)
    return matrix


def _pose(pose: Any, x: float, y: float, theta: float) -> None:
    """A planar pose into a geometry_msgs/Pose (REP 103: z up, yaw about it)."""
    pose.position.x, pose.position.y = x, y
    pose.orientation.z, pose.orientation.w = math.sin(0.5 * theta), math.cos(0.5 * theta)


def _reported(value: float, form: str = "{:.2f}") -> str:
    return "not reported" if math.isnan(value) else form.format(value)


def _woken(conn: Any, wake: Any, publisher: Publisher) -> bool:
    """Wait for a nudge or a message of the run (IDLE_POLL at most); whether the run ends."""
    try:
        ready = multiprocessing.connection.wait([conn, wake], timeout=IDLE_POLL)
        if wake in ready:
            while wake.poll(0):
                wake.recv_bytes()
        if conn in ready:
            message = conn.recv()
            if isinstance(message, tuple) and message[0] == "offset":
                publisher.stamp_offset = float(message[1])
                return False
            return True
    except (EOFError, OSError):
        return True
    return False


def serve(spec: BridgeSpec, conn: Any, commands: Any, wake: Any) -> None:
    """The ROS process: publish what the ring holds until the run says it has ended, woken by
    ``wake`` (a record was put) rather than polling: it then runs just after the loop's
    period, not at random instants that may be the loop's next start."""
    ignore_group_signals()  # the run decides when this process ends, not the terminal
    parent = multiprocessing.parent_process()
    parent_death_signal(signal.SIGKILL)
    if parent is not None and os.getppid() != parent.pid:
        return
    os.nice(ROS_NICE)
    with contextlib.suppress(OSError):  # what bench's CPU figures know this process by
        Path("/proc/self/comm").write_text(PROCESS_NAME)
    ring = SharedRing(RECORD_DTYPE, spec.capacity, spec.ring)
    try:
        publisher = Publisher(spec, commands)
    except Exception as exc:  # a missing library, a bad name: the run says it, in one line
        ring.release()
        with contextlib.suppress(OSError):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    publisher.start()
    publisher.wait_for_subscriber()
    try:
        conn.send("ready")
    except OSError:
        publisher.close()
        ring.release()
        return
    parent_death_signal(signal.SIGTERM)
    try:
        while True:
            ending = _woken(conn, wake, publisher)
            publisher.publish(ring.take())
            if ending:
                break
        time.sleep(0.05)  # the last messages on their way before the node goes
    finally:
        figures = publisher.figures()
        publisher.close()
        ring.release()
        with contextlib.suppress(OSError):
            conn.send(figures)
