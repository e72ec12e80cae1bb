"""Fault injection as a python-can bus: drops, bursts, delay, duplicates, reordering, corruption,
send errors and bus-off, seeded, in front of any ``can.BusABC`` (virtual, remote, SocketCAN).

Faults apply to the frames this bus sends. Time comes from the clock it is given (the simulated
clock in lockstep), so a run is deterministic for a seed. Delayed and held-back frames are
released on the next send or receive once their time has come.
"""

from __future__ import annotations

import copy
import heapq
import itertools
from collections import Counter
from collections.abc import Callable

import can
import numpy as np

from mecanum_hil.deploy.bus.buses import ForwardingBus
from mecanum_hil.mecanum import config


class FaultyBus(ForwardingBus):
    """Wraps ``inner``; ``stream`` separates the random streams of two wrappers with one seed."""

    def __init__(
        self, inner: can.BusABC, faults: config.Faults, clock: Callable[[], float], stream: int = 0
    ) -> None:
        self._bind(inner)
        self.faults = faults
        self.clock = clock
        self.rng = np.random.default_rng([faults.seed, stream])
        self.counts: Counter[str] = Counter()
        self._pending: list[tuple[float, int, can.Message]] = []
        self._order = itertools.count()
        self._held: can.Message | None = None
        super().__init__(channel=self.channel_info)

    def _in_burst(self, t: float) -> bool:
        burst = self.faults.burst
        return burst is not None and burst.length > 0 and (t % burst.every) < burst.length

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        faults, t = self.faults, self.clock()
        if faults.bus_off_at is not None and t >= faults.bus_off_at:
            self.counts["bus_off"] += 1
            raise can.CanOperationError("bus-off (fault injection)")
        if faults.until is not None and t >= faults.until:
            self._release(t)
            self.inner.send(msg)
            return
        if faults.send_error_rate and self.rng.random() < faults.send_error_rate:
            self.counts["send_error"] += 1
            raise can.CanOperationError("transmit failed (fault injection)")
        self._release(t)
        if self._in_burst(t):
            self.counts["burst"] += 1
            return
        if faults.drop_rate and self.rng.random() < faults.drop_rate:
            self.counts["dropped"] += 1
            return
        frame = msg
        if faults.corrupt_rate and len(msg.data) and self.rng.random() < faults.corrupt_rate:
            frame = copy.deepcopy(msg)
            index = int(self.rng.integers(len(frame.data)))
            frame.data[index] ^= int(self.rng.integers(1, 256))
            self.counts["corrupted"] += 1
        copies = 2 if faults.duplicate_rate and self.rng.random() < faults.duplicate_rate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        for _ in range(copies):
            self._schedule(frame, t + faults.delay)
        self._release(t)

    def _schedule(self, frame: can.Message, due: float) -> None:
        if (
            self.faults.reorder_rate
            and self._held is None
            and self.rng.random() < self.faults.reorder_rate
        ):
            self._held = frame  # goes out right after the next frame
            self.counts["reordered"] += 1
            return
        heapq.heappush(self._pending, (due, next(self._order), frame))
        if self._held is not None:
            heapq.heappush(self._pending, (due, next(self._order), self._held))
            self._held = None

    def _release(self, t: float) -> None:
        while self._pending and self._pending[0][0] <= t + 1e-12:
            _, _, frame = heapq.heappop(self._pending)
            self.inner.send(frame)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._release(self.clock())
        return self.inner.recv(timeout), True  # ``inner`` applied the filters

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def wrap(
    bus: can.BusABC, faults: config.Faults | None, clock: Callable[[], float], role: str
) -> can.BusABC:
    """Put the scenario's bus faults in front of ``bus`` for frames sent by ``role``."""
    if faults is None:
        return bus
    hits = {"controller": ("both", "to_drives"), "firmware": ("both", "to_host")}[role]
    if faults.direction not in hits and faults.bus_off_at is None and not faults.send_error_rate:
        return bus
    active = (
        faults
        if faults.direction in hits
        else faults.model_copy(
            update={
                "drop_rate": 0.0,
                "burst": None,
                "delay": 0.0,
                "duplicate_rate": 0.0,
                "reorder_rate": 0.0,
                "corrupt_rate": 0.0,
            }
        )
    )
    return FaultyBus(bus, active, clock, stream=0 if role == "controller" else 1)


WHEEL_STOPPED = 0.1
"""A wheel slower than this is at rest [rad/s]."""
SETTLE_AFTER_STOP = 0.5
"""How long a run goes on after the wheels came to rest with a silent controller [s]."""


def _stopped_at(stop: float | None, t: float, recorded: float | None) -> float | None:
    """When a node stopped: the first time seen at or after ``stop``, kept once recorded."""
    if recorded is not None or stop is None or t < stop:
        return recorded
    return t


DriveSnapshot = tuple[list[float | None], tuple[float, ...]]
"""(disarm time of each axis [s] or None, wheel speeds [rad/s])."""


class NodeFaults:
    """The node-level faults of a run (a silent drive, a silent controller) and what followed."""

    def __init__(self, faults: config.Faults | None) -> None:
        self.faults = faults
        self.firmware_stopped_at: float | None = None
        self.controller_stopped_at: float | None = None
        self.disarmed_at: float | None = None
        self.wheels_stopped_at: float | None = None
        self._clock = 0.0

    def firmware_alive(self, t: float) -> bool:
        """False from ``firmware_stop_at`` on (the first call after it records the time)."""
        stop = self.faults.firmware_stop_at if self.faults else None
        self.firmware_stopped_at = _stopped_at(stop, t, self.firmware_stopped_at)
        return self.firmware_stopped_at is None

    def controller_alive(self, t: float) -> bool:
        """False from ``controller_stop_at`` on (the first call after it records the time)."""
        stop = self.faults.controller_stop_at if self.faults else None
        self.controller_stopped_at = _stopped_at(stop, t, self.controller_stopped_at)
        return self.controller_stopped_at is None

    def observe(self, t: float, drives: Callable[[], DriveSnapshot]) -> None:
        """After a silent controller: when the last drive disarmed, when the wheels came to rest.

        ``drives()`` gives the axes' disarm times and the wheel speeds; it is called only once
        the controller has gone silent.
        """
        self._clock = t
        if self.controller_stopped_at is None:
            return
        disarm_times, wheel_speeds = drives()
        if self.disarmed_at is None and all(d is not None for d in disarm_times):
            self.disarmed_at = max(d for d in disarm_times if d is not None)
        resting = max(abs(w) for w in wheel_speeds) < WHEEL_STOPPED
        if self.wheels_stopped_at is None and self.disarmed_at is not None and resting:
            self.wheels_stopped_at = t

    @property
    def done(self) -> bool:
        return (
            self.wheels_stopped_at is not None
            and self._clock >= self.wheels_stopped_at + SETTLE_AFTER_STOP
        )

    def figures(
        self, last_command_at: float | None, stop_time: float | None
    ) -> dict[str, float | None]:
        figures: dict[str, float | None] = {
            "firmware_stopped_at": self.firmware_stopped_at,
            "controller_stopped_at": self.controller_stopped_at,
            "last_command_at": last_command_at if self.controller_stopped_at is not None else None,
            "drives_disarmed_at": self.disarmed_at,
            "wheels_stopped_at": self.wheels_stopped_at,
        }
        if self.firmware_stopped_at is not None and stop_time is not None:
            figures["stop_after_firmware_ms"] = 1000.0 * (stop_time - self.firmware_stopped_at)
        if self.disarmed_at is not None and last_command_at is not None:
            figures["disarm_after_last_command_ms"] = 1000.0 * (self.disarmed_at - last_command_at)
        if self.wheels_stopped_at is not None and last_command_at is not None:
            figures["rest_after_last_command_ms"] = 1000.0 * (
                self.wheels_stopped_at - last_command_at
            )
        return figures
