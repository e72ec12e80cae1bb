"""A ring of fixed-size records in shared memory: one producer, one consumer, no lock.

The control loop puts records (trace rows, bus frames) without a system call, a lock or a
thread; the recorder process takes them in batches. A full ring refuses a record and counts it
(real time never waits), or the producer waits for room (lockstep, where time is simulated).
"""

from __future__ import annotations

import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

_HEADER_BYTES = 64
_WRITTEN, _READ, _LOST = range(3)  # the header: the counters, in uint64 slots
FRAME_DTYPE = np.dtype([("t", "f8"), ("id", "u4"), ("flags", "u2"), ("dlc", "u2"), ("data", "V8")])
"""A classical CAN frame: time [s], arbitration ID, FLAG_* bits, DLC, up to 8 data bytes."""
FLAG_RX, FLAG_REMOTE, FLAG_EXTENDED, FLAG_ERROR = 1, 2, 4, 8


class SharedRing:
    """``capacity`` records of ``dtype`` in a shared memory block (created, or opened by name)."""

    def __init__(self, dtype: Any, capacity: int, name: str | None = None) -> None:
        self.dtype = np.dtype(dtype)
        self.capacity = capacity
        size = _HEADER_BYTES + capacity * self.dtype.itemsize
        self.owner = name is None
        self.shm = shared_memory.SharedMemory(name=name, create=self.owner, size=size)
        self._header = np.ndarray(4, dtype=np.uint64, buffer=self.shm.buf)
        self.records = np.ndarray(
            capacity, dtype=self.dtype, buffer=self.shm.buf, offset=_HEADER_BYTES
        )
        if self.owner:
            self._header[:] = 0
        self._written = int(self._header[_WRITTEN])
        self._read = int(self._header[_READ])

    @property
    def name(self) -> str:
        return self.shm.name

    def put(self, record: Any) -> bool:
        """Append a record; False (and counted in ``lost``) if the ring is full."""
        written = self._written
        if written - int(self._header[_READ]) >= self.capacity:
            self._header[_LOST] += 1
            return False
        self.records[written % self.capacity] = record
        self._written = written + 1
        self._header[_WRITTEN] = written + 1  # published after the record is in place
        return True

    def put_waiting(self, record: Any, poll: float = 0.0005) -> None:
        """Append a record, waiting for room (for lockstep runs: nothing may be lost)."""
        while not self.put(record):
            self._header[_LOST] -= 1  # not lost: it goes in once there is room
            time.sleep(poll)

    def take(self) -> np.ndarray:
        """Every record put since the last take, oldest first (a copy)."""
        # From the shared read index: a consumer that died is taken over where it stopped.
        written, read = int(self._header[_WRITTEN]), int(self._header[_READ])
        if written == read:
            return self.records[:0].copy()
        indices = np.arange(read, written) % self.capacity
        batch = self.records[indices]
        self._read = written
        self._header[_READ] = written
        return batch

    @property
    def offered(self) -> int:
        """Records put so far, or refused because the ring was full (the producer's count)."""
        return self._written + int(self._header[_LOST])

    @property
    def lost(self) -> int:
        return int(self._header[_LOST])

    def release(self) -> None:
        """Detach (and, for the creator, free) the shared block."""
        del self._header, self.records
        self.shm.close()
        if self.owner:
            self.shm.unlink()
