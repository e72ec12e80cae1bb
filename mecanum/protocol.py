"""ODrive CAN Simple, encoded and decoded strictly through the project's DBC (cantools).

can_id = node_id << 5 | cmd_id, 11-bit IDs; the DBC defines every message for node 0.
Inside the stack wheel speeds are [rad/s] of the wheel; on the wire motor turns [rev/s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from pathlib import Path

import can
import cantools
from cantools.database.errors import EncodeError

from mecanum.config import Robot
from mecanum.errors import ProtocolError
from mecanum.kinematics import WHEELS, Wheel

DBC_PATH = Path(__file__).resolve().parent.parent / "config" / "odrive_cansimple.dbc"
NODE_BITS = 6
CMD_BITS = 5
CMD_MASK = (1 << CMD_BITS) - 1
MAX_NODE = (1 << NODE_BITS) - 1


class Command(IntEnum):
    """The CAN Simple commands the stack uses (cmd_id)."""

    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_VEL = 0x0D
    SET_LIMITS = 0x0F
    CLEAR_ERRORS = 0x18


class AxisState(IntEnum):
    UNDEFINED = 0
    IDLE = 1
    CLOSED_LOOP_CONTROL = 8


class ControlMode(IntEnum):
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    PASSTHROUGH = 1
    VEL_RAMP = 2


class AxisError(IntFlag):
    """Firmware 0.6 error bits the simulator raises."""

    NONE = 0
    MISSING_INPUT = 0x00000040
    WATCHDOG_TIMER_EXPIRED = 0x01000000
    ESTOP_REQUESTED = 0x02000000


def error_names(bits: int) -> str:
    """'WATCHDOG_TIMER_EXPIRED|...' or the hex value of unknown bits."""
    known = [flag.name for flag in AxisError if flag and bits & flag and flag.name]
    rest = bits & ~sum(int(flag) for flag in AxisError)
    if rest:
        known.append(f"0x{rest:08X}")
    return "|".join(known) or "none"


def make_id(node: int, command: int) -> int:
    """The 11-bit arbitration ID of ``command`` for ``node``."""
    if not 0 <= node <= MAX_NODE:
        raise ProtocolError(f"node ID {node} outside 0..{MAX_NODE}", "out_of_range")
    if not 0 <= command <= CMD_MASK:
        raise ProtocolError(f"command ID {command} outside 0..{CMD_MASK}", "out_of_range")
    return node << CMD_BITS | command


def split_id(can_id: int) -> tuple[int, int]:
    """(node_id, cmd_id) of an arbitration ID."""
    return can_id >> CMD_BITS, can_id & CMD_MASK


@dataclass(frozen=True)
class Frame:
    """A decoded CAN Simple frame."""

    node: int
    command: Command
    signals: Mapping[str, float] = field(default_factory=dict)
    remote: bool = False
    timestamp: float = 0.0


class Codec:
    """Encode and decode CAN Simple frames through the DBC, refusing anything that does not fit."""

    def __init__(self, dbc_path: str | Path = DBC_PATH) -> None:
        database = cantools.database.load_file(str(dbc_path), strict=True)
        if not isinstance(database, cantools.database.can.Database):
            raise ProtocolError(f"{dbc_path}: not a CAN database", "dbc")
        self._messages = {Command(m.frame_id): m for m in database.messages}
        missing = set(Command) - set(self._messages)
        if missing:
            names = ", ".join(sorted(c.name for c in missing))
            raise ProtocolError(f"{dbc_path}: the DBC lacks {names}", "dbc")

    def message(self, command: Command) -> cantools.database.Message:
        return self._messages[command]

    def encode(
        self,
        command: Command,
        node: int,
        signals: Mapping[str, float] | None = None,
        timestamp: float = 0.0,
    ) -> can.Message:
        """A data frame; raises ProtocolError on a missing, non-finite or out-of-range signal."""
        spec = self._messages[command]
        values = dict(signals or {})
        for name, value in values.items():
            if not math.isfinite(value):
                raise ProtocolError(f"{spec.name}.{name} = {value}: not finite", "non_finite")
        try:
            data = spec.encode(values, strict=True)
        except (EncodeError, KeyError) as exc:
            raise ProtocolError(
                f"{spec.name}: cannot encode {values}: {exc}", "out_of_range"
            ) from None
        return can.Message(
            arbitration_id=make_id(node, command),
            data=data,
            is_extended_id=False,
            timestamp=timestamp,
        )

    def request(self, command: Command, node: int, timestamp: float = 0.0) -> can.Message:
        """An RTR frame asking ``node`` for ``command`` (a Get message)."""
        return can.Message(
            arbitration_id=make_id(node, command),
            is_remote_frame=True,
            is_extended_id=False,
            dlc=self._messages[command].length,
            timestamp=timestamp,
        )

    def decode(self, message: can.Message) -> Frame:
        """Decode a received frame; ProtocolError (with ``kind``) for anything malformed."""
        can_id = message.arbitration_id
        if message.is_error_frame:
            raise ProtocolError(f"frame 0x{can_id:03X}: error frame", "error_frame")
        if message.is_extended_id:
            raise ProtocolError(
                f"frame 0x{can_id:08X}: 29-bit ID, CAN Simple uses 11-bit", "extended_id"
            )
        node, cmd = split_id(can_id)
        try:
            command = Command(cmd)
        except ValueError:
            raise ProtocolError(
                f"frame 0x{can_id:03X}: unknown command 0x{cmd:02X}", "unknown_id"
            ) from None
        spec = self._messages[command]
        if message.is_remote_frame:
            return Frame(node, command, remote=True, timestamp=message.timestamp)
        data = bytes(message.data)
        if len(data) != spec.length:
            raise ProtocolError(
                f"frame 0x{can_id:03X} ({spec.name}): length {len(data)}, expected {spec.length}",
                "wrong_length",
            )
        signals: dict[str, float] = spec.decode(data, decode_choices=False, scaling=True)  # type: ignore[assignment]
        for name, value in signals.items():
            if not math.isfinite(value):  # type: ignore[arg-type]
                raise ProtocolError(
                    f"frame 0x{can_id:03X} ({spec.name}): {name} = {value}", "non_finite"
                )
        return Frame(node, command, signals, timestamp=message.timestamp)  # type: ignore[arg-type]


@dataclass(frozen=True)
class WheelScaling:
    """Wheel [rad/s, rad] <-> motor [rev/s, rev]: rev = rad * gear_ratio / (2 pi) * direction."""

    gear_ratio: float
    directions: tuple[int, int, int, int]

    def to_motor(self, wheel: Wheel, wheel_rad: float) -> float:
        return wheel_rad * self.gear_ratio / (2.0 * math.pi) * self.directions[wheel]

    def to_wheel(self, wheel: Wheel, motor_rev: float) -> float:
        return motor_rev * 2.0 * math.pi / self.gear_ratio * self.directions[wheel]

    @classmethod
    def of(cls, robot: Robot) -> WheelScaling:
        directions = tuple(robot.direction(w) for w in WHEELS)
        return cls(robot.gear_ratio, directions)  # type: ignore[arg-type]


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits on the wire of a classical 11-bit-ID frame, bit stuffing included.

    47 bits of framing plus the data, and at most one stuff bit per four bits of the 34 + 8n
    stuffable bits: 135 bits for 8 data bytes.
    """
    return 47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) // 4
