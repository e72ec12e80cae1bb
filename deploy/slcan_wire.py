"""The CAN bus behind a simulated adapter as a resource in time: frames cross it one at a time.

Each frame holds the bus for its worst-case bit time (``mecanum.protocol.frame_bits``, stuffing
included) at the adapter's bitrate, in the order offered (arbitration by arrival, not by ID).
A direction whose queue is full loses the frame, as a controller's full FIFO does, so a bus too
slow for the loop shows as late and lost frames. No I/O, no clock: times are given [s].
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import can

from mecanum.protocol import frame_bits

FIFO_FRAMES = 32
"""Frames a direction may have waiting for the bus (a typical adapter's FIFO)."""


class BusWire:
    """Frames in flight on one bus, each with the time [s] its last bit is sent."""

    def __init__(self, bitrate: Callable[[], int], fifo: int = FIFO_FRAMES) -> None:
        self.bitrate = bitrate
        self.fifo = fifo
        self.free_at = 0.0
        self._flight: deque[tuple[float, can.Message, bool]] = deque()
        self.waiting = {True: 0, False: 0}
        """Frames in flight towards the host (True) and towards the drives (False)."""
        self.lost = {True: 0, False: 0}
        self.frames = 0
        self.busy = 0.0
        """Total bus time taken [s]."""

    def offer(self, message: can.Message, now: float, to_host: bool) -> bool:
        """Queue a frame at ``now`` [s]; False (and the frame lost) when its direction is full."""
        if self.waiting[to_host] >= self.fifo:
            self.lost[to_host] += 1
            return False
        bits = frame_bits(0 if message.is_remote_frame else len(message.data))
        duration = bits / self.bitrate()
        done = max(now, self.free_at) + duration
        self.free_at = done
        self.busy += duration
        self._flight.append((done, message, to_host))
        self.waiting[to_host] += 1
        self.frames += 1
        return True

    def next_due(self) -> float | None:
        """When the next frame has crossed [s], or None if none is in flight."""
        return self._flight[0][0] if self._flight else None

    def due(self, now: float) -> list[tuple[can.Message, bool, float]]:
        """The frames that have crossed by ``now``: (message, to_host, arrival time [s])."""
        arrived = []
        flight = self._flight
        while flight and flight[0][0] <= now:
            done, message, to_host = flight.popleft()
            self.waiting[to_host] -= 1
            arrived.append((message, to_host, done))
        return arrived
