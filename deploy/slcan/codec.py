"""The SLCAN (Lawicel) serial line protocol: lines <-> commands and can.Message, no I/O.

A line is ASCII ending in ``\\r``; the adapter acknowledges with ``\\r`` (``z\\r`` / ``Z\\r``
after a standard / extended transmit) and refuses with BEL (``\\x07``). Frames:
``tIIILDD..`` (11-bit ID), ``TIIIIIIIILDD..`` (29-bit ID), ``rIIIL`` / ``RIIIIIIIIL`` (remote),
optionally followed by a 4-digit hex timestamp [ms] when timestamps are on (``Z1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from mecanum_hil.mecanum.config import SLCAN_BITRATES
from mecanum_hil.mecanum.errors import ProtocolError

CR = b"\r"
BEL = b"\x07"
MAX_LINE = 32
"""Longest line the adapter buffers (the longest valid one, ``T`` + 8 + 1 + 16, is 26)."""
BITRATES: dict[int, int] = dict(enumerate(SLCAN_BITRATES))
"""``Sn`` -> bitrate [bit/s], as python-can's slcan interface maps them."""
TIMESTAMP_WRAP = 60_000
"""Timestamps count milliseconds modulo one minute (0x0000..0xEA5F)."""
_HEX = frozenset(b"0123456789ABCDEFabcdef")
_STD_MAX, _EXT_MAX = 0x7FF, 0x1FFFFFFF


class SlcanError(ProtocolError):
    """A serial line the adapter cannot accept; ``kind`` names the defect."""


@dataclass(frozen=True)
class SlcanCommand:
    """One parsed line: ``code`` is its first character; frames carry ``message``."""

    code: str
    message: can.Message | None = None
    argument: int | None = None
    """Sn: the bitrate [bit/s]; s: BTR0 << 8 | BTR1; Zn: 0 or 1."""


def _hex(field: bytes, what: str) -> int:
    if not field or not _HEX.issuperset(field):
        raise SlcanError(f"{what} {field.decode('ascii', 'replace')!r} is not hex", "not_hex")
    return int(field, 16)


def parse_frame(line: bytes) -> can.Message:
    """A ``t``/``T``/``r``/``R`` line (without ``\\r``) -> can.Message, strictly."""
    kind = line[:1]
    extended = kind in (b"T", b"R")
    remote = kind in (b"r", b"R")
    if kind not in (b"t", b"T", b"r", b"R"):
        raise SlcanError(f"not a frame line: {line[:8]!r}", "unknown_command")
    id_end = 9 if extended else 4
    if len(line) < id_end + 1:
        raise SlcanError(f"truncated frame line {line!r}", "truncated")
    arbitration_id = _hex(line[1:id_end], "ID")
    if arbitration_id > (_EXT_MAX if extended else _STD_MAX):
        raise SlcanError(f"ID 0x{arbitration_id:X} out of range", "bad_id")
    dlc = _hex(line[id_end : id_end + 1], "DLC")
    if dlc > 8:
        raise SlcanError(f"DLC {dlc} above 8 (frame ID 0x{arbitration_id:X})", "bad_dlc")
    data_hex = b"" if remote else line[id_end + 1 :]
    if remote and len(line) != id_end + 1:
        raise SlcanError(f"remote frame line {line!r} carries data", "wrong_length")
    if not remote and len(data_hex) != 2 * dlc:
        raise SlcanError(
            f"frame ID 0x{arbitration_id:X}: DLC {dlc} but {len(data_hex)} data digits",
            "wrong_length",
        )
    if data_hex and not _HEX.issuperset(data_hex):
        raise SlcanError(f"frame ID 0x{arbitration_id:X}: data is not hex", "not_hex")
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        dlc=dlc,
        data=bytes.fromhex(data_hex.decode("ascii")) if data_hex else None,
    )


def format_frame(message: can.Message, timestamp_ms: int | None = None) -> bytes:
    """can.Message -> a frame line with its ``\\r``; ``timestamp_ms`` appended when given."""
    extended = message.is_extended_id
    if message.is_remote_frame:
        head = b"R" if extended else b"r"
        payload = b""
    else:
        head = b"T" if extended else b"t"
        payload = bytes(message.data).hex().upper().encode("ascii")
    ident = f"{message.arbitration_id:08X}" if extended else f"{message.arbitration_id:03X}"
    line = head + ident.encode("ascii") + b"%d" % message.dlc + payload
    if timestamp_ms is not None:
        line += b"%04X" % (timestamp_ms % TIMESTAMP_WRAP)
    return line + CR


def transmit_ack(message: can.Message) -> bytes:
    """The adapter's answer to an accepted transmit: ``Z\\r`` (29-bit) or ``z\\r`` (11-bit)."""
    return b"Z\r" if message.is_extended_id else b"z\r"


def parse_command(line: bytes) -> SlcanCommand:
    """A line (without ``\\r``) -> SlcanCommand; SlcanError names what is wrong with it."""
    if not line:
        return SlcanCommand("")
    if any(b < 0x20 or b > 0x7E for b in line):
        raise SlcanError("non-printable bytes in line", "garbage")
    code = chr(line[0])
    rest = line[1:]
    if code in "tTrR":
        return SlcanCommand(code, message=parse_frame(line))
    if code == "S":
        if len(rest) != 1 or rest[0] - 0x30 not in BITRATES:
            raise SlcanError(f"bitrate code {line.decode()!r} not S0..S8", "bad_argument")
        return SlcanCommand(code, argument=BITRATES[rest[0] - 0x30])
    if code == "s":
        if len(rest) != 4:
            raise SlcanError(f"bit timing {line.decode()!r} is not sXXYY", "bad_argument")
        return SlcanCommand(code, argument=_hex(rest, "BTR0/BTR1"))
    if code == "Z":
        if rest not in (b"0", b"1"):
            raise SlcanError(f"timestamp switch {line.decode()!r} is not Z0 or Z1", "bad_argument")
        return SlcanCommand(code, argument=int(rest))
    if code in "OLCVNF":
        if rest:
            raise SlcanError(f"command {code} takes no argument: {line.decode()!r}", "bad_argument")
        return SlcanCommand(code)
    raise SlcanError(f"unknown command {line[:8].decode()!r}", "unknown_command")


class LineSplitter:
    """Bytes from the serial line -> complete lines; an over-long line becomes None.

    A line longer than MAX_LINE is discarded up to its ``\\r`` and reported once, as an adapter
    whose buffer overflowed answers once. Linefeeds (terminal users) are ignored.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[bytes | None]:
        *complete, tail = data.replace(b"\n", b"").split(CR)
        lines = [self._complete(chunk) for chunk in complete]
        self._extend(tail)
        return lines

    def _complete(self, chunk: bytes) -> bytes | None:
        self._extend(chunk)
        line, overflow = bytes(self._buffer), self._overflow
        self._buffer.clear()
        self._overflow = False
        return None if overflow else line

    def _extend(self, chunk: bytes) -> None:
        if self._overflow:
            return
        self._buffer += chunk
        if len(self._buffer) > MAX_LINE:
            self._buffer.clear()
            self._overflow = True
