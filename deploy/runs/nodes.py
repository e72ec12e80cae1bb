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
from pathlib import Path
from typing import Any

import can

from controller.drive_bank import interface_name
from controller.node import ControllerNode, NodeState
from deploy.bus.buses import LoopbackServer
from deploy.bus.faults import NodeFaults
from deploy.lifetime import uninterrupted
from deploy.operator import close_channels, serve_channels_until, start_channels
from deploy.pacing import (
    COLLECT_EVERY,
    LoopTiming,
    Terminated,
    default_slice,
    lock_memory,
    paced_loop,
    paced_steps,
    quiet_collector,
    request_short_slice,
    restore_priority,
    termination_as_interrupt,
    use_realtime_priority,
)
from deploy.record.columns import NODE_COLUMNS
from deploy.record.outputs import RunDirectory, WholeLineFile, output_failed, read_trace
from deploy.session import RunSession, controller_figures, firmware_figures
from firmware_sim.node import PLANT_COLUMNS, FirmwareNode
from mecanum import config
from mecanum.errors import BusError, MecanumHilError

log = logging.getLogger(__name__)

PLANT_TRACE = "plant.csv"
CONTROLLER_TRACE = "controller.csv"
CONTROLLER_SUMMARY = "controller.json"
FIRMWARE_SUMMARY = "firmware.json"
PLANT_FLUSH = 500
CATCH_UP = 0.05
"""[s] The most simulated time the real-time drives advance in one call before reading the bus
again."""
"""Every how many drive ticks plant.csv is handed to the OS."""
RECORDER_CHECK = 10
"""Every how many periods the loop looks whether the recorder process lives (one waitpid)."""
NODE_FAULT_KEYS = ("controller_stopped_at", "last_command_at")
"""The node-fault figures a controller process can know by itself."""


def run_controller(
    scenario: config.Scenario,
    interface: str,
    channel: str,
    out: RunDirectory,
    start_at: float | None = None,
    operator_port: int | None = None,
    trace_name: str = CONTROLLER_TRACE,
    announce: Callable[[str], None] = log.info,
    recording: bool = True,
    bus_log: bool = True,
    run_summary: bool = False,
    figures: bool = True,
    keep: dict[str, Any] | None = None,
    ros: bool = False,
) -> dict[str, Any]:
    """The controller node on a real-time loop until the scenario ends, a stop, or a signal.

    ``run_summary``: the controller is the whole run (on a robot): it also writes summary.json
    (the run's schema; the position error of its odometry, the only pose it knows) and, with
    ``figures``, figure.png, as every runner does.

    The loop's thread is the process's only busy thread: the trace, can.log and run.rrd are
    written by the recorder process, and the operator channel is served in the loop's idle
    wait (a bounded number of lines a period). ``recording``: also write run.rrd;
    ``bus_log``: also write can.log (the frames this node sends and receives). ``ros``: a
    ROS 2 process publishes the loop's records and takes requests (--ros; deploy/ros/), its
    requests served in the idle wait as the operator's lines are.
    """
    from deploy.record.recorder import Recorder

    session = RunSession(scenario, out, "controller")
    clock = {"t": 0.0}
    held: dict[str, ControllerNode] = {}
    ros_figures: dict[str, Any] = {}

    def close_recorder(recorder: Recorder) -> None:
        """The recorder's last writes: the switch events and the stop, once the node ran."""
        if "node" in held:
            node = held["node"]
            recorder.close(node.supervisor.events, node.stop_reason, node.tau)
        else:
            recorder.close()

    try:
        recorder = session.acquire(
            Recorder(
                out.path,
                scenario,
                NODE_COLUMNS,
                "controller",
                bus_log=bus_log,
                recording=recording,
                trace_name=trace_name,
            ),
            close_recorder,
        )
        end = session.node_bus(
            "controller",
            interface,
            channel,
            lambda: clock["t"],
            on_send=lambda m: recorder.frame(m, clock["t"], rx=False),
            on_recv=lambda m: recorder.frame(m, clock["t"], rx=True),
        )
        node = held["node"] = ControllerNode(scenario, end.bus)
        channels = session.acquire(
            start_channels(node, scenario.operator, operator_port, threaded=False),
            close_channels,
        )
        bridge = None
        if ros:
            from deploy.ros.bridge import RosBridge
            from deploy.ros.records import RecordMaker

            bridge = session.acquire(
                RosBridge(scenario, node, lockstep=False),
                lambda b: ros_figures.update(b.close()),
            )
            channels = [*channels, bridge.channel]
            records = RecordMaker(node)
    except BaseException:
        session.close()
        raise
    node_faults = NodeFaults(scenario.faults)
    for channel_object in channels:
        if hasattr(channel_object, "url"):
            announce(f"operator channel on {channel_object.url}")
    previous_scheduler = use_realtime_priority(scenario.controller.realtime_priority)
    realtime_priority = previous_scheduler is not None
    # Without SCHED_FIFO, a short fair-scheduler slice lets the loop preempt busy tasks on waking.
    scheduler_slice = None if realtime_priority else request_short_slice()
    memory_locked = lock_memory()
    timing = LoopTiming()
    start = time.monotonic() if start_at is None else start_at
    if bridge is not None:
        bridge.set_start(start)  # ROS stamps: the wall clock's time of node time t
    started = time.perf_counter()
    interrupted: str | None = None

    def idle(deadline: float) -> None:
        serve_channels_until(channels, deadline)

    lost_recorder: dict[str, Any] = {}
    periods = {"n": 0}

    def recorder_lost(t: float) -> bool:
        """Whether the recorder died, and the run stops for it (``recording.on_loss``)."""
        if lost_recorder or recorder.check_alive():
            return False
        lost_recorder.update(process="recorder", cause=recorder.died, noticed_at=t)
        then = "the run stops" if scenario.recording.on_loss == "stop" else "the run goes on"
        text = f"{recorder.died} at t={t:.2f} s: nothing more is recorded, {then}"
        log.error("%s", text)
        output_failed(text, said=True)
        return scenario.recording.on_loss == "stop"

    def step(t: float) -> bool:
        clock["t"] = t
        if not node_faults.controller_alive(t):
            return False  # the injected death of the controller: no stop, the watchdogs act
        row = node.step(t)
        if row is not None:
            recorder.row((*row, t))
        if bridge is not None:
            jitter = timing.jitter
            bridge.put(records.make(t, row, jitter[-1] if jitter else math.nan))
        periods["n"] += 1
        if periods["n"] % RECORDER_CHECK == 0 and not node.ended and recorder_lost(t):
            return False
        return not node.ended

    def stop_for(reason: str, announce: bool = True) -> None:
        """Stop the robot and keep listening until the drives report IDLE (bounded)."""
        with uninterrupted():
            next_step = paced_steps(scenario.period, start, step)
            try:
                row = node.safe_stop(reason, clock["t"], announce)
                if row is not None:
                    recorder.row((*row, clock["t"]))
                while node.state is NodeState.STOPPING:
                    next_step()
            except Exception as exc:  # the error that ended the run is the one reported
                log.info("while waiting for the drives to report IDLE: %s", exc)

    try:
        with termination_as_interrupt(), quiet_collector():
            try:
                paced_loop(scenario.period, start, step, timing, COLLECT_EVERY, idle=idle)
                if lost_recorder:
                    stop_for(f"{lost_recorder['cause']} at t={clock['t']:.2f} s", announce=False)
            except KeyboardInterrupt as exc:
                interrupted = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
                stop_for(f"interrupted by {interrupted}")
            except BaseException as exc:
                stop_for(f"error: {exc}", announce=False)  # the caller reports the error
                raise
    finally:
        with uninterrupted():  # the stop and the outputs are not cut short by a signal
            # The loop is over: what remains (the recorder's last writes, the merge) is no longer
            # real-time work, and a caller's later processes must not inherit SCHED_FIFO.
            restore_priority(previous_scheduler)
            if scheduler_slice is not None:
                default_slice()
            wall = time.perf_counter() - started
            session.close()
            recorded = recorder.figures
            summary = {
                **controller_figures(node, end, channels),
                **node_faults.figures(node.last_command_at, node.stop_time),
                "bus_bits": recorded.get("bits", 0),
                "recording_lost": {
                    "rows": recorded.get("lost_rows", 0),
                    "frames": recorded.get("lost_frames", 0),
                },
                "wall_time": wall,
                "process_died": lost_recorder or None,
                "ros": ros_figures or None,
                "interrupted": interrupted,
                "realtime_priority": realtime_priority,
                "scheduler_slice": scheduler_slice,
                "memory_locked": memory_locked,
                **timing.figures(),
            }
            if keep is not None:
                keep.update(summary)  # the caller's, whether it returns or raises
            write_figures(out.file(CONTROLLER_SUMMARY), summary)
            if run_summary:
                try:
                    _write_run_summary(session, out.file(trace_name), node, summary, figures)
                except (OSError, ValueError, MecanumHilError) as exc:
                    # What ended the run must not be hidden by its summary failing.
                    output_failed(f"summary.json not written: {exc}")
    if interrupted:
        if interrupted == "SIGTERM":
            raise Terminated(interrupted)
        raise KeyboardInterrupt(interrupted)
    return summary


def _write_run_summary(
    session: RunSession,
    trace_path: Path,
    node: ControllerNode,
    figures: dict[str, Any],
    draw: bool = True,
) -> None:
    columns, rows = read_trace(trace_path)
    if columns != NODE_COLUMNS:
        raise MecanumHilError(f"{trace_path.name}: unexpected columns")
    summary = session.summary(
        rows,
        node.supervisor.events,
        figures,
        {},
        wall=figures["wall_time"],
        pids={"controller": os.getpid()},
        bus_bits=figures["bus_bits"],
        columns=NODE_COLUMNS,
    )
    session.finish(rows, summary, "controller", NODE_COLUMNS, figures=draw)


def run_firmware(
    scenario: config.Scenario,
    interface: str,
    channel: str,
    out: RunDirectory | None,
    start_at: float | None = None,
    noise: bool = True,
    duration: float | None = None,
    serve: Callable[[str], None] | None = None,
    datagram: bool = False,
    ros: bool = False,
) -> None:
    """The firmware simulator until SIGTERM/SIGINT (or ``duration`` [s] of node time).

    With ``out``: the plant's true pose (plant.csv) and the node's counts (firmware.json).
    ``serve``: the drives host the bus themselves, a python-can-remote server on 127.0.0.1
    (its URL is handed to ``serve``), as a CAN adapter would be hardware beside the drives;
    with ``datagram``, the two-node datagram bus instead (:mod:`deploy.bus.datagram`).
    ``ros``: the true pose on ROS 2 (sim/true_pose, deploy/ros/truth.py).
    """
    # The simulated drives stand for hardware: in real time they get the controller's priority,
    # first, so that the threads of the bus server they host inherit it.
    if use_realtime_priority(scenario.controller.realtime_priority) is None:
        request_short_slice()
    lock_memory()
    session = RunSession(scenario, out, "firmware")
    clock = {"t": 0.0}
    try:
        if serve is not None and datagram:
            end = session.node_bus("firmware", "datagram-host", "", lambda: clock["t"])
            serve(end.bus.channel_info)
        else:
            if serve is not None:
                server = session.acquire(LoopbackServer(), LoopbackServer.close)
                interface, channel = "virtual", server.channel
            end = session.node_bus("firmware", interface, channel, lambda: clock["t"])
            if serve is not None:
                serve(server.url)
    except BaseException:
        session.close()
        raise
    node_faults = NodeFaults(scenario.faults)
    node = FirmwareNode(scenario, end.bus, noise=noise)
    start = time.monotonic() if start_at is None else start_at
    truth = None
    if ros:
        from deploy.ros.truth import TruthPublisher

        truth = session.acquire(TruthPublisher(scenario, start), TruthPublisher.close)
    # Whole rows only, and a full disk never raised into the drives' loop (they go on).
    plant_file = WholeLineFile(out.file(PLANT_TRACE)) if out else None
    plant = csv.writer(plant_file, lineterminator="\n") if plant_file else None
    if plant:
        plant.writerow(("t_node", *PLANT_COLUMNS))
    sample_every = max(1, round(scenario.drive.encoder_period / scenario.physics_step))
    tick = max(scenario.physics_step, 0.001)
    # A host too slow for the physics: each call simulates a bounded span and reads the bus
    # again, so the simulated time lags the wall clock (measured below) instead of each call
    # catching up on a longer span than the last, answering ever later.
    catch_up = max(1, math.ceil(CATCH_UP / node.dt))
    behind = {"max": 0.0}

    def step(t: float) -> bool:
        clock["t"] = t
        if not node_faults.firmware_alive(t) and not node.silent:
            node.silence()
        try:
            node.step(t, catch_up)
        except can.CanError as exc:  # the interface went down or vanished (ENETDOWN)
            raise BusError(f"{interface_name(end.bus)}: {exc}") from exc
        behind["max"] = max(behind["max"], t - node.t)
        if truth is not None:
            truth.put(t, node.plant.pose)
        if plant is not None and node.ticks % sample_every < max(1, round(tick / node.dt)):
            plant.writerow((repr(t), *map(repr, node.plant_row())))
            if node.ticks % PLANT_FLUSH == 0:
                plant_file.flush()  # type: ignore[union-attr]
        return duration is None or t < duration

    try:
        with termination_as_interrupt():
            paced_loop(tick, start, step)
    finally:
        if plant_file is not None:
            plant_file.close()
        session.close()
        if out is not None:
            figures = {
                **firmware_figures(node, end),
                "firmware_stopped_at": node_faults.firmware_stopped_at,
                "behind_wall_clock_max": round(behind["max"], 4),
                "ros": None if truth is None else truth.figures,
            }
            write_figures(out.file(FIRMWARE_SUMMARY), figures)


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
