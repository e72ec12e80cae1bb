"""How real-time loops keep time: absolute deadlines, SCHED_FIFO, locked memory, a quiet garbage
collector, and SIGTERM delivered like Ctrl-C so that one clean-up serves both."""

from __future__ import annotations

import ctypes
import gc
import logging
import math
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

log = logging.getLogger(__name__)

COLLECT_EVERY = 0.1
"""How often a real-time loop collects its young garbage [s]: often enough that one pass stays
far below a 1 kHz period (at 1 s a pass took 0.4 ms)."""


SchedulerState = tuple[int, int]


def use_realtime_priority(priority: int | None) -> SchedulerState | None:
    """Put the calling thread (and the threads it starts later) under SCHED_FIFO.

    Threads inherit the policy of their creator, so calling this before a run starts its threads
    keeps a busy lower-priority process from descheduling whichever thread holds the GIL.
    Returns the previous (policy, priority) for :func:`restore_priority`, or None if not applied.
    """
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return None
    previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        log.warning("controller.realtime_priority %d not applied: %s", priority, exc)
        return None
    return previous


SHORT_SLICE = 0.0001
"""The scheduler slice a real-time loop asks for without SCHED_FIFO [s]: the shortest Linux
grants (0.1 ms)."""


def request_short_slice(seconds: float = SHORT_SLICE) -> float | None:
    """Ask the fair scheduler (EEVDF, Linux 6.12 and later) for a short slice for the calling
    thread and the threads it starts: a task with a short slice preempts a busy one when it
    wakes, instead of waiting for the end of that one's slice. Needs no privilege. Returns the
    slice granted [s], or None where the kernel has no such request (older kernels ignore it
    and report no slice).
    """
    if not _set_slice(round(seconds * 1e9)):
        return None
    return granted_slice()


def default_slice() -> None:
    """Give the calling thread the scheduler's default slice again (after a real-time loop)."""
    _set_slice(0)


def granted_slice() -> float | None:
    """The calling thread's scheduler slice [s], None where the kernel does not say."""
    calls = _sched_attr_calls()
    if calls is None:
        return None
    granted = _SchedAttr()
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(calls[1], 0, ctypes.byref(granted), ctypes.sizeof(_SchedAttr), 0) != 0:
        return None
    return granted.sched_runtime / 1e9 if granted.sched_runtime else None


def _set_slice(nanoseconds: int) -> bool:
    """sched_setattr(SCHED_OTHER, the thread's nice as it is, slice; 0: the default)."""
    calls = _sched_attr_calls()
    if calls is None:
        return False
    attr = _SchedAttr(
        size=ctypes.sizeof(_SchedAttr),
        sched_nice=os.getpriority(os.PRIO_PROCESS, 0),
        sched_runtime=nanoseconds,
    )
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(calls[0], 0, ctypes.byref(attr), 0) != 0:
        log.info("scheduler slice not set: %s", os.strerror(ctypes.get_errno()))
        return False
    return True


def _sched_attr_calls() -> tuple[int, int] | None:
    """(sched_setattr, sched_getattr) system call numbers here, None off Linux or elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    return _SCHED_ATTR_CALLS.get(platform.machine())


_SCHED_ATTR_CALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}
"""System call numbers of (sched_setattr, sched_getattr)."""


class _SchedAttr(ctypes.Structure):
    """struct sched_attr of sched_setattr(2), SCHED_ATTR_SIZE_VER1."""

    _fields_ = [
        ("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32),
        ("sched_flags", ctypes.c_uint64), ("sched_nice", ctypes.c_int32),
        ("sched_priority", ctypes.c_uint32), ("sched_runtime", ctypes.c_uint64),
        ("sched_deadline", ctypes.c_uint64), ("sched_period", ctypes.c_uint64),
        ("sched_util_min", ctypes.c_uint32), ("sched_util_max", ctypes.c_uint32),
    ]  # fmt: skip


def lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page of the process is swapped out or faulted in
    from disk in the middle of a period. Needs root or a large RLIMIT_MEMLOCK; returns whether
    it was applied."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if name is None or not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(name, use_errno=True)
    mcl_current, mcl_future = 1, 2
    if libc.mlockall(mcl_current | mcl_future) != 0:
        log.info("memory not locked: %s", os.strerror(ctypes.get_errno()))
        return False
    return True


def restore_priority(previous: SchedulerState | None) -> None:
    if previous is not None:
        os.sched_setscheduler(0, previous[0], os.sched_param(previous[1]))


class Terminated(KeyboardInterrupt):
    """SIGTERM, delivered like Ctrl-C so that the same clean-up runs."""


def signal_name(interrupt: KeyboardInterrupt) -> str:
    """The signal that ended a run, by its name: SIGTERM for :class:`Terminated`, else SIGINT."""
    return "SIGTERM" if isinstance(interrupt, Terminated) else "SIGINT"


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated("SIGTERM")


def terminate_as_interrupt() -> None:
    """From now on, SIGTERM raises :class:`Terminated` in the main thread (a process's start)."""
    signal.signal(signal.SIGTERM, _raise_terminated)


@contextmanager
def termination_as_interrupt() -> Iterator[None]:
    """While active, SIGTERM raises :class:`Terminated` in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass
class LoopTiming:
    """Real-time pacing figures of the controller loop [s]."""

    jitter: list[float] = field(default_factory=list)
    deadline_misses: int = 0

    def figures(self) -> dict[str, Any]:
        if not self.jitter:
            return {"deadline_misses": self.deadline_misses}
        import numpy as np  # here: deploy.cli loads this module for every command

        values = np.abs(np.array(self.jitter)) * 1000.0
        return {
            "deadline_misses": self.deadline_misses,
            "jitter_ms": {
                "p50": float(np.percentile(values, 50)),
                "p99": float(np.percentile(values, 99)),
                "max": float(values.max()),
            },
        }


def paced_loop(
    period: float,
    start: float,
    step: Callable[[float], bool],
    timing: LoopTiming | None = None,
    collect_every: float | None = None,
    phase: float = 0.0,
    idle: Callable[[float], None] | None = None,
) -> int:
    """Call ``step(t)`` every ``period`` [s] from monotonic ``start`` until it returns False.

    Deadlines are absolute (no drift), at ``start + phase + k * period``; t is counted from
    ``start``. A step that ends after the next deadline is a miss. With ``collect_every`` [s],
    young garbage is collected that often, in a period's slack. ``idle(deadline)`` fills the
    wait before each deadline (it must return by then; default: sleep). A loop that starts
    after ``start`` begins at the next deadline (a node that was not yet running has nothing
    to catch up). Returns the number of steps.
    """
    gc_every = max(1, round(collect_every / period)) if collect_every else 0
    late = time.monotonic() - (start + phase)
    first = k = math.floor(late / period) + 1 if late > 0 else 0
    while True:
        deadline = start + phase + k * period
        if idle is not None:
            idle(deadline)
        else:
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        now = time.monotonic()
        if timing is not None:
            timing.jitter.append(now - deadline)
        if not step(now - start):
            return k + 1 - first
        finished = time.monotonic()
        if timing is not None and finished > deadline + period:
            timing.deadline_misses += 1
        if gc_every and k % gc_every == 0 and deadline + period - finished > 0.5 * period:
            gc.collect(1)  # the young generations, in the slack of a period
        k += 1


def paced_steps(period: float, start: float, step: Callable[[float], object]) -> Callable[[], None]:
    """One call, one ``step(t)`` at the next deadline of the grid ``start + k * period``.

    For the wind-down after an interruption: the steps go on at the loop's rate, on its clock.
    """

    def next_step() -> None:
        now = time.monotonic()
        deadline = start + (math.floor((now - start) / period) + 1) * period
        if deadline > now:
            time.sleep(deadline - now)
        step(deadline - start)

    return next_step


@contextmanager
def quiet_collector() -> Iterator[None]:
    """No automatic garbage collection inside a real-time loop (a full pass takes milliseconds).

    What exists is frozen out of the collector; the loop collects young generations itself when
    a period has slack (see :func:`paced_loop`); a full collection runs at the end.
    """
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
        gc.collect()
