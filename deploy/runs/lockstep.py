"""Runs of the nodes: lockstep simulated time, real time in one process, or separate processes.

In lockstep the launcher owns the clock and steps firmware then controller every period over
python-can's virtual bus: deterministic for a seed and as fast as the CPU allows. In real time
each node is paced by ``time.monotonic()``; the node code is the same in both.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

import can
import numpy as np

from controller.node import ControllerNode, NodeState
from deploy.pacing import Terminated, termination_as_interrupt
from deploy.record.columns import HIL_COLUMNS
from deploy.bus.buses import TappedBus, open_bus, unique_channel
from deploy.bus.buslog import CAN_LOG, BusLog
from deploy.bus.faults import DriveSnapshot, NodeFaults
from deploy.bus.faults import wrap as wrap_faults
from deploy.record.metrics import complete_run_summary, realtime_factor, summarize
from deploy.record.outputs import BackgroundWriter, RunDirectory, TraceWriter
from firmware_sim.node import FirmwareNode
from mecanum import config

log = logging.getLogger(__name__)



class InProcessRun:
    """Firmware simulator and controller in one process over a virtual bus."""

    def __init__(
        self,
        scenario: config.Scenario,
        out: RunDirectory | None,
        noise: bool = True,
        channel: str | None = None,
        operator: bool = True,
        operator_port: int | None = None,
        viewer: str = "none",
    ) -> None:
        from deploy.operator import close_channels, start_channels

        self.scenario = scenario
        self.out = out
        self.channel = channel or unique_channel()
        self.clock = 0.0
        self.rows: list[tuple[float, ...]] = []
        self.steps = 0
        self.wall_time = 0.0
        self.mode = "lockstep"
        self.error: str | None = None
        # Acquired in one order, released in reverse if any step fails (a busy operator port
        # must not leave buses, files or SCHED_FIFO behind); close() releases them after a run.
        with ExitStack() as undo:
            self.bus_log = BusLog(out.file(CAN_LOG)) if out else None
            if self.bus_log is not None:
                undo.callback(self.bus_log.close)
            faults = scenario.faults
            clock = self._now
            self.firmware_bus = wrap_faults(self._bus(to_host=True), faults, clock, "firmware")
            undo.callback(self.firmware_bus.shutdown)
            self.controller_bus = wrap_faults(self._bus(to_host=False), faults, clock, "controller")
            undo.callback(self.controller_bus.shutdown)
            self.node_faults = NodeFaults(faults)
            self.firmware = FirmwareNode(scenario, self.firmware_bus, noise=noise)
            self.controller = ControllerNode(scenario, self.controller_bus)
            self.channels = (
                start_channels(self.controller, scenario.operator, operator_port)
                if operator
                else []
            )
            undo.callback(close_channels, self.channels)
            self.trace: TraceWriter | None = out.trace_writer(HIL_COLUMNS) if out else None
            if self.trace is not None:
                undo.callback(self.trace.close)
            self.telemetry = None
            if out is not None:
                from deploy.record.telemetry import RECORDING, Telemetry

                self.telemetry = Telemetry(
                    out.file(RECORDING), scenario, HIL_COLUMNS, viewer, "HIL run"
                )
            sinks = [sink for sink in (self.trace, self.telemetry) if sink is not None]
            self.writer = BackgroundWriter(sinks)
            undo.pop_all()
        self._closed = False

    @property
    def operator_url(self) -> str | None:
        for channel in self.channels:
            if hasattr(channel, "url"):
                return str(channel.url)
        return None

    def _bus(self, to_host: bool) -> can.BusABC:
        """A node's end of the virtual bus; with a bus log, what it sends is logged.

        ``to_host``: the drives' end, whose frames the host receives (R in can.log).
        """
        bus = open_bus("virtual", self.channel)
        bus_log = self.bus_log
        if bus_log is None:
            return bus
        return TappedBus(bus, lambda message: bus_log.record(message, self.clock, rx=to_host))

    def _now(self) -> float:
        return self.clock

    @property
    def finished(self) -> bool:
        """The controller ended (its stop confirmed or timed out), or it went silent and the
        drives' watchdogs have stopped the wheels."""
        return (
            self.controller.ended
            or self.node_faults.done
            or self.clock > self.scenario.duration + 10.0  # a frozen controller's run ends too
        )

    def _step_firmware(self, t: float) -> None:
        if not self.node_faults.firmware_alive(t) and not self.firmware.silent:
            self.firmware.silence()
        self.firmware.step(t)
        self.node_faults.observe(t, self._drives)

    def _drives(self) -> DriveSnapshot:
        disarms = [axis.disarmed_at for axis in self.firmware.axes.values()]
        return disarms, self.firmware.wheel_speeds()

    def _step_controller(self, t: float) -> None:
        if not self.node_faults.controller_alive(t):
            return
        row = self.controller.step(t)
        if row is not None:
            self._row(row)

    def _row(self, row: tuple[float, ...]) -> None:
        full = (*row, self.clock, *self.firmware.plant.pose, *self.firmware.noise_value)
        self.rows.append(full)
        self.writer.write(full)

    def step(self) -> None:
        """One lockstep period: firmware to t, then the controller at t."""
        t = self.steps * self.scenario.period
        self.clock = t
        self._step_firmware(t)
        self._step_controller(t)
        self.steps += 1

    def run(self, progress: Callable[[float], None] | None = None) -> dict[str, Any]:
        """Run to the end of the scenario (or a stop); returns the summary."""
        started = time.perf_counter()
        try:
            with termination_as_interrupt():
                try:
                    while not self.finished:
                        self.step()
                        if progress is not None and self.steps % 50 == 0:
                            progress(self.controller.tau)
                except BaseException as exc:
                    self._stop_for(exc)
                    self._wind_down()
                    raise
        finally:
            # Whatever ended the run, its outputs are flushed and complete up to this moment.
            self.wall_time = time.perf_counter() - started
            summary = self.close()
        return summary

    def _stop_for(self, exc: BaseException) -> None:
        """The stop an interruption or an error calls for; its row goes to the trace."""
        if isinstance(exc, KeyboardInterrupt):
            name = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
            reason = f"interrupted by {name}"
        else:
            reason = f"error: {exc}"
            self.error = str(exc)
        if self.node_faults.controller_alive(self.clock):
            row = self.controller.safe_stop(reason, self.clock)
            if row is not None:
                self._row(row)

    def _wind_down(self) -> None:
        """Keep both nodes going until the drives report IDLE (bounded by stop_timeout).

        A failure now must not hide the one that ended the run: it is logged, and the wait ends.
        """
        try:
            while self.controller.state is NodeState.STOPPING:
                self.step()
        except Exception as exc:
            log.error("while waiting for the drives to report IDLE: %s", exc)

    def summary(self) -> dict[str, Any]:
        scenario = self.scenario
        summary: dict[str, Any] = {"controller": "unified", "mode": self.mode}
        if self.rows:
            trace = np.array(self.rows)
            summary.update(
                summarize(
                    scenario, trace, self.controller.supervisor.events, None, HIL_COLUMNS, "_true"
                )
            )
        else:
            summary.update({"duration": 0.0, "switches": []})
        counters = self.controller.counters
        simulated = self.controller.tau
        if self.scenario.faults is not None:
            buses = {"to_drives": self.controller_bus, "to_host": self.firmware_bus}
            summary["faults"] = {
                "bus": {name: dict(getattr(bus, "counts", {})) for name, bus in buses.items()},
                **self.node_faults.figures(
                    self.controller.last_command_at, self.controller.stop_time
                ),
            }
        bits = self.bus_log.bits if self.bus_log else 0
        elapsed = self.clock if self.clock > 0 else float("nan")
        summary.update(
            {
                "frames_tx": counters.frames_tx + self.firmware.frames_tx,
                "frames_rx": counters.frames_rx + self.firmware.frames_rx,
                "bus_load": bits / (elapsed * scenario.bus.bitrate)
                if bits and elapsed > 0
                else 0.0,
                "clipped_commands": counters.clipped_commands,
                "send_retries": counters.send_retries,
                "bad_frames": dict(counters.bad_frames + self.firmware.bad_frames),
                "foreign_frames": dict(counters.foreign_frames),
                "drive_refusals": dict(self.firmware.refused),
                "energy_measured": self.controller.measured_energy,
                "wall_time": self.wall_time,
                "realtime_factor": realtime_factor(simulated, self.wall_time),
                "stop_reason": self.controller.stop_reason,
                "stop_time": self.controller.stop_time,
                **self.controller.shutdown_figures(),
                "error": self.error,
                "pids": {"controller": os.getpid(), "firmware": os.getpid()},
                "operator_refused": sum(getattr(c, "refused", 0) for c in self.channels),
            }
        )
        return complete_run_summary(summary)

    def close(self) -> dict[str, Any]:
        """Flush and close every output; write summary.json. Safe to call twice."""
        if self._closed:
            return self.summary()
        self._closed = True
        from deploy.operator import close_channels

        close_channels(self.channels)
        self.writer.drain()
        if self.trace is not None:
            self.trace.close()
        if self.bus_log is not None:
            self.bus_log.close()
        if self.telemetry is not None:
            controller = self.controller
            self.telemetry.events(
                controller.supervisor.events, controller.stop_reason, controller.tau
            )
            self.telemetry.close()
        for bus in (self.controller_bus, self.firmware_bus):
            bus.shutdown()
        summary = self.summary()
        if self.out is not None:
            if self.rows:
                from deploy.record.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure
                from deploy.record.outputs import FIGURE

                rows = np.array(self.rows)
                save_paper_figure(HIL_COLUMNS, rows, self.out.file(FIGURE), "HIL run")
                save_noise_figure(HIL_COLUMNS, rows, self.out.file(NOISE_FIGURE), "HIL run")
            self.out.write_summary(summary)
        return summary
