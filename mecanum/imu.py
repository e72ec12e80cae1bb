"""The body IMU's message (config/imu.dbc), encoded and decoded strictly through the DBC.

One 29-bit message carries the yaw rate [rad/s], the specific force along the sensor's x and y
axes [m/s^2], a wrapping counter and a status. Its ID has the extended bit: no CAN Simple node
ID, an 11-bit ID, can produce it, whatever ``robot.node_ids`` says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple, cast

import can
import cantools

from mecanum_hil.mecanum import catalog
from mecanum_hil.mecanum.errors import ProtocolError

MESSAGE = "Imu_Motion"


class ImuSample(NamedTuple):
    """One IMU message: the sensor's axes, SI."""

    yaw_rate: float
    """[rad/s]"""
    accel_x: float
    """[m/s^2]"""
    accel_y: float
    """[m/s^2]"""
    counter: int
    status: int
    timestamp: float


class ImuCodec:
    """The IMU's message between its signals and CAN frames."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = catalog.imu_dbc_path() if dbc_path is None else dbc_path
        database = cantools.database.load_file(str(path), strict=True)
        if not isinstance(database, cantools.database.can.Database):
            raise ProtocolError(f"{path}: not a CAN database", "dbc")
        self.message = database.get_message_by_name(MESSAGE)
        if not self.message.is_extended_frame:
            raise ProtocolError(f"{path}: {MESSAGE} must have a 29-bit ID", "dbc")
        self.can_id: int = self.message.frame_id

    def encode(self, sample: ImuSample) -> can.Message:
        """The frame of ``sample``; values beyond the DBC's ranges are saturated there, as a
        sensor's full scale saturates."""
        values = {
            "Yaw_Rate": sample.yaw_rate,
            "Accel_X": sample.accel_x,
            "Accel_Y": sample.accel_y,
            "Counter": sample.counter % 256,
            "Status": sample.status,
        }
        for signal in self.message.signals:
            if signal.minimum is not None and signal.maximum is not None:
                values[signal.name] = min(signal.maximum, max(signal.minimum, values[signal.name]))
        data = self.message.encode(values, strict=True)
        return can.Message(
            arbitration_id=self.can_id,
            is_extended_id=True,
            data=data,
            timestamp=sample.timestamp,
        )

    def decode(self, message: can.Message) -> ImuSample:
        """The sample of a frame with the IMU's ID; ProtocolError (with ``kind``) otherwise."""
        if not message.is_extended_id or message.arbitration_id != self.can_id:
            raise ProtocolError(f"frame 0x{message.arbitration_id:X}: not the IMU's", "unknown_id")
        if message.is_remote_frame or len(message.data) != self.message.length:
            raise ProtocolError(
                f"frame 0x{self.can_id:08X} ({MESSAGE}): length {len(message.data)}, "
                f"expected {self.message.length}",
                "wrong_length",
            )
        decoded = self.message.decode(bytes(message.data), decode_choices=False, scaling=True)
        signals = cast("Mapping[str, float]", decoded)
        values = [float(signals[name]) for name in ("Yaw_Rate", "Accel_X", "Accel_Y")]
        if not all(math.isfinite(v) for v in values):
            raise ProtocolError(f"frame 0x{self.can_id:08X} ({MESSAGE}): not finite", "non_finite")
        return ImuSample(
            values[0], values[1], values[2], int(signals["Counter"]), int(signals["Status"]),
            message.timestamp,
        )  # fmt: skip
