"""A ROS 2 user's program, as one would write it with rclpy: it knows the topic and service
table of docs/ros2.md, not the stack's classes. The ROS tests run it in a process of its own.

It subscribes to everything ``--ros`` publishes, prints ``ready``, calls the services given with
``--call NAME[=BOOL]@T`` once the odometry's stamps reach T [s], publishes ``--publish-sigma
VALUE@T`` on sigma_request, and writes what it received to ``--out`` (JSON) once the run has
been silent for ``--quiet`` seconds (or at ``--timeout``).

A planner's part: ``--path T:FRAME:dt,dx,dy,yaw;...`` publishes a nav_msgs/Path in FRAME once
the odometry's stamps reach T, its poses offset from the odometry's position then, stamped from
then on by dt [s]; ``--twist VX,VY,WZ@T0-T1`` publishes a TwistStamped in base_link at 20 Hz
from T0 to T1 (a teleop's part).
"""

import argparse
import json
import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt8
from std_srvs.srv import SetBool, Trigger


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def nanoseconds(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def yaw(q):
    return 2.0 * math.atan2(q.z, q.w)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--namespace", default="")
    parser.add_argument("--out", required=True)
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--quiet", type=float, default=2.0)
    parser.add_argument("--call", action="append", default=[])
    parser.add_argument("--publish-sigma", action="append", default=[])
    parser.add_argument("--path", action="append", default=[])
    parser.add_argument("--twist", action="append", default=[])
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("user_client")
    ns = args.namespace.rstrip("/")
    got = {
        name: []
        for name in (
            "odom",
            "joint_states",
            "diagnostics",
            "mode",
            "sigma",
            "reference_pose",
            "true_pose",
            "clock",
            "reference_status",
        )
    }
    last = {"at": None}

    def keep(name, entry):
        got[name].append(entry)
        last["at"] = time.monotonic()

    def on_odom(m):
        keep(
            "odom",
            {
                "ns": nanoseconds(m.header.stamp),
                "frame": m.header.frame_id,
                "child": m.child_frame_id,
                "x": m.pose.pose.position.x,
                "y": m.pose.pose.position.y,
                "theta": yaw(m.pose.pose.orientation),
                "vx": m.twist.twist.linear.x,
                "vy": m.twist.twist.linear.y,
                "wz": m.twist.twist.angular.z,
                "pose_cov": list(m.pose.covariance),
                "twist_cov": list(m.twist.covariance),
            },
        )

    def on_joints(m):
        keep(
            "joint_states",
            {
                "ns": nanoseconds(m.header.stamp),
                "name": list(m.name),
                "position": list(m.position),
                "velocity": list(m.velocity),
                "effort": list(m.effort),
            },
        )

    def on_diagnostics(m):
        keep(
            "diagnostics",
            {
                "ns": nanoseconds(m.header.stamp),
                "status": [
                    {
                        "name": s.name,
                        "level": int.from_bytes(s.level, "little")
                        if isinstance(s.level, bytes)
                        else int(s.level),
                        "message": s.message,
                        "hardware_id": s.hardware_id,
                        "values": {kv.key: kv.value for kv in s.values},
                    }
                    for s in m.status
                ],
            },
        )

    def pose_entry(m):
        return {
            "ns": nanoseconds(m.header.stamp),
            "frame": m.header.frame_id,
            "x": m.pose.position.x,
            "y": m.pose.position.y,
            "theta": yaw(m.pose.orientation),
        }

    stream = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Odometry, f"{ns}/odom", on_odom, stream)
    node.create_subscription(JointState, f"{ns}/joint_states", on_joints, stream)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, stream)
    node.create_subscription(String, f"{ns}/mode", lambda m: keep("mode", m.data), stream)
    node.create_subscription(UInt8, f"{ns}/sigma", lambda m: keep("sigma", m.data), stream)
    node.create_subscription(
        PoseStamped, f"{ns}/reference_pose", lambda m: keep("reference_pose", pose_entry(m)), stream
    )
    node.create_subscription(
        PoseStamped, f"{ns}/sim/true_pose", lambda m: keep("true_pose", pose_entry(m)), stream
    )
    node.create_subscription(Clock, "/clock", lambda m: keep("clock", nanoseconds(m.clock)), stream)
    node.create_subscription(
        String, f"{ns}/reference_status", lambda m: keep("reference_status", m.data), 10
    )
    sigma_publisher = node.create_publisher(UInt8, f"{ns}/sigma_request", 10)
    path_publisher = node.create_publisher(Path, f"{ns}/path", 10)
    twist_publisher = node.create_publisher(TwistStamped, f"{ns}/reference_twist", 10)
    clients = {
        "set_dexterous": node.create_client(SetBool, f"{ns}/set_dexterous"),
        "stop": node.create_client(Trigger, f"{ns}/stop"),
        "resume": node.create_client(Trigger, f"{ns}/resume"),
    }
    plan = []
    for item in args.call:
        what, at = item.rsplit("@", 1)
        name, _, value = what.partition("=")
        plan.append({"kind": "call", "name": name, "value": value == "true", "at": float(at)})
    for item in args.publish_sigma:
        value, at = item.rsplit("@", 1)
        plan.append(
            {"kind": "publish", "name": "sigma_request", "value": int(value), "at": float(at)}
        )
    for item in args.path:
        at, frame, poses = item.split(":", 2)
        steps = [[float(v) for v in pose.split(",")] for pose in poses.split(";")]
        plan.append(
            {"kind": "path", "name": "path", "frame": frame, "steps": steps, "at": float(at)}
        )
    twists = []
    for item in args.twist:
        values, span = item.split("@")
        begin, end = (float(v) for v in span.split("-"))
        twists.append({"twist": [float(v) for v in values.split(",")], "from": begin, "to": end})
    next_twist = {"at": 0.0}
    plan.sort(key=lambda p: p["at"])
    calls = []
    pending = []
    print("ready", flush=True)
    started = time.monotonic()
    while time.monotonic() - started < args.timeout:
        rclpy.spin_once(node, timeout_sec=0.01)
        now = got["odom"][-1]["ns"] * 1e-9 if got["odom"] else None
        while plan and now is not None and now >= plan[0]["at"]:
            step = plan.pop(0)
            entry = {**step, "called_at": now}
            if step["kind"] == "publish":
                sigma_publisher.publish(UInt8(data=step["value"]))
                calls.append(entry)
                continue
            if step["kind"] == "path":
                here = got["odom"][-1]
                path = Path()
                path.header.frame_id = step["frame"]
                path.header.stamp = node.get_clock().now().to_msg()
                sent = []
                for dt, dx, dy, heading in step["steps"]:
                    pose = PoseStamped()
                    pose.header.frame_id = step["frame"]
                    stamp = here["ns"] + round(dt * 1e9)
                    pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(stamp, 10**9)
                    pose.pose.position.x = here["x"] + dx
                    pose.pose.position.y = here["y"] + dy
                    pose.pose.orientation.z = math.sin(heading / 2)
                    pose.pose.orientation.w = math.cos(heading / 2)
                    path.poses.append(pose)
                    sent.append([stamp * 1e-9, pose.pose.position.x, pose.pose.position.y, heading])
                path_publisher.publish(path)
                calls.append({**entry, "poses": sent})
                continue
            client = clients[step["name"]]
            if not client.wait_for_service(timeout_sec=2.0):
                entry["error"] = "service not available"
                calls.append(entry)
                continue
            request = (
                SetBool.Request(data=step["value"])
                if step["name"] == "set_dexterous"
                else Trigger.Request()
            )
            pending.append((entry, client.call_async(request)))
        for twist in twists:
            if now is not None and twist["from"] <= now < twist["to"] and now >= next_twist["at"]:
                next_twist["at"] = now + 0.05
                message = TwistStamped()
                message.header.frame_id = "base_link"
                message.header.stamp = node.get_clock().now().to_msg()
                vx, vy, wz = twist["twist"]
                message.twist.linear.x, message.twist.linear.y = vx, vy
                message.twist.angular.z = wz
                twist_publisher.publish(message)
                twist.setdefault("sent_at", []).append(now)
        for entry, future in list(pending):
            if future.done():
                pending.remove((entry, future))
                response = future.result()
                entry.update(
                    success=response.success,
                    message=response.message,
                    answered_at=got["odom"][-1]["ns"] * 1e-9,
                )
                calls.append(entry)
        if last["at"] is not None and time.monotonic() - last["at"] > args.quiet and not pending:
            break
    with open(args.out, "w") as handle:
        json.dump(
            {"got": got, "calls": calls, "twists": twists, "unanswered": len(pending) + len(plan)},
            handle,
        )
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
