"""Each node alone, in real time: for a robot (SocketCAN), a bench, or one side of --processes.

Both nodes take their time from ``time.monotonic()`` relative to ``start_at`` (a monotonic
instant shared by processes on one machine), so their traces line up.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from mecanum_hil.controller.drive_bank import interface_name
from mecanum_hil.controller.node import ControllerNode, NodeState
from mecanum_hil.deploy.bus.buses import LoopbackServer
from mecanum_hil.deploy.bus.faults import NodeFaults
from mecanum_hil.deploy.lifetime import uninterrupted
from mecanum_hil.deploy.operator import close_channels, serve_channels_until, start_channels
from mecanum_hil.deploy.pacing import (
    COLLECT_EVERY,
    LoopTiming,
    SchedulerState,
    Terminated,
    default_slice,
    lock_memory,
    paced_loop,
    paced_steps,
    quiet_collector,
    request_short_slice,
    restore_priority,
    signal_name,
    termination_as_interrupt,
    use_realtime_priority,
)
from mecanum_hil.deploy.record.columns import NODE_COLUMNS
from mecanum_hil.deploy.record.outputs import RunDirectory, WholeLineFile, output_failed, read_trace
from mecanum_hil.deploy.reports import ControllerReport, DriveReport, ProcessDeath
from mecanum_hil.deploy.session import NodeBus, RunSession, controller_figures, firmware_figures
from mecanum_hil.firmware_sim.node import PLANT_COLUMNS, FirmwareNode
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import BusError, MecanumHilError

if TYPE_CHECKING:
    from mecanum_hil.deploy.record.recorder import Recorder
    from mecanum_hil.deploy.ros.truth import TruthPublisher

log = logging.getLogger(__name__)

PLANT_TRACE = "plant.csv"
CONTROLLER_TRACE = "controller.csv"
CONTROLLER_SUMMARY = "controller.json"
FIRMWARE_SUMMARY = "firmware.json"
PLANT_FLUSH = 500
"""Every how many drive ticks plant.csv is handed to the OS."""
CATCH_UP = 0.05
"""[s] The most simulated time the real-time drives advance in one call before reading the bus
again."""
RECORDER_CHECK = 10
"""Every how many periods the loop looks whether the recorder process lives (one waitpid)."""


@dataclass(frozen=True)
class RealtimeScheduling:
    """What a real-time loop got of the host: SCHED_FIFO, a short slice, locked memory."""

    previous: SchedulerState | None
    """The scheduler before SCHED_FIFO (None: not applied)."""
    slice: float | None
    """The fair scheduler's slice asked for without SCHED_FIFO [s] (None: not asked, or not
    granted)."""
    memory_locked: bool

    @classmethod
    def take(cls, priority: int | None) -> RealtimeScheduling:
        """SCHED_FIFO at ``priority``, else a short slice; memory locked."""
        previous = use_realtime_priority(priority)
        # Without SCHED_FIFO, a short fair-scheduler slice lets the loop preempt busy tasks on
        # waking.
        short = None if previous is not None else request_short_slice()
        return cls(previous, short, lock_memory())

    @property
    def realtime_priority(self) -> bool:
        return self.previous is not None

    def restore(self) -> None:
        """The loop is over: a caller's later processes must not inherit SCHED_FIFO."""
        restore_priority(self.previous)
        if self.slice is not None:
            default_slice()


@dataclass(frozen=True)
class ControllerOptions:
    """How a real-time controller joins its bus and what it writes."""

    interface: str
    """The python-can interface of its bus."""
    channel: str
    start_at: float | None = None
    """Its t = 0, a monotonic instant shared with the drives' process (None: now)."""
    operator_port: int | None = None
    """The operator's TCP port (None: the scenario's; 0: any free one)."""
    trace_name: str = CONTROLLER_TRACE
    announce: Callable[[str], None] = log.info
    """Where the operator channel's address is said."""
    recording: bool = True
    """Also write run.rrd."""
    bus_log: bool = True
    """Also write can.log (the frames this node sends and receives)."""
    run_summary: bool = False
    """The controller is the whole run (on a robot): it also writes summary.json (the run's
    schema; the position error of its odometry, the only pose it knows)."""
    figures: bool = True
    """With ``run_summary``: also figure.png, as every runner does."""
    ros: bool = False
    """A ROS 2 process publishes the loop's records and takes requests (--ros; deploy/ros/),
    its requests served in the idle wait as the operator's lines are."""


class RealtimeController:
    """The controller node on a real-time loop until the scenario ends, a stop, or a signal.

    The loop's thread is the process's only busy thread: the trace, can.log and run.rrd are
    written by the recorder process, and the operator channel is served in the loop's idle
    wait (a bounded number of lines a period). What it acquires (the recorder, its bus, the
    operator channels, the ROS bridge) is its session's, released by :meth:`run`'s end, or at
    once when acquiring a later one failed.
    """

    node: ControllerNode
    """The controller node, once made (the recorder's last writes need it when it exists)."""

    def __init__(
        self, scenario: config.Scenario, out: RunDirectory, options: ControllerOptions
    ) -> None:
        self.scenario = scenario
        self.out = out
        self.options = options
        self.session = RunSession(scenario, out, "controller")
        self.t = 0.0
        """The node time of the period being stepped [s]."""
        self.periods = 0
        self.recorder_death: ProcessDeath | None = None
        """The recorder's death, once the loop noticed it."""
        self.ros_figures: dict[str, Any] | None = None
        self.interrupted: str | None = None
        """'SIGINT' or 'SIGTERM' once a signal ended the loop."""
        self.report: ControllerReport | None = None
        """What the run reports, once it ended (whether :meth:`run` returned or raised)."""
        self.node_faults = NodeFaults(scenario.faults)
        self.timing = LoopTiming()
        self.bridge: Any = None
        """The ROS 2 bridge of --ros (deploy.ros.bridge.RosBridge), or None."""
        try:
            self._acquire()
        except BaseException:
            self.session.close()
            raise

    def _acquire(self) -> None:
        from mecanum_hil.deploy.record.recorder import Recorder

        scenario, options, session = self.scenario, self.options, self.session
        recorder = Recorder(
            self.out.path, scenario, NODE_COLUMNS, "controller", bus_log=options.bus_log,
            recording=options.recording, trace_name=options.trace_name,
        )  # fmt: skip
        self.recorder = session.acquire(recorder, self._close_recorder)
        self.end = session.node_bus(
            "controller", options.interface, options.channel, self._now,
            on_send=self._sent, on_recv=self._received,
        )  # fmt: skip
        self.node = ControllerNode(scenario, self.end.bus)
        self.channels = session.acquire(
            start_channels(self.node, scenario.operator, options.operator_port, threaded=False),
            close_channels,
        )
        if options.ros:
            from mecanum_hil.deploy.ros.bridge import RosBridge
            from mecanum_hil.deploy.ros.records import RecordMaker

            self.bridge = session.acquire(
                RosBridge(scenario, self.node, lockstep=False), self._close_ros
            )
            self.channels = [*self.channels, self.bridge.channel]
            self.records = RecordMaker(self.node)

    def _now(self) -> float:
        return self.t

    def _sent(self, message: can.Message) -> None:
        self.recorder.frame(message, self.t, rx=False)

    def _received(self, message: can.Message) -> None:
        self.recorder.frame(message, self.t, rx=True)

    def _close_recorder(self, recorder: Recorder) -> None:
        """The recorder's last writes: the switch events and the stop, once the node exists."""
        node = getattr(self, "node", None)
        if node is not None:
            recorder.close(node.supervisor.events, node.stop_reason, node.tau)
        else:
            recorder.close()

    def _close_ros(self, bridge: Any) -> None:
        self.ros_figures = bridge.close()

    def run(self) -> ControllerReport:
        """Run the loop to its end, then stop the robot as what ended it calls for; writes
        controller.json (and, with ``run_summary``, the run's outputs). A signal is raised
        again once the robot stopped and the outputs are written."""
        for channel in self.channels:
            if hasattr(channel, "url"):
                self.options.announce(f"operator channel on {channel.url}")
        scheduling = RealtimeScheduling.take(self.scenario.controller.realtime_priority)
        self.start = time.monotonic() if self.options.start_at is None else self.options.start_at
        if self.bridge is not None:
            self.bridge.set_start(self.start)  # ROS stamps: the wall clock's time of node time t
        started = time.perf_counter()
        try:
            with termination_as_interrupt(), quiet_collector():
                try:
                    paced_loop(self.scenario.period, self.start, self._step, self.timing,
                               COLLECT_EVERY, idle=self._idle)  # fmt: skip
                    if self.recorder_death is not None:
                        cause = self.recorder_death.cause
                        self._stop_for(f"{cause} at t={self.t:.2f} s", announce=False)
                except KeyboardInterrupt as exc:
                    self.interrupted = signal_name(exc)
                    self._stop_for(f"interrupted by {self.interrupted}")
                except BaseException as exc:
                    self._stop_for(f"error: {exc}", announce=False)  # the caller reports it
                    raise
        finally:
            with uninterrupted():  # the stop and the outputs are not cut short by a signal
                self._finish(time.perf_counter() - started, scheduling)
        if self.interrupted == "SIGTERM":
            raise Terminated(self.interrupted)
        if self.interrupted:
            raise KeyboardInterrupt(self.interrupted)
        assert self.report is not None
        return self.report

    def _finish(self, wall: float, scheduling: RealtimeScheduling) -> None:
        """The loop is over (after ``wall`` [s]): what remains (the recorder's last writes, the
        outputs) is no longer real-time work; the report is made and written."""
        scheduling.restore()
        self.session.close()
        self.report = self._report(wall, scheduling)
        write_figures(self.out.file(CONTROLLER_SUMMARY), self.report.as_dict())
        if self.options.run_summary:
            self._write_run_summary(self.report)

    def _idle(self, deadline: float) -> None:
        serve_channels_until(self.channels, deadline)

    def _step(self, t: float) -> bool:
        """One period at node time ``t`` [s]; whether the loop goes on."""
        self.t = t
        if not self.node_faults.controller_alive(t):
            return False  # the injected death of the controller: no stop, the watchdogs act
        node = self.node
        row = node.step(t)
        if row is not None:
            self.recorder.row((*row, t))
        if self.bridge is not None:
            jitter = self.timing.jitter
            self.bridge.put(self.records.make(t, row, jitter[-1] if jitter else math.nan))
        self.periods += 1
        if self.periods % RECORDER_CHECK == 0 and not node.ended and self._recorder_lost(t):
            return False
        return not node.ended

    def _recorder_lost(self, t: float) -> bool:
        """Whether the recorder died, and the run stops for it (``recording.on_loss``)."""
        recorder = self.recorder
        if self.recorder_death is not None or recorder.check_alive():
            return False
        self.recorder_death = ProcessDeath("recorder", str(recorder.died), noticed_at=t)
        stops = self.scenario.recording.on_loss == "stop"
        then = "the run stops" if stops else "the run goes on"
        text = f"{recorder.died} at t={t:.2f} s: nothing more is recorded, {then}"
        log.error("%s", text)
        output_failed(text, said=True)
        return stops

    def _stop_for(self, reason: str, announce: bool = True) -> None:
        """Stop the robot and keep listening until the drives report IDLE (bounded)."""
        with uninterrupted():
            next_step = paced_steps(self.scenario.period, self.start, self._step)
            try:
                row = self.node.safe_stop(reason, self.t, announce)
                if row is not None:
                    self.recorder.row((*row, self.t))
                while self.node.state is NodeState.STOPPING:
                    next_step()
            except Exception as exc:  # the error that ended the run is the one reported
                log.info("while waiting for the drives to report IDLE: %s", exc)

    def _report(self, wall: float, scheduling: RealtimeScheduling) -> ControllerReport:
        node, recorded = self.node, self.recorder.figures
        return ControllerReport(
            counts=controller_figures(node, self.end, self.channels),
            node_faults=self.node_faults.figures(node.last_command_at, node.stop_time),
            bus_bits=recorded.get("bits", 0),
            recording_lost={
                "rows": recorded.get("lost_rows", 0),
                "frames": recorded.get("lost_frames", 0),
            },
            wall_time=wall,
            process_died=self.recorder_death,
            ros=self.ros_figures or None,
            interrupted=self.interrupted,
            realtime_priority=scheduling.realtime_priority,
            scheduler_slice=scheduling.slice,
            memory_locked=scheduling.memory_locked,
            timing=self.timing.figures(),
        )

    def _write_run_summary(self, report: ControllerReport) -> None:
        """summary.json (and figure.png) of a controller that is the whole run; a failure is
        said in one line: what ended the run must not be hidden by its summary failing."""
        trace_path = self.out.file(self.options.trace_name)
        try:
            columns, rows = read_trace(trace_path)
            if columns != NODE_COLUMNS:
                raise MecanumHilError(f"{trace_path.name}: unexpected columns")
            summary = self.session.summary(
                rows, self.node.supervisor.events, report.as_dict(), None,
                wall=report.wall_time, pids={"controller": os.getpid()},
                bus_bits=report.bus_bits, columns=NODE_COLUMNS,
            )  # fmt: skip
            self.session.finish(rows, summary, "controller", NODE_COLUMNS, self.options.figures)
        except (OSError, ValueError, MecanumHilError) as exc:
            output_failed(f"summary.json not written: {exc}")


@dataclass(frozen=True)
class DrivesOptions:
    """How the real-time simulated drives reach their bus and how long they serve."""

    interface: str
    channel: str
    start_at: float | None = None
    """Their t = 0, a monotonic instant shared with the controller's process (None: now)."""
    noise: bool = True
    duration: float | None = None
    """[s] of node time to serve (None: until SIGTERM/SIGINT)."""
    serve: Callable[[str], None] | None = None
    """The drives host the bus themselves, a python-can-remote server on 127.0.0.1 (its URL is
    handed to ``serve``), as a CAN adapter would be hardware beside the drives."""
    datagram: bool = False
    """With ``serve``: the two-node datagram bus instead (:mod:`deploy.bus.datagram`)."""
    ros: bool = False
    """The true pose on ROS 2 (sim/true_pose, deploy/ros/truth.py)."""


class RealtimeDrives:
    """The firmware simulator in real time until SIGTERM/SIGINT (or its ``duration``).

    With an output folder: the plant's true pose (plant.csv) and the node's counts
    (firmware.json, :class:`DriveReport`).
    """

    def __init__(
        self, scenario: config.Scenario, out: RunDirectory | None, options: DrivesOptions
    ) -> None:
        self.scenario = scenario
        self.out = out
        self.options = options
        self.t = 0.0
        """The node time of the tick being stepped [s]."""
        self.behind = 0.0
        """The most the simulated time fell behind the wall clock [s]."""
        # The simulated drives stand for hardware: in real time they get the controller's
        # priority, first, so that the threads of the bus server they host inherit it.
        if use_realtime_priority(scenario.controller.realtime_priority) is None:
            request_short_slice()
        lock_memory()
        self.session = RunSession(scenario, out, "firmware")
        try:
            self.end = self._open_bus()
        except BaseException:
            self.session.close()
            raise
        self.node_faults = NodeFaults(scenario.faults)
        self.node = FirmwareNode(scenario, self.end.bus, noise=options.noise)
        self.sample_every = max(1, round(scenario.drive.encoder_period / scenario.physics_step))
        self.tick = max(scenario.physics_step, 0.001)
        # A host too slow for the physics: each call simulates a bounded span and reads the bus
        # again, so the simulated time lags the wall clock (measured) instead of each call
        # catching up on a longer span than the last, answering ever later.
        self.catch_up = max(1, math.ceil(CATCH_UP / self.node.dt))
        # plant.csv: whole rows only, and a full disk never raised into the drives' loop (they
        # go on).
        self.plant_file = WholeLineFile(out.file(PLANT_TRACE)) if out else None
        self.plant = csv.writer(self.plant_file, lineterminator="\n") if self.plant_file else None
        self.truth: TruthPublisher | None = None
        """The true pose's publisher on ROS 2 (``ros``), from the run's start."""

    def _open_bus(self) -> NodeBus:
        """The drives' end of the bus: hosted here (``serve``) or joined."""
        options, session = self.options, self.session
        serve = options.serve
        if serve is not None and options.datagram:
            end = session.node_bus("firmware", "datagram-host", "", self._now)
            serve(end.bus.channel_info)
            return end
        if serve is None:
            return session.node_bus("firmware", options.interface, options.channel, self._now)
        server = session.acquire(LoopbackServer(), LoopbackServer.close)
        end = session.node_bus("firmware", "virtual", server.channel, self._now)
        serve(server.url)
        return end

    def _now(self) -> float:
        return self.t

    def run(self) -> None:
        """Serve until the end; then plant.csv closed and firmware.json written."""
        out = self.out
        start = time.monotonic() if self.options.start_at is None else self.options.start_at
        if self.plant:
            self.plant.writerow(("t_node", *PLANT_COLUMNS))
        if self.options.ros:
            from mecanum_hil.deploy.ros.truth import TruthPublisher

            self.truth = self.session.acquire(
                TruthPublisher(self.scenario, start), TruthPublisher.close
            )
        try:
            # No automatic collection here either: a full one took 23-36 ms on a quiet host.
            with termination_as_interrupt(), quiet_collector():
                paced_loop(self.tick, start, self._step, collect_every=COLLECT_EVERY)
        finally:
            if self.plant_file is not None:
                self.plant_file.close()
            self.session.close()
            if out is not None:
                write_figures(out.file(FIRMWARE_SUMMARY), self.report().as_dict())

    def _step(self, t: float) -> bool:
        """One tick at node time ``t`` [s]; whether the drives go on."""
        self.t = t
        node = self.node
        if not self.node_faults.firmware_alive(t) and not node.silent:
            node.silence()
        try:
            node.step(t, self.catch_up)
        except can.CanError as exc:  # the interface went down or vanished (ENETDOWN)
            raise BusError(f"{interface_name(self.end.bus)}: {exc}") from exc
        self.behind = max(self.behind, t - node.t)
        if self.truth is not None:
            self.truth.put(t, node.plant.pose)
        plant, ticks = self.plant, node.ticks
        if plant is not None and ticks % self.sample_every < max(1, round(self.tick / node.dt)):
            plant.writerow((repr(t), *map(repr, node.plant_row())))
            if ticks % PLANT_FLUSH == 0:
                self.plant_file.flush()  # type: ignore[union-attr]
        duration = self.options.duration
        return duration is None or t < duration

    def report(self) -> DriveReport:
        return replace(
            firmware_figures(self.node, self.end),
            firmware_stopped_at=self.node_faults.firmware_stopped_at,
            behind_wall_clock_max=round(self.behind, 4),
            ros=None if self.truth is None else self.truth.figures,
        )


def write_figures(path: Path, figures: dict[str, Any]) -> None:
    """A node's figures as JSON; a full disk is said in one line, not raised (the run's summary
    has its own room, and says what it can)."""
    try:
        path.write_text(json.dumps(figures, indent=2) + "\n")
    except OSError as exc:
        path.unlink(missing_ok=True)  # no torn JSON left to mislead a reader
        output_failed(f"{path} not written: {exc.strerror or exc}")


def read_plant(path: Path) -> list[tuple[float, ...]]:
    """(t_node, *PLANT_COLUMNS) rows; a torn last row is skipped."""
    with path.open() as handle:
        rows = list(csv.reader(handle))[1:]
    width = 1 + len(PLANT_COLUMNS)
    return [tuple(float(v) for v in row) for row in rows if len(row) == width]
