"""can.log: every frame on the bus in python-can's candump-format log (cantools decode reads it)."""

from __future__ import annotations

import copy
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO, cast

import can
from can.io import CanutilsLogWriter

from mecanum_hil.deploy.record.outputs import WholeLineFile
from mecanum_hil.mecanum.protocol import frame_bits

CAN_LOG = "can.log"


class BusLog:
    """A flushed, thread-safe candump log; timestamps from the run's clock [s]."""

    def __init__(
        self, path: Path, channel: str = "can0", flush_every: int = 400, append: bool = False
    ) -> None:
        self.path = path
        self._file = WholeLineFile(path, append=append)
        # python-can writes through any object with write/flush/close, as to a text file.
        self._writer = CanutilsLogWriter(cast(TextIO, self._file), channel=channel)
        self._lock = threading.Lock()
        self._pending = 0
        self._flush_every = flush_every
        self.frames = 0
        self.bits = 0

    def record(self, message: can.Message, timestamp: float | None = None, rx: bool = True) -> None:
        """Log a frame; ``rx`` marks it received by the host (R) rather than sent (T)."""
        entry = copy.copy(message)
        if timestamp is not None:
            entry.timestamp = timestamp
        entry.channel = None
        entry.is_rx = rx
        with self._lock:
            self._writer.on_message_received(entry)
            self.frames += 1
            self.bits += frame_bits(0 if message.is_remote_frame else len(message.data))
            self._pending += 1
            if self._pending >= self._flush_every:
                self._writer.file.flush()
                self._pending = 0

    @property
    def error(self) -> str | None:
        """``PATH: reason`` once a write failed: the log is whole up to its last frame written."""
        return self._file.error

    @property
    def lost(self) -> int:
        """Frames not written since the failure."""
        return self._file.lost_lines

    def record_many(self, frames: Iterable[tuple[float, int, bool, bool, bool, bytes]]) -> None:
        """Log data and remote frames, (timestamp, ID, extended, remote, rx, data) each: the
        lines :meth:`record` writes, without a Message and a copy of it per frame (the
        recorder logs thousands a second)."""
        writer = self._writer
        with self._lock:
            lines = []
            bits = 0
            for timestamp, can_id, extended, remote, rx, data in frames:
                # As CanutilsLogWriter: no line earlier than the first frame's time.
                if writer.last_timestamp is None:
                    writer.last_timestamp = timestamp or 0.0
                if timestamp < writer.last_timestamp:
                    timestamp = writer.last_timestamp
                name = f"{can_id:08X}" if extended else f"{can_id:03X}"
                body = "R" if remote else data.hex().upper()
                side = "R" if rx else "T"
                lines.append(f"({timestamp:f}) {writer.channel} {name}#{body} {side}\n")
                bits += frame_bits(0 if remote else len(data))
            writer.file.write("".join(lines))
            self.frames += len(lines)
            self.bits += bits
            self._pending += len(lines)
            if self._pending >= self._flush_every:
                writer.file.flush()
                self._pending = 0

    def flush(self) -> None:
        with self._lock:
            if not self._writer.file.closed:
                self._writer.file.flush()
            self._pending = 0

    def close(self) -> None:
        with self._lock:
            self._writer.stop()
