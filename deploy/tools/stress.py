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


def bench_stress(
    run: Callable[[float, Callable[[str], object]], dict[str, Any]],
    rates: list[float],
) -> dict[str, Any]:
    """``run(rate, on_operator_url)`` is one real-time run at ``rate`` [Hz]; each is stressed."""
    results: dict[str, Any] = {"cpu_spinners": os.cpu_count(), "flood_clients": FLOOD_CLIENTS}
    for rate in rates:
        with stressed() as stressors:
            summary = run(rate, stressors.flood)
            flood = stressors.stop()
        jitter = summary.get("jitter_ms") or {}
        results[f"{rate:g}"] = {
            "jitter_ms": jitter,
            "max_lateness_ms": jitter.get("max"),
            "deadline_misses": summary["deadline_misses"],
            "stop_reason": summary["stop_reason"],
            "realtime_priority": summary["realtime_priority"],
            "memory_locked": summary["memory_locked"],
            "recording_lost": summary["recording_lost"],
            "operator_refused": summary["operator_refused"],
            "flood": flood,
        }
    return results
