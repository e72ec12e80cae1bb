"""The simulated SLCAN adapter between a TCP serial line and the drives' virtual CAN bus.

Lines from the host are answered by the adapter's firmware (:mod:`deploy.slcan.adapter`); the
frames it accepts, and those the drives send, cross the paced bus (:mod:`deploy.slcan.wire`)
before they reach the other side. :func:`serve_firmware` is ``firmware-sim --slcan-server``: the
four simulated drives on a private virtual bus, the adapter the only way to them.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from mecanum_hil.deploy.bus.buses import open_bus, unique_channel
from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.nodes import DrivesOptions, RealtimeDrives
from mecanum_hil.deploy.slcan.adapter import SlcanAdapter, Status
from mecanum_hil.deploy.slcan.codec import LineSplitter
from mecanum_hil.deploy.slcan.server import SerialLineServer
from mecanum_hil.deploy.slcan.wire import BusWire
from mecanum_hil.mecanum import config

log = logging.getLogger(__name__)

ADAPTER_SUMMARY = "adapter.json"
POLL = 0.001
"""Longest wait of the bus side [s]: within the drives' own tick."""
# The adapter's clock is time.time(): python-can's virtual bus stamps each frame with it.


class AdapterBridge:
    """The adapter's two sides: a serial line (bytes) and a CAN bus (python-can)."""

    def __init__(
        self,
        bitrate: int,
        bus: can.BusABC,
        write: Callable[[bytes], None],
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.bus = bus
        self.write = write
        self.clock = clock
        self.adapter = SlcanAdapter(bitrate, self._transmit)
        self.wire = BusWire(lambda: self.adapter.bitrate)
        self.splitter = LineSplitter()
        self.responsive = True
        """False: the adapter has hung (it neither answers nor forwards), a fault to inject."""
        self.to_host = 0
        self.to_drives = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump, name="slcan-bus", daemon=True)
        self._thread.start()

    def reset(self) -> None:
        """A new host on the line: the adapter as after power-on, a fresh line buffer."""
        with self._lock:
            self.adapter.reset()
            self.splitter = LineSplitter()

    def hang(self) -> None:
        self.responsive = False

    def on_bytes(self, data: bytes) -> None:
        """Bytes from the host: every complete line answered, in order."""
        if not self.responsive:
            return
        with self._lock:
            now = self.clock()
            replies = b"".join(self.adapter.handle(line, now) for line in self.splitter.feed(data))
        self.write(replies)

    def _transmit(self, message: can.Message, now: float) -> bool:
        return self.wire.offer(message, now, to_host=False)  # under self._lock, from on_bytes

    def _pump(self) -> None:
        bus, wire, lock = self.bus, self.wire, self._lock
        while not self._stop.is_set():
            with lock:
                next_due = wire.next_due()
            wait = POLL if next_due is None else min(POLL, max(0.0, next_due - self.clock()))
            message = bus.recv(timeout=wait)
            lines: list[bytes] = []
            with lock:
                while message is not None:
                    # Events in the order they happened: a drive's frame enters the bus at the
                    # time it was sent (the virtual bus stamps it), even if this thread was late.
                    at = message.timestamp
                    self._deliver(wire.due(at), lines)
                    if not wire.offer(message, at, to_host=True):
                        self.adapter.flag(Status.DATA_OVERRUN | Status.RX_FIFO_FULL)
                    message = bus.recv(timeout=0.0)
                self._deliver(wire.due(self.clock()), lines)
            if lines:
                self.write(b"".join(lines))

    def _deliver(self, arrived: list[tuple[can.Message, bool, float]], lines: list[bytes]) -> None:
        for frame, to_host, at in arrived:
            if not to_host:
                self.bus.send(frame)
                self.to_drives += 1
                continue
            line = self.adapter.to_host(frame, at)
            if line is not None and self.responsive:
                lines.append(line)
                self.to_host += 1

    def figures(self) -> dict[str, Any]:
        wire = self.wire
        return {
            "bitrate": self.adapter.bitrate,
            "lines": self.adapter.lines,
            "refused": dict(self.adapter.errors),
            "frames_to_host": self.to_host,
            "frames_to_drives": self.to_drives,
            "lost": {"to_host": wire.lost[True], "to_drives": wire.lost[False]},
            "bus_time": wire.busy,
        }

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()


class SlcanAdapterServer:
    """A bridge on a private virtual channel, served over TCP: what a host connects to."""

    def __init__(self, host: str, port: int, bitrate: int, channel: str | None = None) -> None:
        self.channel = channel or unique_channel("slcan")
        self.server: SerialLineServer | None = None
        self.bridge = AdapterBridge(bitrate, open_bus("virtual", self.channel), self._write)
        try:
            self.server = SerialLineServer(host, port, self.bridge.on_bytes, self.bridge.reset)
        except BaseException:
            self.bridge.close()
            raise

    def _write(self, data: bytes) -> None:
        if self.server is not None:
            self.server.write(data)

    @property
    def url(self) -> str:
        assert self.server is not None
        return self.server.url

    def figures(self) -> dict[str, Any]:
        assert self.server is not None
        return {
            **self.bridge.figures(),
            "connections": self.server.connections,
            "refused_connections": self.server.refused,
        }

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        self.bridge.close()


def serve_firmware(
    scenario: config.Scenario,
    host: str,
    port: int,
    out: RunDirectory | None,
    start_at: float | None = None,
    noise: bool = True,
    duration: float | None = None,
    announce: Callable[[str], None] = log.info,
    ros: bool = False,
) -> dict[str, Any]:
    """The simulated drives behind a simulated adapter until SIGTERM/SIGINT (or ``duration``);
    ``ros``: the true pose on ROS 2 (deploy/ros/truth.py)."""
    server = SlcanAdapterServer(host, port, scenario.bus.bitrate)
    announce(f"slcan adapter on {server.url}")
    try:
        options = DrivesOptions("virtual", server.channel, start_at, noise, duration, ros=ros)
        RealtimeDrives(scenario, out, options).run()
    finally:
        server.close()
        figures = server.figures()
        if out is not None:
            out.file(ADAPTER_SUMMARY).write_text(json.dumps(figures, indent=2) + "\n")
    return figures
