"""ODrive CAN Simple, encoded and decoded strictly through the project's DBC (cantools).

can_id = node_id << 5 | cmd_id, 11-bit IDs; the DBC defines every message for node 0.
Inside the stack wheel speeds are [rad/s] of the wheel; on the wire motor turns [rev/s].
"""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from pathlib import Path
from typing import NamedTuple

import can
import cantools
from cantools.database.errors import EncodeError

from mecanum_hil.mecanum import catalog
from mecanum_hil.mecanum.config import Robot
from mecanum_hil.mecanum.errors import ProtocolError
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.layout import Layout

DBC_PATH = catalog.dbc_path()
NODE_BITS = 6
CMD_BITS = 5
CMD_MASK = (1 << CMD_BITS) - 1
MAX_NODE = (1 << NODE_BITS) - 1


class Command(IntEnum):
    """The CAN Simple 0.6 commands (cmd_id): the whole message set of the DBC."""

    GET_VERSION = 0x00
    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    RXSDO = 0x04
    TXSDO = 0x05
    ADDRESS = 0x06
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    SET_LIMITS = 0x0F
    SET_TRAJ_VEL_LIMIT = 0x11
    SET_TRAJ_ACCEL_LIMITS = 0x12
    SET_TRAJ_INERTIA = 0x13
    GET_IQ = 0x14
    GET_TEMPERATURE = 0x15
    REBOOT = 0x16
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    SET_ABSOLUTE_POSITION = 0x19
    SET_POS_GAIN = 0x1A
    SET_VEL_GAINS = 0x1B
    GET_TORQUES = 0x1C
    GET_POWERS = 0x1D
    ENTER_DFU_MODE = 0x1F


DRIVE_TO_HOST = frozenset(
    {
        Command.GET_VERSION,
        Command.HEARTBEAT,
        Command.GET_ERROR,
        Command.TXSDO,
        Command.GET_ENCODER_ESTIMATES,
        Command.GET_IQ,
        Command.GET_TEMPERATURE,
        Command.GET_BUS_VOLTAGE_CURRENT,
        Command.GET_TORQUES,
        Command.GET_POWERS,
    }
)
"""Messages a drive sends (as a data frame); the rest are a host's commands (Address: both)."""
REQUESTS = frozenset(
    {
        Command.GET_VERSION,
        Command.GET_ERROR,
        Command.ADDRESS,
        Command.GET_ENCODER_ESTIMATES,
        Command.GET_IQ,
        Command.GET_TEMPERATURE,
        Command.GET_BUS_VOLTAGE_CURRENT,
        Command.GET_TORQUES,
        Command.GET_POWERS,
    }
)
"""The firmware answers these when asked by RTR or by a data frame with an empty payload."""
SHORT_LENGTHS = {Command.SET_AXIS_STATE: 4, Command.CLEAR_ERRORS: 0}
"""Payloads shorter than the DBC's the firmware accepts: it reads Axis_Requested_State from the
first 4 bytes (ODrive's ROS 2 driver sends 4), and Clear_Errors without Identify (0.5 hosts).
The missing bytes decode as zero."""


class AxisState(IntEnum):
    """Axis states of the 0.6 value table."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14


class ControlMode(IntEnum):
    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ProcedureResult(IntEnum):
    """What the last requested state or procedure came to (the heartbeat's Procedure_Result)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15


class RebootAction(IntEnum):
    REBOOT = 0
    SAVE_CONFIGURATION = 1
    ERASE_CONFIGURATION = 2
    ENTER_DFU_MODE = 3


class AxisError(IntFlag):
    """Firmware 0.6 error bits (Axis_Error, Active_Errors, Disarm_Reason)."""

    NONE = 0
    INITIALIZING = 0x00000001
    SYSTEM_LEVEL = 0x00000002
    TIMING_ERROR = 0x00000004
    MISSING_ESTIMATE = 0x00000008
    BAD_CONFIG = 0x00000010
    DRV_FAULT = 0x00000020
    MISSING_INPUT = 0x00000040
    DC_BUS_OVER_VOLTAGE = 0x00000100
    DC_BUS_UNDER_VOLTAGE = 0x00000200
    DC_BUS_OVER_CURRENT = 0x00000400
    DC_BUS_OVER_REGEN_CURRENT = 0x00000800
    CURRENT_LIMIT_VIOLATION = 0x00001000
    MOTOR_OVER_TEMP = 0x00002000
    INVERTER_OVER_TEMP = 0x00004000
    VELOCITY_LIMIT_VIOLATION = 0x00008000
    POSITION_LIMIT_VIOLATION = 0x00010000
    WATCHDOG_TIMER_EXPIRED = 0x01000000
    ESTOP_REQUESTED = 0x02000000
    SPINOUT_DETECTED = 0x04000000
    BRAKE_RESISTOR_DISARMED = 0x08000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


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


def node_filters(nodes: Iterable[int]) -> list[can.typechecking.CanFilter]:
    """python-can receive filters that pass every standard frame of ``nodes`` and nothing else
    (on SocketCAN the kernel applies them: other IDs never reach the process)."""
    node_mask = MAX_NODE << CMD_BITS
    return [
        can.typechecking.CanFilter(can_id=make_id(node, 0), can_mask=node_mask, extended=False)
        for node in nodes
    ]


def split_id(can_id: int) -> tuple[int, int]:
    """(node_id, cmd_id) of an arbitration ID."""
    return can_id >> CMD_BITS, can_id & CMD_MASK


_new_message = object.__new__
_MESSAGE_SLOTS = frozenset(
    {
        "__weakref__",
        "arbitration_id",
        "bitrate_switch",
        "channel",
        "data",
        "dlc",
        "error_state_indicator",
        "is_error_frame",
        "is_extended_id",
        "is_fd",
        "is_remote_frame",
        "is_rx",
        "timestamp",
    }
)
_FILL_SLOTS = frozenset(can.Message.__slots__) == _MESSAGE_SLOTS


class WireMessage(can.Message):  # type: ignore[misc]
    """A can.Message that is cheap to make and to copy (the virtual bus copies every frame).

    Both fill python-can's slots directly; should a python-can release add a slot, they fall
    back to its constructor, so a message is never left with an unset attribute.
    """

    __slots__ = ()

    @classmethod
    def data_frame(cls, can_id: int, data: bytes, timestamp: float = 0.0) -> WireMessage:
        """A classical data frame with an 11-bit ID."""
        if not _FILL_SLOTS:
            return cls(timestamp=timestamp, arbitration_id=can_id, is_extended_id=False, data=data)
        message = _new_message(cls)
        message.timestamp = timestamp
        message.arbitration_id = can_id
        message.is_extended_id = False
        message.is_remote_frame = False
        message.is_error_frame = False
        message.channel = None
        message.dlc = len(data)
        message.data = bytearray(data)
        message.is_fd = False
        message.is_rx = True
        message.bitrate_switch = False
        message.error_state_indicator = False
        return message

    def __deepcopy__(self, memo: object) -> WireMessage:
        if not _FILL_SLOTS:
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
                bitrate_switch=self.bitrate_switch,
                error_state_indicator=self.error_state_indicator,
            )
        copy = _new_message(WireMessage)
        copy.timestamp = self.timestamp
        copy.arbitration_id = self.arbitration_id
        copy.is_extended_id = self.is_extended_id
        copy.is_remote_frame = self.is_remote_frame
        copy.is_error_frame = self.is_error_frame
        copy.channel = self.channel
        copy.dlc = self.dlc
        copy.data = bytearray(self.data)
        copy.is_fd = self.is_fd
        copy.is_rx = self.is_rx
        copy.bitrate_switch = self.bitrate_switch
        copy.error_state_indicator = self.error_state_indicator
        return copy


class Frame(NamedTuple):
    """A decoded CAN Simple frame (a named tuple: cheap to make, thousands a second)."""

    node: int
    command: Command
    signals: Mapping[str, float] = {}  # shared but never mutated: decode makes a new dict
    remote: bool = False
    timestamp: float = 0.0


_new_frame = tuple.__new__
"""Frame from a tuple, as NamedTuple._make does, without its keyword handling (each frame)."""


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
        # (command, DBC entry, struct layout or None: cantools packs it), indexed by cmd_id.
        self._by_cmd_id: list[tuple[Command, cantools.database.Message, Layout | None] | None]
        self._by_cmd_id = [None] * (CMD_MASK + 1)
        for command, spec in self._messages.items():
            layout = None
            with contextlib.suppress(ValueError):
                layout = Layout(spec)
            self._by_cmd_id[command] = (command, spec, layout)

    def uses_layout(self, command: Command) -> bool:
        """Whether ``command`` is packed by its DBC-derived struct layout (else by cantools)."""
        entry = self._by_cmd_id[command]
        return entry is not None and entry[2] is not None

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
        if not 0 <= node <= MAX_NODE:
            make_id(node, command)  # raises, naming the node
        values = signals or {}
        entry = self._by_cmd_id[command] if 0 <= command <= CMD_MASK else None
        if entry is None:
            raise ProtocolError(f"command 0x{command:02X} is not in the DBC", "unknown_id")
        _, spec, layout = entry
        try:
            if layout is not None:
                data = layout.pack(values)
            else:
                self._check_finite(command, values)
                data = spec.encode(values, strict=True)
        except (EncodeError, KeyError, ValueError, TypeError, struct.error) as exc:
            raise self._encode_error(command, values, exc) from None
        return WireMessage.data_frame(node << CMD_BITS | command, data, timestamp)

    def _check_finite(self, command: Command, values: Mapping[str, float]) -> None:
        for name, value in values.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ProtocolError(
                    f"{self._messages[command].name}.{name} = {value}: not finite", "non_finite"
                )

    def _encode_error(
        self, command: Command, values: Mapping[str, float], exc: Exception
    ) -> ProtocolError:
        try:
            self._check_finite(command, values)
        except ProtocolError as non_finite:
            return non_finite
        name = self._messages[command].name
        return ProtocolError(f"{name}: cannot encode {dict(values)}: {exc}", "out_of_range")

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
        entry = self._by_cmd_id[can_id & CMD_MASK]
        if entry is None:
            raise ProtocolError(
                f"frame 0x{can_id:03X}: unknown command 0x{can_id & CMD_MASK:02X}", "unknown_id"
            )
        command, spec, layout = entry
        if message.is_remote_frame:
            return _new_frame(Frame, (can_id >> CMD_BITS, command, {}, True, message.timestamp))
        data = message.data
        if len(data) != spec.length:
            if not data and command in REQUESTS:
                # The firmware treats an empty data frame as the RTR request.
                return _new_frame(Frame, (can_id >> CMD_BITS, command, {}, True, message.timestamp))
            if SHORT_LENGTHS.get(command) != len(data):
                raise ProtocolError(
                    f"frame 0x{can_id:03X} ({spec.name}): length {len(data)}, "
                    f"expected {spec.length}",
                    "wrong_length",
                )
            data = bytearray(data) + bytes(spec.length - len(data))
        try:
            if layout is not None:
                signals = layout.unpack(data)
            else:
                signals = spec.decode(bytes(data), decode_choices=False, scaling=True)  # type: ignore[assignment]
                for name, value in signals.items():
                    if not math.isfinite(value):
                        raise ValueError(f"{name} = {value}")
        except ValueError as exc:
            raise ProtocolError(
                f"frame 0x{can_id:03X} ({spec.name}): {exc}", "non_finite"
            ) from None
        return _new_frame(Frame, (can_id >> CMD_BITS, command, signals, False, message.timestamp))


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
