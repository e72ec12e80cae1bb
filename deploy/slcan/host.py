"""The host's end of a serial-line CAN adapter: python-can's own ``slcan`` interface.

python-can's slcan reads the line one byte per call (two system calls each, a whole period's
frames a few hundred bytes), and over ``socket://`` it polls for up to its timeout when nothing
waits. So the bus reads the line itself, in the caller's thread: what waits is taken in one
read and split into frames (:mod:`deploy.slcan.codec`); a wait for a frame waits in select on
the line. python-can still opens the adapter and sends. A line that fails is logged once; then
nothing arrives (stale encoder data) and sends fail (the three-attempt rule): the controller
stops the robot and names why.
"""

from __future__ import annotations

import collections
import logging
import select
import time
from typing import Any

import can
import serial

from mecanum_hil.deploy.slcan.codec import CR, LineSplitter, SlcanError, parse_frame

log = logging.getLogger(__name__)

READ_SIZE = 4096
"""Bytes taken from the line at most per read: many periods' frames."""
BELL = b"\x07"
"""An adapter's error answer, a line of its own."""
WRITE_TIMEOUT = 0.1
"""How long a frame may take to leave for the adapter [s]: a blocked line fails the send."""
SLEEP_AFTER_OPEN = 2.0
"""python-can's wait after opening a serial device (adapters that reset on open) [s]."""


def open_slcan(channel: str, bitrate: int | None = None) -> can.BusABC:
    """python-can's slcan bus on ``channel`` (a device, ``DEVICE@BAUD`` or a pyserial URL)."""
    return SerialLineChannelBus(channel, bitrate)


def _python_can_slcan(channel: str, bitrate: int | None) -> can.BusABC:
    network = channel.startswith(("socket://", "rfc2217://"))
    return can.Bus(
        interface="slcan",
        channel=channel,
        bitrate=bitrate,
        sleep_after_open=0.0 if network else SLEEP_AFTER_OPEN,
    )


def _frame(line: bytes) -> can.Message:
    """A frame line as an adapter sends it: with or without its 4-digit timestamp (Z1)."""
    try:
        return parse_frame(line)
    except SlcanError as exc:
        if exc.kind != "wrong_length" or len(line) < 9:
            raise
        return parse_frame(line[:-4])


class SerialLineBus(can.BusABC):  # type: ignore[misc]
    """An slcan bus read by whoever receives; ``error`` holds what ended the line, if anything."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.error: Exception | None = None
        self.damaged_lines = 0
        self._frames: collections.deque[can.Message] = collections.deque()
        self._lines = LineSplitter()
        opened: Any = inner
        self._port: Any = opened.serialPortOrig
        # Reads return what waits at once; waiting is select's, on the line itself.
        self._port.timeout = 0
        fileno = getattr(self._port, "fileno", None)
        try:
            self._fileno: int | None = fileno() if fileno is not None else None
        except (OSError, ValueError, serial.SerialException):
            self._fileno = None  # a port without a descriptor is polled
        super().__init__(channel=getattr(inner, "channel_info", "slcan"))

    def pending(self) -> int:
        """Frames received and not yet taken, after reading what waits on the line."""
        self._take(0.0)
        return len(self._frames)

    def _take(self, wait: float | None) -> None:
        """Read what waits on the line, after waiting up to ``wait`` [s] (None: for ever)
        for something to arrive; queue the frames it completes."""
        if self.error is not None:
            if wait:
                time.sleep(wait)  # a lost line: silence, for as long as asked
            return
        try:
            if wait is None or wait > 0:
                if self._fileno is not None:
                    select.select([self._fileno], [], [], wait)
                else:
                    time.sleep(min(wait or 0.001, 0.001))
            data = self._port.read(READ_SIZE)
        except (serial.SerialException, OSError, ValueError) as exc:
            # The line is gone: stop reading, so the node sees silence and stops the robot.
            self.error = exc
            log.warning("slcan line lost: %s", exc)
            return
        if not data:
            return
        for line in self._lines.feed(data.replace(BELL, CR)):
            if line is None:
                self.damaged_lines += 1  # longer than any frame: the adapter's buffer overflowed
            elif line[:1] in (b"t", b"T", b"r", b"R"):
                try:
                    self._frames.append(_frame(line))
                except SlcanError as exc:
                    self.damaged_lines += 1
                    log.debug("slcan: damaged line: %s", exc)
            # Anything else is the adapter's answer to a command (empty: OK; z: sent).

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # A serial line is given its own time to take a frame, never less.
        self.inner.send(msg, WRITE_TIMEOUT if timeout is None else max(timeout, WRITE_TIMEOUT))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        frames = self._frames
        if frames:
            return frames.popleft()
        self._take(0.0)
        if frames or (timeout is not None and timeout <= 0):
            return frames.popleft() if frames else None
        deadline = None if timeout is None else time.monotonic() + timeout
        while not frames:
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            self._take(remaining)
        return frames.popleft()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        try:
            self.inner.shutdown()
        except can.CanError as exc:  # the line is already gone: close what is left of it
            log.debug("slcan close: %s", exc)
            port: Any = getattr(self.inner, "serialPortOrig", None)
            if port is not None:
                port.close()


class SerialLineChannelBus(SerialLineBus):
    """The slcan host as python-can opens it: ``can.Bus(interface="mecanum-slcan",
    channel=DEVICE, bitrate=...)`` (a device, ``DEVICE@BAUD`` or a pyserial URL; ``bitrate``
    [bit/s] set on the adapter). Other keyword arguments of python-can's configuration are not
    the adapter's: ignored."""

    def __init__(self, channel: str, bitrate: int | None = None, **kwargs: Any) -> None:
        super().__init__(_python_can_slcan(channel, bitrate))
