"""Reading a bus the same way at both ends: every waiting frame decoded strictly, none fatal."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from typing import Protocol

import can

from mecanum_hil.mecanum.errors import BusError, ProtocolError
from mecanum_hil.mecanum.protocol import Codec, Frame


class ReceiveTally(Protocol):
    """Where a node counts what it received."""

    frames_rx: int
    bad_frames: Counter[str]


def pending_frames(
    bus: can.BusABC,
    codec: Codec,
    tally: ReceiveTally,
    other: Callable[[can.Message], bool] | None = None,
) -> Iterator[Frame]:
    """The frames waiting on ``bus``, decoded; a malformed one is counted by kind and skipped.

    A receive without waiting that returns None ends them: ``bus`` must then have nothing its
    filters pass waiting (python-can's virtual bus returns None at a frame they reject:
    deploy.bus.buses.FilteredVirtualBus looks past it). ``other`` is offered each 29-bit frame
    first: True when it took it."""
    recv, decode, bad_frames = bus.recv, codec.decode, tally.bad_frames
    while True:
        try:
            message = recv(timeout=0.0)
        except can.CanError as exc:  # the interface went down or vanished (SocketCAN: ENETDOWN)
            raise BusError(f"{getattr(bus, 'channel_info', 'the bus')}: {exc}") from exc
        if message is None:
            return
        tally.frames_rx += 1
        if other is not None and message.is_extended_id and other(message):
            continue  # another device's message the node reads (the body IMU's)
        try:
            frame = decode(message)
        except ProtocolError as exc:
            bad_frames[exc.kind] += 1
            continue
        yield frame
