"""What a bus log says about the end of a run, read with cantools from the DBC, not the codec."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools

from tests.conftest import CONFIG

IDLE = 1
NODES = (0, 1, 2, 3)


@dataclass
class DriveEnd:
    """One node's frames after the host's last Set_Input_Vel to it."""

    last_velocity: float | None = None
    idle_requested_at: float | None = None
    """The first Set_Axis_State IDLE after that last Set_Input_Vel [s, log time]."""
    idle_reported_at: float | None = None
    """The first heartbeat reporting IDLE after the IDLE request [s, log time]."""
    frames_after_idle: list[str] = field(default_factory=list)
    """Host commands to the node after its IDLE request, other than the stop's own."""


def drive_ends(log: Path) -> dict[int, DriveEnd]:
    database = cantools.database.load_file(str(CONFIG / "odrive_cansimple.dbc"), frame_id_mask=0x1F)
    ends: dict[int, DriveEnd] = {}
    for message in can.LogReader(log):
        node = message.arbitration_id >> 5
        try:
            decoded = database.get_message_by_frame_id(message.arbitration_id)
        except KeyError:
            continue
        name = decoded.name
        if message.is_remote_frame:
            continue
        end = ends.setdefault(node, DriveEnd())
        signals = decoded.decode(bytes(message.data), decode_choices=False)
        if name == "Set_Input_Vel":
            if end.idle_requested_at is not None and signals["Input_Vel"] == 0.0:
                continue  # the stop sent again to a drive that had not reported IDLE yet
            ends[node] = DriveEnd(last_velocity=signals["Input_Vel"])
        elif name == "Set_Axis_State":
            if signals["Axis_Requested_State"] == IDLE and end.idle_requested_at is None:
                end.idle_requested_at = message.timestamp
            elif signals["Axis_Requested_State"] != IDLE:
                end.frames_after_idle.append(f"{name} {signals}")
        elif name == "Heartbeat":
            requested = end.idle_requested_at
            if (
                signals["Axis_State"] == IDLE
                and requested is not None
                and end.idle_reported_at is None
                and message.timestamp > requested
            ):
                end.idle_reported_at = message.timestamp
        elif not message.is_rx and end.idle_requested_at is not None:
            end.frames_after_idle.append(name)
    return ends


def assert_stopped_on_the_wire(log: Path, nodes: tuple[int, ...] = NODES) -> dict[int, DriveEnd]:
    """Every node's last velocity command is zero, IDLE follows it and a heartbeat confirms it."""
    ends = drive_ends(log)
    for node in nodes:
        end = ends.get(node)
        assert end is not None, f"node {node}: no frames in {log}"
        assert end.last_velocity == 0.0, f"node {node}: last Input_Vel {end.last_velocity}"
        assert end.idle_requested_at is not None, f"node {node}: no IDLE after the last command"
        assert end.idle_reported_at is not None, f"node {node}: no heartbeat reported IDLE"
        assert not end.frames_after_idle, f"node {node}: {end.frames_after_idle} after IDLE"
    return ends
