"""ODrive CAN Simple, encoded and decoded strictly through the project's DBC (cantools).

can_id = node_id << 5 | cmd_id, 11-bit IDs; the DBC defines every message for node 0.
Inside the stack wheel speeds are [rad/s] of the wheel; on the wire motor turns [rev/s].
"""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from pathlib import Path
from typing import NamedTuple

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


class WireMessage(can.Message):  # type: ignore[misc]
    """A can.Message whose copies are cheap (python-can's virtual bus copies every frame)."""

    __slots__ = ()

    def __deepcopy__(self, memo: object) -> WireMessage:
        return WireMessage(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            is_extended_id=self.is_extended_id,
            is_remote_frame=self.is_remote_frame,
            is_error_frame=self.is_error_frame,
            channel=self.channel,
            dlc=self.dlc,
            data=bytearray(self.data),
            is_fd=self.is_fd,
            is_rx=self.is_rx,
        )


_STRUCT_CODES = {
    (8, False): "B",
    (16, False): "H",
    (32, False): "I",
    (8, True): "b",
    (16, True): "h",
    (32, True): "i",
}


class _Layout:
    """A message's byte-aligned little-endian layout, derived from its DBC entry.

    Used in place of cantools' general bit packer for messages that allow it; produces the same
    bytes (a test holds the two equal) with the same strictness: every signal present, integers
    in their DBC range, floats finite and representable.
    """

    def __init__(self, spec: cantools.database.Message) -> None:
        fields = sorted(spec.signals, key=lambda signal: signal.start)
        codes, position = "<", 0
        self.names: list[str] = []
        self.bounds: list[tuple[float, float] | None] = []
        self.masks: list[tuple[int, int]] = []
        """(index, mask) of fields narrower than their byte (a flag bit): the rest is unused."""
        for signal in fields:
            aligned = signal.byte_order == "little_endian" and signal.start % 8 == 0
            if not aligned or signal.scale != 1 or signal.offset != 0 or signal.start < position:
                raise ValueError(f"{spec.name}.{signal.name} is not byte-aligned")
            codes += "x" * ((signal.start - position) // 8)
            if signal.is_float:
                if signal.length != 32:
                    raise ValueError(f"{spec.name}.{signal.name}: only float32 is laid out")
                codes += "f"
                self.bounds.append(None)
            else:
                narrow = signal.length < 8 and not signal.is_signed
                code = "B" if narrow else _STRUCT_CODES.get((signal.length, signal.is_signed))
                if code is None:
                    raise ValueError(f"{spec.name}.{signal.name}: {signal.length} bits")
                if narrow:
                    self.masks.append((len(self.names), (1 << signal.length) - 1))
                low = -(2 ** (signal.length - 1)) if signal.is_signed else 0
                high = 2 ** (signal.length - 1) - 1 if signal.is_signed else 2**signal.length - 1
                if signal.minimum is not None:
                    low = max(low, signal.minimum)
                if signal.maximum is not None:
                    high = min(high, signal.maximum)
                codes += code
                self.bounds.append((low, high))
            self.names.append(signal.name)
            position = signal.start + max(signal.length, 8 if not signal.is_float else 0)
        codes += "x" * ((spec.length * 8 - position) // 8)
        self.struct = struct.Struct(codes)
        if self.struct.size != spec.length:
            raise ValueError(
                f"{spec.name}: layout of {self.struct.size} bytes, DBC says {spec.length}"
            )

    def pack(self, values: Mapping[str, float]) -> bytes:
        ordered = []
        for name, bounds in zip(self.names, self.bounds, strict=True):
            value = values[name]
            if bounds is None:
                if abs(value) > FLOAT32_MAX:
                    raise ValueError(f"{name} = {value} exceeds float32")
                ordered.append(float(value))
            else:
                if value != int(value) or not bounds[0] <= value <= bounds[1]:
                    raise ValueError(f"{name} = {value} outside {bounds[0]}..{bounds[1]}")
                ordered.append(int(value))
        if len(values) != len(self.names):
            raise ValueError(f"unknown signals {sorted(set(values) - set(self.names))}")
        return self.struct.pack(*ordered)

    def unpack(self, data: bytes) -> dict[str, float]:
        values = self.struct.unpack(data)
        if self.masks:
            values = list(values)  # type: ignore[assignment]
            for index, mask in self.masks:
                values[index] &= mask  # type: ignore[index]
        return dict(zip(self.names, values, strict=True))


FLOAT32_MAX = 3.4028234663852886e38
_INFINITIES = (math.inf, -math.inf)


class Frame(NamedTuple):
    """A decoded CAN Simple frame (a named tuple: cheap to make, thousands a second)."""

    node: int
    command: Command
    signals: Mapping[str, float] = {}  # shared but never mutated: decode makes a new dict
    remote: bool = False
    timestamp: float = 0.0


_COMMANDS = {int(c): c for c in Command}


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
        self._layouts: dict[Command, _Layout] = {}
        for command, spec in self._messages.items():
            with contextlib.suppress(ValueError):  # else cantools packs it (Heartbeat's flag bit)
                self._layouts[command] = _Layout(spec)

    def uses_layout(self, command: Command) -> bool:
        """Whether ``command`` is packed by its DBC-derived struct layout (else by cantools)."""
        return command in self._layouts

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
        values = signals or {}
        for name, value in values.items():
            if not math.isfinite(value):
                raise ProtocolError(f"{spec.name}.{name} = {value}: not finite", "non_finite")
        layout = self._layouts.get(command)
        try:
            data = layout.pack(values) if layout is not None else spec.encode(values, strict=True)
        except (EncodeError, KeyError, ValueError, struct.error) as exc:
            raise ProtocolError(
                f"{spec.name}: cannot encode {values}: {exc}", "out_of_range"
            ) from None
        return WireMessage(
            arbitration_id=make_id(node, command),
            data=data,
            is_extended_id=False,
            timestamp=timestamp,
        )

    def request(self, command: Command, node: int, timestamp: float = 0.0) -> can.Message:
        """An RTR frame asking ``node`` for ``command`` (a Get message)."""
        return WireMessage(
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
        node, cmd = can_id >> CMD_BITS, can_id & CMD_MASK
        command = _COMMANDS.get(cmd)
        if command is None:
            raise ProtocolError(f"frame 0x{can_id:03X}: unknown command 0x{cmd:02X}", "unknown_id")
        spec = self._messages[command]
        if message.is_remote_frame:
            return Frame(node, command, remote=True, timestamp=message.timestamp)
        data = bytes(message.data)
        if len(data) != spec.length:
            raise ProtocolError(
                f"frame 0x{can_id:03X} ({spec.name}): length {len(data)}, expected {spec.length}",
                "wrong_length",
            )
        layout = self._layouts.get(command)
        if layout is not None:
            signals = layout.unpack(data)
        else:
            signals = spec.decode(data, decode_choices=False, scaling=True)  # type: ignore[assignment]
        for name, value in signals.items():
            if value != value or value in _INFINITIES:  # not math.isfinite, without a call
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
