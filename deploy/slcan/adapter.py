"""The firmware of a simulated SLCAN adapter: what it answers to each line, given the time.

Lawicel CAN232/CANUSB semantics: bitrate (``S0``..``S8``, ``sXXYY``) and timestamps (``Z0``,
``Z1``) only while the channel is closed; frames (``t``, ``T``, ``r``, ``R``) and status
(``F``) only while it is open; ``L`` opens it listen-only (transmits refused). Anything refused
gets BEL. No I/O: frames go out through ``transmit`` and come in through :meth:`to_host`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from enum import IntFlag

import can

from mecanum_hil.deploy.slcan.codec import (
    BEL,
    CR,
    SlcanCommand,
    SlcanError,
    format_frame,
    parse_command,
    transmit_ack,
)

VERSION = b"V1013"
"""Hardware 1.0, software 1.3 (python-can reads ``Vhhss``)."""
SERIAL_NUMBER = b"NMH01"
MAX_BITRATE = 1_000_000
SJA1000_CLOCK = 8_000_000
"""Clock [Hz] the BTR0/BTR1 registers of ``sXXYY`` are given for (python-can's slcan)."""

Transmit = Callable[[can.Message, float], bool]
"""Puts a frame on the bus at a time [s]; False when the transmit FIFO is full."""


class Status(IntFlag):
    """The ``F`` reply's bits (SJA1000 status as Lawicel reports it)."""

    RX_FIFO_FULL = 0x01
    TX_FIFO_FULL = 0x02
    ERROR_WARNING = 0x04
    DATA_OVERRUN = 0x08
    ERROR_PASSIVE = 0x20
    ARBITRATION_LOST = 0x40
    BUS_ERROR = 0x80


class SlcanAdapter:
    """The adapter's command interpreter and its channel state."""

    def __init__(self, bitrate: int, transmit: Transmit) -> None:
        self.power_on_bitrate = bitrate
        self.transmit = transmit
        self.errors: Counter[str] = Counter()
        """Refused lines by kind (the codec's kinds, plus ``closed``, ``open``, ``listen_only``)."""
        self.lines = 0
        self.reset()

    def reset(self) -> None:
        """Power-on state: closed, the stored bitrate, no timestamps, no flags."""
        self.bitrate = self.power_on_bitrate
        self.is_open = False
        self.listen_only = False
        self.timestamps = False
        self.status = Status(0)

    def flag(self, status: Status) -> None:
        """Latch a status bit (cleared when the host reads ``F``)."""
        self.status |= status

    def handle(self, line: bytes | None, now: float) -> bytes:
        """The reply to one line (``None``: a line that overflowed the buffer)."""
        self.lines += 1
        if line is None:
            return self._refuse("overlong")
        try:
            command = parse_command(line)
        except SlcanError as exc:
            return self._refuse(exc.kind)
        return self._execute(command, now)

    def to_host(self, message: can.Message, now: float) -> bytes | None:
        """The line of a frame received from the bus at ``now`` [s], or None while closed."""
        if not self.is_open:
            return None
        stamp = int(now * 1000.0) if self.timestamps else None
        return format_frame(message, stamp)

    def _refuse(self, kind: str) -> bytes:
        self.errors[kind] += 1
        return BEL

    def _execute(self, command: SlcanCommand, now: float) -> bytes:
        code = command.code
        if code == "":
            return CR  # an empty line: hosts send a few to flush the adapter's buffer
        if code in "tTrR":
            assert command.message is not None
            if not self.is_open:
                return self._refuse("closed")
            if self.listen_only:
                return self._refuse("listen_only")
            if not self.transmit(command.message, now):
                self.flag(Status.TX_FIFO_FULL)
                return self._refuse("tx_fifo_full")
            return transmit_ack(command.message)
        if code in "OL":
            if self.is_open:
                return self._refuse("open")
            self.is_open, self.listen_only = True, code == "L"
            return CR
        if code == "C":
            if not self.is_open:
                return self._refuse("closed")
            self.is_open = False
            return CR
        if code == "V":
            return VERSION + CR
        if code == "N":
            return SERIAL_NUMBER + CR
        if code == "F":
            if not self.is_open:
                return self._refuse("closed")
            reply = b"F%02X\r" % int(self.status)
            self.status = Status(0)
            return reply
        # S, s, Z: settings, accepted only while closed.
        if self.is_open:
            return self._refuse("open")
        assert command.argument is not None
        if code == "S":
            self.bitrate = command.argument
        elif code == "s":
            bitrate = _btr_bitrate(command.argument)
            if bitrate is None:
                return self._refuse("bad_argument")
            self.bitrate = bitrate
        else:
            self.timestamps = bool(command.argument)
        return CR


def _btr_bitrate(registers: int) -> int | None:
    """The bitrate [bit/s] of SJA1000 BTR0/BTR1 at 8 MHz, or None if out of range."""
    try:
        timing = can.BitTiming.from_registers(
            f_clock=SJA1000_CLOCK, btr0=registers >> 8, btr1=registers & 0xFF
        )
    except ValueError:
        return None
    bitrate = int(timing.bitrate)
    return bitrate if 0 < bitrate <= MAX_BITRATE else None
