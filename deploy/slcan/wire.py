"""The CAN bus behind a simulated adapter as a resource in time: frames cross it one at a time.

Each frame holds the bus for its worst-case bit time (``mecanum.protocol.frame_bits``, stuffing
included) at the adapter's bitrate, in the order offered (arbitration by arrival, not by ID).
The adapter's transmit FIFO is bounded: a host sending faster than the bus carries gets its
frames refused, so a bus too slow for the loop shows. The drives wait for the bus as CAN nodes
do (late, not lost), up to a bound that keeps a stalled reader from growing without limit.
No I/O, no clock: times are given [s].
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import can

from mecanum_hil.mecanum.protocol import frame_bits

FIFO_FRAMES = 32
"""Frames the adapter's transmit FIFO holds (a typical adapter's)."""
DRIVE_QUEUE = 1024
"""Frames the drives may have waiting for the bus before the oldest ones are lost."""


class BusWire:
    """Frames in flight on one bus, each with the time [s] its last bit is sent."""

    def __init__(
        self, bitrate: Callable[[], int], fifo: int = FIFO_FRAMES, drive_queue: int = DRIVE_QUEUE
    ) -> None:
        self.bitrate = bitrate
        self.limit = {False: fifo, True: drive_queue}
        """Frames that may wait, towards the drives (False) and towards the host (True)."""
        self.free_at = 0.0
        self._flight: deque[tuple[float, can.Message, bool]] = deque()
        self._queued: dict[bool, deque[float]] = {True: deque(), False: deque()}
        """When each frame of a direction is through [s]: the queue's depth at a given time, kept
        apart from delivery so that a late reader does not fill the FIFO."""
        self.lost = {True: 0, False: 0}
        self.frames = 0
        self.busy = 0.0
        """Total bus time taken [s]."""

    def offer(self, message: can.Message, now: float, to_host: bool) -> bool:
        """Queue a frame at ``now`` [s]; False (and the frame lost) when its direction is full."""
        queued = self._queued[to_host]
        while queued and queued[0] <= now:
            queued.popleft()
        if len(queued) >= self.limit[to_host]:
            self.lost[to_host] += 1
            return False
        bits = frame_bits(0 if message.is_remote_frame else len(message.data))
        duration = bits / self.bitrate()
        done = max(now, self.free_at) + duration
        self.free_at = done
        self.busy += duration
        self._flight.append((done, message, to_host))
        queued.append(done)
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
            arrived.append((message, to_host, done))
        return arrived
