"""How a tool's experiment node (``identify``, ``identify --energy``) is run: in lockstep
against the simulated drives on a virtual bus, or paced in real time on the bus it was given.

The node is anything with ``step(t) -> bool`` (go on); the drives step first, so that each
period the node reads what they answered to the period before.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import can


class Stepping(Protocol):
    def step(self, t: float) -> bool: ...


class SimulatedClock:
    """The lockstep run's time [s], read by what wraps the bus (the faults' timing)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def in_lockstep(
    node: Stepping,
    drives: Any,
    drives_bus: can.BusABC,
    period: float,
    clock: SimulatedClock | None = None,
) -> None:
    """``node`` and the simulated ``drives`` (a FirmwareNode on ``drives_bus``, shut down at
    the end) stepped every ``period`` [s] of simulated time until the node is done."""
    k = 0
    try:
        while True:
            t = k * period
            if clock is not None:
                clock.t = t
            drives.step(t)
            if not node.step(t):
                break
            k += 1
    finally:
        drives_bus.shutdown()


def in_real_time(node: Stepping, period: float) -> None:
    """``node`` stepped every ``period`` [s] of wall time until it is done; SIGTERM ends it as
    Ctrl-C does (the node's own stop, on the bus, is then the caller's)."""
    from mecanum_hil.deploy.pacing import paced_loop, termination_as_interrupt

    with termination_as_interrupt():
        paced_loop(period, time.monotonic(), node.step)
