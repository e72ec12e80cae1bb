"""CPU time of a run's processes from the kernel's accounting (/proc), over a window of the run.

User plus system time of each process (``/proc/PID/stat``, its threads alive or ended), and of
each of its live threads (``/proc/PID/task/TID/stat``): which thread of the drives' process
costs what. Linux only; elsewhere the figures are None.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
"""Clock ticks per second of /proc's times."""


def _stat_fields(path: str) -> list[str] | None:
    """The fields of a /proc stat file after the command name (which may hold spaces)."""
    try:
        text = Path(path).read_text()
    except OSError:
        return None
    return text[text.rfind(")") + 2 :].split()


def cpu_seconds(pid: int, tid: int | None = None) -> float | None:
    """User plus system time [s] of process ``pid`` (or its thread ``tid``); None if gone."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    fields = _stat_fields(path)
    if fields is None or len(fields) < 13:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime: fields 14 and 15


def thread_seconds(pid: int) -> dict[int, float]:
    """User plus system time [s] of each live thread of ``pid``, by thread ID."""
    try:
        tids = [int(name) for name in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return {}
    times = {tid: cpu_seconds(pid, tid) for tid in tids}
    return {tid: value for tid, value in times.items() if value is not None}


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for name in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if name.isdigit():
            fields = _stat_fields(f"/proc/{name}/stat")
            if fields is not None and len(fields) > 1 and int(fields[1]) == pid:
                found.append(int(name))
    return found


def command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


ROS_PROCESS_NAME = "mecanum-ros"
"""The name (/proc/PID/comm) the ROS 2 process of --ros gives itself (deploy/ros/node.py)."""


def process_name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def run_processes(exclude: set[int]) -> dict[str, int]:
    """The processes of a real-time run started from this process, by role: the controller
    (this process), the simulated drives (``firmware-sim``, which hosts the bus server), the
    recorder (a multiprocessing child) and, with --ros, the ROS 2 process (named
    ROS_PROCESS_NAME); ``exclude``: children that are not the run's."""
    roles = {"controller": os.getpid()}
    for child in children(os.getpid()):
        if child in exclude:
            continue
        line = command_line(child)
        if process_name(child) == ROS_PROCESS_NAME:
            roles["ros"] = child
        elif "firmware-sim" in line:
            roles["drives"] = child
        elif "spawn_main" in line and "resource_tracker" not in line:
            roles["recorder"] = child
    return roles


SAMPLE_EVERY = 0.5
"""[s] Between two samples of the window: a run that ends early keeps its last full one."""


def in_function(thread_id: int, name: str) -> bool:
    """Whether the thread ``thread_id`` of this process is inside a function called ``name``."""
    frame = sys._current_frames().get(thread_id)
    while frame is not None:
        if frame.f_code.co_name == name:
            return True
        frame = frame.f_back
    return False


class CpuWindow:
    """Samples the run's processes from ``begin`` to ``end`` (monotonic [s]) in a thread that
    sleeps in between; :meth:`figures` gives CPU per period [us] of each, over that window (or
    up to the last sample in which every process still lived, for a run that ended early).

    ``exclude()``: the child processes that are not the run's, asked at ``begin`` (stressors).
    ``ready()``: polled from ``begin`` on; the window opens ``lead`` [s] after it first holds
    (a loop that started late: its start-up stays out of the window; at most half the time left
    to ``end``), and closes at the last sample before it stops holding.
    """

    POLL = 0.05
    """[s] Between two looks at ``ready()``."""

    def __init__(
        self,
        begin: float,
        end: float,
        period: float,
        exclude: Callable[[], set[int]] = set,
        ready: Callable[[], bool] | None = None,
        lead: float = 0.0,
    ) -> None:
        self.begin, self.end, self.period = begin, end, period
        self._exclude = exclude
        self._ready, self._lead = ready, lead
        self._first: dict[str, tuple[float, float | None, dict[int, float]]] = {}
        self._last: dict[str, tuple[float, float | None, dict[int, float]]] = {}
        self.roles: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="cpu-window", daemon=True)
        self._thread.start()

    def _snapshot(self) -> dict[str, tuple[float, float | None, dict[int, float]]]:
        now = time.monotonic()
        return {
            role: (now, cpu_seconds(pid), thread_seconds(pid)) for role, pid in self.roles.items()
        }

    def _sample(self) -> None:
        if self._stop.wait(max(0.0, self.begin - time.monotonic())):
            return
        if self._ready is not None:
            while not self._ready():
                if time.monotonic() > self.end or self._stop.wait(self.POLL):
                    return
            # A loop that started late (a loaded machine's start-up) keeps half of what is left.
            now = time.monotonic()
            opens = now + min(self._lead, 0.5 * (self.end - now))
            if opens >= self.end or self._stop.wait(max(0.0, opens - time.monotonic())):
                return
        self.roles = run_processes(self._exclude())
        self._first = self._snapshot()
        while not self._stop.wait(min(SAMPLE_EVERY, max(0.0, self.end - time.monotonic()))):
            if self._ready is not None and not self._ready():
                return  # the loop is over: what follows (the stop, the merge) is not steady
            snapshot = self._snapshot()
            if any(total is None for _, total, _ in snapshot.values()):
                return  # a process ended: the run is over
            self._last = snapshot
            if snapshot and next(iter(snapshot.values()))[0] >= self.end:
                return

    def stop(self) -> None:
        """Stop sampling (a run that ended before ``end`` has no figures)."""
        self._stop.set()
        self._thread.join(timeout=5)

    def figures(self) -> dict[str, Any] | None:
        """{role: {us_per_period, cores, pid, threads_us_per_period}, window_s}, or None."""
        self.stop()
        if not self._first or not self._last:
            return None
        result: dict[str, Any] = {}
        window = None
        for role, (t0, total0, threads0) in self._first.items():
            t1, total1, threads1 = self._last.get(role, (t0, None, {}))
            if total0 is None or total1 is None or t1 <= t0:
                result[role] = None
                continue
            window = t1 - t0
            result["window_monotonic"] = [t0, t1]
            periods = window / self.period
            # The main thread first (the loop), then the others by cost.
            threads = sorted(
                (
                    (tid, 1e6 * (threads1[tid] - threads0[tid]) / periods)
                    for tid in threads1
                    if tid in threads0
                ),
                key=lambda item: (item[0] != self.roles[role], -item[1]),
            )
            result[role] = {
                "pid": self.roles[role],
                "us_per_period": 1e6 * (total1 - total0) / periods,
                "cores": (total1 - total0) / window,
                "threads_us_per_period": [round(us, 1) for _, us in threads],
            }
        result["window_s"] = window
        return result
