"""The record a control period hands to the ROS 2 process: fixed size, typed, made in microseconds.

One record a period, running or not (the drives' diagnostics and, in lockstep, /clock go on
through start-up and the stop). A period that made a trace row (``row`` 1) carries that row's
odometry, reference and sigmas: what is published is what trace.csv holds. Once the robot has
run, a period without a row (paused, stopping: ``row`` 2) carries the pose the wheels have
moved the last row's since and the measured twist; before, none (``row`` 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mecanum_hil.controller.node import RECORD_COLUMNS, ControllerNode, NodeState
from mecanum_hil.mecanum.kinematics import forward

STATES = tuple(NodeState)
"""The node's states, by their index in a record."""
REASON_BYTES = 160
"""The stop reason is cut to this many bytes (UTF-8) in a record; the summary has it whole."""
RECORD_DTYPE = np.dtype(
    [
        ("t", "f8"),  # node time [s] of the period
        ("stamp", "f8"),  # the encoders' time the odometry refers to [s]
        ("row", "u1"),  # 1: the period made a trace row; 2: odometry without one; 0: none
        ("state", "u1"),  # index in STATES
        ("pose", "f8", 3),  # odometry x [m], y [m], theta [rad]
        ("twist", "f8", 3),  # measured body twist vx [m/s], vy [m/s], wz [rad/s]
        ("reference", "f8", 3),  # x_d [m], y_d [m], theta_ref [rad]
        ("sigma_requested", "i1"),
        ("sigma", "i1"),
        ("wheel_position", "f8", 4),  # wheel angles [rad], wheel order
        ("wheel_velocity", "f8", 4),  # measured wheel speeds [rad/s]
        ("effort", "f8", 4),  # wheel torque [Nm] from Iq; NaN: not reported
        ("axis_state", "u1", 4),
        ("axis_error", "u4", 4),
        ("heartbeat_age", "f4", 4),  # [s] since the drive's last heartbeat; NaN: none yet
        ("fet_temperature", "f4", 4),  # [degC]; NaN: not reported
        ("motor_temperature", "f4", 4),
        ("bus_voltage", "f4", 4),  # [V]; NaN: not reported
        ("truth", "f8", 3),  # the simulator's true pose; NaN: not simulated here
        ("lateness", "f4"),  # [s] the period's start after its deadline; NaN: lockstep
        ("stop_reason", f"S{REASON_BYTES}"),
    ]
)
_COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
_POSE = [_COL[c] for c in ("x", "y", "theta")]
_REFERENCE = [_COL[c] for c in ("x_d", "y_d", "theta_ref")]
_MEASURED = [_COL[f"wheel_meas_{w}"] for w in ("fl", "fr", "rr", "rl")]
_NAN3 = (math.nan, math.nan, math.nan)


class RecordMaker:
    """Makes a controller node's record of a period (a tuple in RECORD_DTYPE's order)."""

    def __init__(self, node: ControllerNode) -> None:
        self.node = node
        robot = node.scenario.robot
        self._to_wheel_torque = node.scenario.drive.torque_constant * robot.gear_ratio
        self._state_index = {state: i for i, state in enumerate(STATES)}
        self._last: tuple[object, ...] | None = None
        """The last row's odometry, reference and sigmas: what a period without a row keeps."""
        self._reason: str | None = None
        self._reason_bytes = b""

    def make(
        self,
        t: float,
        row: Sequence[float] | None,
        lateness: float = math.nan,
        truth: Sequence[float] = _NAN3,
    ) -> tuple[object, ...]:
        node = self.node
        bank = node.bank
        feedback = bank.feedback
        last: tuple[Any, ...]
        if row is not None:
            measured = [row[i] for i in _MEASURED]
            twist = forward(node.geometry, *measured)
            last = (
                row[_COL["t_odometry"]], 1, [row[i] for i in _POSE], twist,
                [row[i] for i in _REFERENCE], int(row[1]), int(row[2]), measured,
            )  # fmt: skip
            self._last = last
        else:
            measured = [drive.velocity * factor for drive, factor in feedback]
            if self._last is None:  # not yet running: no odometry published
                last = (t, 0, node.odometry.pose, _NAN3, _NAN3, -1, -1, measured)
            else:
                # Paused or stopping: the pose the last row's advanced by the wheels since, at
                # the newest encoder sample, and the measured twist (no trace row holds them).
                pose = node.odometry.preview(bank.wheel_angles())
                twist = forward(node.geometry, *measured)
                stamp = bank.odometry_at(t)
                last = (stamp, 2, pose, twist, *self._last[4:7], measured)
        drives = [drive for drive, _ in feedback]
        torque = self._to_wheel_torque
        effort = tuple(
            math.nan if d.iq_at is None else d.iq * torque * (1 if f > 0 else -1)
            for d, f in feedback
        )
        reason = node.stop_reason
        if reason is not self._reason:
            self._reason = reason
            self._reason_bytes = (reason or "").encode("utf-8")[:REASON_BYTES]
        return (
            t, last[0], last[1], self._state_index[node.state], last[2], last[3], last[4],
            last[5], last[6], bank.wheel_angles(), last[7], effort,
            [d.state for d in drives], [d.errors for d in drives],
            [math.nan if d.heartbeat_at is None else t - d.heartbeat_at for d in drives],
            [d.fet_temperature for d in drives], [d.motor_temperature for d in drives],
            [d.bus_voltage for d in drives], truth, lateness, self._reason_bytes,
        )  # fmt: skip
