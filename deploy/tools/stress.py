"""``mecanum-hil bench --stress``: real-time runs beside a machine that is made busy on purpose.

What a robot's computer does beside its controller: other processes using every core, a logger
writing to disk with fsync, operators polling the controller. Each stressor is a process of its
own (or a thread in one), started before the run and stopped after it; every socket is on
127.0.0.1.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

FLOOD_CLIENTS = 6
"""Operator clients, each sending STATUS lines as fast as the server takes them."""
DISK_CHUNK = 1 << 20
"""Bytes written (then fsync'ed) per disk stressor write."""


def _ordinary() -> None:
    """A stressor is an ordinary process, whatever the policy of the one that started it."""
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _spin() -> None:
    _ordinary()
    while True:
        pass


def _disk(directory: str) -> None:
    _ordinary()
    chunk = os.urandom(DISK_CHUNK)
    with open(os.path.join(directory, "stress.bin"), "wb") as handle:
        while True:
            handle.write(chunk)
            handle.flush()
            os.fsync(handle.fileno())
            if handle.tell() > 64 * DISK_CHUNK:
                handle.seek(0)


def _flood_client(url: str, stop: threading.Event, counts: dict[str, int]) -> None:
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    while not stop.is_set():
        try:
            with socket.create_connection((host, int(port)), timeout=1.0) as sock:
                stream = sock.makefile("rb")
                while not stop.is_set():
                    sock.sendall(b"STATUS\n" * 20)
                    for _ in range(20):
                        line = stream.readline()
                        if not line:
                            raise ConnectionResetError
                        counts["answers" if line.startswith(b"OK") else "errors"] += 1
        except OSError:
            counts["reconnects"] += 1
            time.sleep(0.01)


def _flood(url: str, conn: Any) -> None:
    """The operator flood: FLOOD_CLIENTS clients in one process, reconnecting when dropped;
    on a word from ``conn`` it stops and answers with its counts."""
    _ordinary()
    counts = {"answers": 0, "errors": 0, "reconnects": 0}
    halt = threading.Event()
    clients = [
        threading.Thread(target=_flood_client, args=(url, halt, counts), daemon=True)
        for _ in range(FLOOD_CLIENTS)
    ]
    for client in clients:
        client.start()
    conn.recv()
    halt.set()
    for client in clients:
        client.join(timeout=2.0)
    conn.send(counts)


class Stressors:
    """CPU spinners (one per core) and an fsync'ing disk writer now; the flood once asked.

    Spinners and writer are stopped by SIGTERM; the flood by a word on its pipe (it answers
    with its counts). No semaphore is shared, so none can leak.
    """

    def __init__(self) -> None:
        self._context = multiprocessing.get_context("spawn")
        self._tmp = tempfile.TemporaryDirectory(prefix="mecanum-stress-")
        self.processes = [
            self._context.Process(target=_spin, daemon=True) for _ in range(os.cpu_count() or 1)
        ]
        self.processes.append(
            self._context.Process(target=_disk, args=(self._tmp.name,), daemon=True)
        )
        for process in self.processes:
            process.start()
        self._flood: tuple[Any, Any] | None = None
        self._figures: dict[str, int] | None = None

    def flood(self, url: str) -> None:
        mine, theirs = self._context.Pipe()
        process = self._context.Process(target=_flood, args=(url, theirs), daemon=True)
        process.start()
        self._flood = (process, mine)

    def pids(self) -> set[int]:
        """The stressors' processes (not the run's)."""
        flood = [] if self._flood is None else [self._flood[0]]
        return {p.pid for p in [*self.processes, *flood] if p.pid is not None}

    def stop(self) -> dict[str, int]:
        """Stop every stressor (idempotent); returns the flood's counts."""
        if self._figures is not None:
            return self._figures
        self._figures = {}
        if self._flood is not None:
            process, conn = self._flood
            conn.send("stop")
            if conn.poll(10.0):
                self._figures = conn.recv()
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
        for process in self.processes:
            process.terminate()
            process.join(timeout=5)
        self._tmp.cleanup()
        return self._figures


@contextlib.contextmanager
def stressed() -> Iterator[Stressors]:
    stressors = Stressors()
    try:
        yield stressors
    finally:
        stressors.stop()


def _floor(rate: float, seconds: float, priority: int | None, conn: Any) -> None:
    """A loop paced and scheduled like the controller's that does nothing: what the host
    itself allows."""
    from mecanum_hil.deploy.pacing import (
        LoopTiming,
        lock_memory,
        paced_loop,
        request_short_slice,
        use_realtime_priority,
    )

    if use_realtime_priority(priority) is None:
        request_short_slice()  # as the nodes do without SCHED_FIFO
    lock_memory()
    timing = LoopTiming()
    start, cpu = time.monotonic(), time.process_time()
    periods = paced_loop(1.0 / rate, start, lambda t: t < seconds, timing)
    # What pacing alone costs a period (the waits' wake-ups): the floor of a loop's CPU.
    cpu_us = 1e6 * (time.process_time() - cpu) / max(1, periods)
    conn.send({**timing.figures(), "cpu_us_per_period": cpu_us})


def host_floor(rate: float, seconds: float, priority: int | None) -> dict[str, Any]:
    """The jitter and misses of an empty loop at ``rate`` [Hz] for ``seconds``, in a process of
    its own with the runs' priority: stalls the host causes whatever the loop does (on a
    virtual machine, the time its cores were taken away: steal)."""
    context = multiprocessing.get_context("spawn")
    mine, theirs = context.Pipe()
    process = context.Process(target=_floor, args=(rate, seconds, priority, theirs), daemon=True)
    process.start()
    figures: dict[str, Any] = mine.recv() if mine.poll(seconds + 30.0) else {}
    process.join(timeout=5)
    return figures


def _steal_ticks() -> int | None:
    """CPU time the hypervisor took from this machine's cores [clock ticks], if it says."""
    try:
        with open("/proc/stat") as handle:
            return int(handle.readline().split()[8])
    except (OSError, IndexError, ValueError):
        return None


def bench_stress(
    run: Callable[[float, Stressors], dict[str, Any]],
    rates: list[float],
    floor_seconds: float = 0.0,
    priority: int | None = None,
) -> dict[str, Any]:
    """``run(rate, stressors)`` is one real-time run at ``rate`` [Hz] beside ``stressors``
    (it starts their flood, ``stressors.flood(operator_url)``, once the operator is up).

    With ``floor_seconds``, each rate's run is preceded, under the same stress, by the host's
    floor (:func:`host_floor`); the steal time over each run is reported where the kernel has it.
    """
    results: dict[str, Any] = {"cpu_spinners": os.cpu_count(), "flood_clients": FLOOD_CLIENTS}
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    for rate in rates:
        with stressed() as stressors:
            floor = host_floor(rate, floor_seconds, priority) if floor_seconds > 0 else None
            stolen = _steal_ticks()
            summary = run(rate, stressors)
            after = _steal_ticks()
            flood = stressors.stop()
        jitter = summary.get("jitter_ms") or {}
        results[f"{rate:g}"] = {
            "host_floor": floor,
            "steal_ms": None
            if stolen is None or after is None
            else 1000.0 * (after - stolen) / tick,
            "jitter_ms": jitter,
            "max_lateness_ms": jitter.get("max"),
            "deadline_misses": summary["deadline_misses"],
            "stop_reason": summary["stop_reason"],
            "realtime_priority": summary["realtime_priority"],
            "memory_locked": summary["memory_locked"],
            "recording_lost": summary["recording_lost"],
            "operator_refused": summary["operator_refused"],
            "flood": flood,
            "cpu": summary.get("cpu"),
        }
    return results
