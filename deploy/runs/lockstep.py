"""Runs of the nodes: lockstep simulated time, real time in one process, or separate processes.

In lockstep the launcher owns the clock and steps firmware then controller every period over
python-can's virtual bus: deterministic for a seed and as fast as the CPU allows. In real time
each node is paced by ``time.monotonic()``; the node code is the same in both.
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from mecanum_hil.controller.node import ControllerNode, NodeState
from mecanum_hil.deploy.bus.buses import Tap, unique_channel
from mecanum_hil.deploy.bus.buslog import CAN_LOG, BusLog
from mecanum_hil.deploy.bus.faults import DriveSnapshot, NodeFaults
from mecanum_hil.deploy.lifetime import uninterrupted
from mecanum_hil.deploy.pacing import signal_name, termination_as_interrupt
from mecanum_hil.deploy.record.columns import HIL_COLUMNS, hil_row
from mecanum_hil.deploy.record.outputs import (
    BackgroundWriter,
    RunDirectory,
    TraceWriter,
    output_failed,
)
from mecanum_hil.deploy.reports import RunSummary
from mecanum_hil.deploy.session import RunSession, controller_figures, firmware_figures
from mecanum_hil.firmware_sim.node import FirmwareNode
from mecanum_hil.mecanum import config

OUTPUT_CHECK = 10
"""Every how many periods the run looks whether its outputs still write."""
_HISTORY = 1000
"""Steps of true pose kept: longer than the feedback may be stale before the run stops."""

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
        ros: bool = False,
    ) -> None:
        """``ros``: publish on ROS 2 and take its requests (--ros; deploy/ros/), paced by
        ``ros.realtime_factor``."""
        self.scenario = scenario
        self.out = out
        self.channel = channel or unique_channel()
        self.clock = 0.0
        self.rows: list[tuple[float, ...]] = []
        self._history: deque[tuple[float, float, float]] = deque(maxlen=_HISTORY)
        """(step time [s], true x [m], true y [m]) of the last steps."""
        self.steps = 0
        self.wall_time = 0.0
        self.ros: Any = None
        """The ROS 2 bridge of --ros (deploy.ros.bridge.RosBridge), or None."""
        self.ros_figures: dict[str, Any] | None = None
        self.mode = "lockstep"
        self.error: str | None = None
        # Acquired in one order and released in reverse by the session, also when a later
        # step fails (a busy operator port must not leave buses, files or threads behind).
        self.session = RunSession(scenario, out, self.mode)
        try:
            self._open_nodes(noise)
            self._open_channels(operator, operator_port, ros)
            self._open_outputs(viewer)
        except BaseException:
            self.session.close()
            raise
        self._closed = False

    def _open_nodes(self, noise: bool) -> None:
        """can.log, both nodes' ends of the virtual bus, and the nodes on them."""
        scenario, session, out = self.scenario, self.session, self.out
        self.bus_log = session.acquire(BusLog(out.file(CAN_LOG)), BusLog.close) if out else None
        self.firmware_end = session.node_bus(
            "firmware", "virtual", self.channel, self._now, self._tap(to_host=True)
        )
        self.controller_end = session.node_bus(
            "controller", "virtual", self.channel, self._now, self._tap(to_host=False)
        )
        self.firmware_bus = self.firmware_end.bus
        self.controller_bus = self.controller_end.bus
        self.node_faults = NodeFaults(scenario.faults)
        self.firmware = FirmwareNode(scenario, self.firmware_bus, noise=noise)
        self.controller = ControllerNode(scenario, self.controller_bus)

    def _open_channels(self, operator: bool, operator_port: int | None, ros: bool) -> None:
        """The operator's channels (``operator``) and the ROS 2 bridge (``ros``)."""
        from mecanum_hil.deploy.operator import close_channels, start_channels

        scenario, session = self.scenario, self.session
        self.channels = session.acquire(
            start_channels(self.controller, scenario.operator, operator_port) if operator else [],
            close_channels,
        )
        if ros:
            from mecanum_hil.deploy.ros.bridge import RosBridge
            from mecanum_hil.deploy.ros.records import RecordMaker

            self.ros = session.acquire(
                RosBridge(scenario, self.controller, lockstep=True, truth=True),
                self._close_ros,
            )
            self.ros.channel.start()
            self._records = RecordMaker(self.controller)

    def _open_outputs(self, viewer: str) -> None:
        """trace.csv and run.rrd (with the ``viewer``'s stream), when the run has a folder."""
        scenario, session, out = self.scenario, self.session, self.out
        self.trace: TraceWriter | None = (
            session.acquire(out.trace_writer(HIL_COLUMNS), TraceWriter.close) if out else None
        )
        self.telemetry = None
        if out is not None:
            from mecanum_hil.deploy.record.telemetry import RECORDING, Telemetry

            self.telemetry = session.acquire(
                Telemetry(out.file(RECORDING), scenario, HIL_COLUMNS, viewer, "HIL run"),
                self._close_telemetry,
            )
        # The trace is written in step with the run, as can.log is: a disk that fills keeps
        # both up to the same moment (a thread of its own fell seconds of rows behind a run
        # this fast, which the full disk then took). The viewer's stream is the slow sink: it
        # has the thread, drained before the files it writes close (released first: acquired
        # last).
        sinks = [self.telemetry] if self.telemetry is not None else []
        self.writer = session.acquire(BackgroundWriter(sinks), BackgroundWriter.drain)

    @property
    def operator_url(self) -> str | None:
        for channel in self.channels:
            if hasattr(channel, "url"):
                return str(channel.url)
        return None

    def _tap(self, to_host: bool) -> Tap | None:
        """What a node's end sends goes to can.log (``to_host``: the drives' end, R there)."""
        bus_log = self.bus_log
        if bus_log is None:
            return None
        return lambda message: bus_log.record(message, self.clock, rx=to_host)

    def _close_ros(self, bridge: Any) -> None:
        self.ros_figures = bridge.close()

    def _close_telemetry(self, telemetry: Any) -> None:
        controller = self.controller
        telemetry.events(controller.supervisor.events, controller.stop_reason, controller.tau)
        telemetry.close()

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
        self._history.append((t, *self.firmware.plant.pose[:2]))
        self.node_faults.observe(t, self._drives)

    def _true_at(self, t: float) -> tuple[float, float]:
        """The true position [m] at step time t of the last ones (the instant a row's odometry
        refers to)."""
        for at, x, y in reversed(self._history):
            if at <= t + 1e-12:
                return x, y
        _, x, y = self._history[0]
        return x, y

    def _drives(self) -> DriveSnapshot:
        disarms = [axis.disarmed_at for axis in self.firmware.axes.values()]
        return disarms, self.firmware.wheel_speeds()

    def _step_controller(self, t: float) -> tuple[float, ...] | None:
        if not self.node_faults.controller_alive(t):
            return None
        row = self.controller.step(t)
        if row is not None:
            self._row(row)
        return row

    def _row(self, row: tuple[float, ...]) -> None:
        full = hil_row((*row, self.clock), self.firmware.plant_row(), self._true_at(row[-1]))
        self.rows.append(full)
        if self.trace is not None:
            self.trace.write(full)
        self.writer.write(full)

    def step(self) -> None:
        """One lockstep period: firmware to t, then the controller at t."""
        t = self.steps * self.scenario.period
        self.clock = t
        self._step_firmware(t)
        row = self._step_controller(t)
        if self.ros is not None:
            truth = self.firmware.plant.pose
            self.ros.put(self._records.make(t, row, truth=truth))
        self.steps += 1
        if self.steps % OUTPUT_CHECK == 0 and self.controller.state is not NodeState.STOPPING:
            failed = self.output_error()
            if failed is not None and not self.controller.ended:
                # The run's record can no longer be kept: it stops, as for any other safety
                # reason, and says which file failed and why.
                reason = f"cannot write {failed}"
                output_failed(reason, said=True)  # the stop's line names it
                row = self.controller.safe_stop(reason, t, announce=False)
                if row is not None:
                    self._row(row)

    def output_error(self) -> str | None:
        """``PATH: reason`` of the first output that could not be written, if any."""
        for sink in (self.trace, self.bus_log, self.telemetry):
            error = getattr(sink, "error", None)
            if error is not None:
                return str(error)
        return None

    def recording_lost(self) -> dict[str, int]:
        """Rows and frames not written since an output failed."""
        return {
            "rows": self.trace.lost if self.trace is not None else 0,
            "frames": self.bus_log.lost if self.bus_log is not None else 0,
        }

    def run(self, progress: Callable[[float], None] | None = None) -> dict[str, Any]:
        """Run to the end of the scenario (or a stop); returns the summary."""
        started = time.perf_counter()
        factor = self.scenario.ros.realtime_factor if self.ros is not None else 0.0
        try:
            with termination_as_interrupt():
                try:
                    while not self.finished:
                        if factor > 0:  # --ros: paced so that ROS tools see a live robot
                            ahead = self.clock / factor - (time.perf_counter() - started)
                            if ahead > 0:
                                time.sleep(ahead)
                        self.step()
                        if progress is not None and self.steps % 50 == 0:
                            progress(self.controller.tau)
                except BaseException as exc:
                    with uninterrupted():
                        self._stop_for(exc)
                        self._wind_down()
                    raise
        finally:
            # Whatever ended the run, its outputs are flushed and complete up to this moment.
            with uninterrupted():
                self.wall_time = time.perf_counter() - started
                summary = self.close()
        return summary

    def _stop_for(self, exc: BaseException) -> None:
        """The stop an interruption or an error calls for; its row goes to the trace."""
        if isinstance(exc, KeyboardInterrupt):
            reason = f"interrupted by {signal_name(exc)}"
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

    def recorded(self) -> np.ndarray:
        """The rows so far, as an array (HIL_COLUMNS)."""
        return np.array(self.rows) if self.rows else np.empty((0, len(HIL_COLUMNS)))

    def summary(self, trace: np.ndarray | None = None) -> dict[str, Any]:
        """summary.json's content; ``trace``: :meth:`recorded`, when the caller has it already."""
        return self._summary(self.recorded() if trace is None else trace).as_dict()

    def _summary(self, trace: np.ndarray) -> RunSummary:
        controller, firmware = self.controller, self.firmware
        figures = {
            **controller_figures(controller, self.controller_end, self.channels),
            "error": self.error,
            "recording_lost": self.recording_lost(),
            "ros": self.ros_figures,
        }
        return self.session.summary(
            trace,
            controller.supervisor.events,
            figures,
            firmware_figures(firmware, self.firmware_end),
            wall=self.wall_time,
            pids={"controller": os.getpid(), "firmware": os.getpid()},
            bus_bits=self.bus_log.bits if self.bus_log else 0,
            node_faults=self.node_faults.figures(controller.last_command_at, controller.stop_time),
            elapsed=self.clock,
        )

    def close(self) -> dict[str, Any]:
        """Flush and close every output; write summary.json. Safe to call twice."""
        if self._closed:
            return self.summary()
        self._closed = True
        self.session.close()
        trace = self.recorded()
        summary = self._summary(trace)
        self.session.finish(trace, summary, "HIL run")
        return summary.as_dict()
