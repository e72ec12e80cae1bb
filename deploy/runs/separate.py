"""--processes: controller and firmware simulator as separate OS processes, in real time.

They meet on a python-can-remote server bound to 127.0.0.1 over a private virtual channel; the
launcher logs the bus as a third client, then merges the plant's true pose into the trace.
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from deploy.bus.buses import LoopbackServer, open_bus
from deploy.bus.buslog import CAN_LOG, BusLog
from deploy.bus.faults import SETTLE_AFTER_STOP
from deploy.lifetime import HeldSignals, start_child, uninterrupted
from deploy.pacing import Terminated
from deploy.record.columns import HIL_COLUMNS, NODE_COLUMNS, hil_rows
from deploy.record.outputs import RunDirectory, output_failed, read_trace
from deploy.record.recorder import whole_lines
from deploy.runs.nodes import (
    CONTROLLER_SUMMARY,
    CONTROLLER_TRACE,
    FIRMWARE_SUMMARY,
    PLANT_TRACE,
    read_plant,
    run_controller,
)
from deploy.session import RunSession
from firmware_sim.node import PLANT_COLUMNS
from mecanum import config
from mecanum.errors import ERROR_EXIT_STATUS, MecanumHilError, ReportedError

log = logging.getLogger(__name__)

STARTUP_GRACE = 1.5
"""Seconds between launching the processes and their shared t = 0 (imports take time)."""


def run_processes(
    scenario: config.Scenario,
    config_path: Path,
    out: RunDirectory,
    noise: bool = True,
    duration: float | None = None,
    ros: bool = False,
) -> dict[str, Any]:
    """--processes: the simulated drives and the controller each in a process of its own, on a
    bus served here. ``duration``: the controller's ``--duration`` (the scenario, shortened so,
    is ``scenario``; the drives serve until the run ends them)."""
    # Until the wait below, what is acquired here is not yet in its cleanup's hands: a signal
    # meanwhile is kept, and acts in the wait, as one during the run does.
    held = HeldSignals()
    try:
        server = LoopbackServer()
        bus_log = BusLog(out.file(CAN_LOG))
        start_at = time.monotonic() + STARTUP_GRACE
        logger_bus = open_bus("remote", server.url)
        notifier = can.Notifier(
            logger_bus, [lambda m: bus_log.record(m, time.monotonic() - start_at)]
        )
        firmware, controller = _start_nodes(
            config_path, out, server.url, start_at, noise, duration, ros
        )
    except BaseException:
        held.release()
        raise
    started = time.perf_counter()
    interrupted: KeyboardInterrupt | None = None
    try:
        timeout = STARTUP_GRACE + scenario.duration * 2 + 30
        try:
            held.release()
            controller_code = controller.wait(timeout=timeout)
        except KeyboardInterrupt as exc:
            # The controller is in a process group of its own: it hears of the signal from us,
            # stops the drives over the bus (still served here), writes its files, and ends.
            with uninterrupted():
                interrupted = exc
                forward = signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT
                controller.send_signal(forward)
                controller_code = _wait_out(controller, 30.0)
    except BaseException:
        controller.send_signal(signal.SIGTERM)
        _wait_out(controller, 10.0)
        raise
    finally:
        with uninterrupted():
            died = process_death(firmware, "simulated drives")
            if died is None and controller.poll() is not None and controller.returncode < 0:
                died = process_death(controller, "controller")
            _end_drives(
                scenario, firmware, watchdogs=died is not None and died["process"] == "controller"
            )
            notifier.stop()
            logger_bus.shutdown()
            bus_log.close()
            server.close()
    wall = time.perf_counter() - started
    if interrupted is None and died is None and controller_code not in (0, 1):
        # The controller said why, in its line (a recorder that did not start, a bad frame
        # at start-up: exit 2); its run's record says that it ended there.
        said = ReportedError if controller_code == ERROR_EXIT_STATUS else MecanumHilError
        failure = said(f"the controller process exited with code {controller_code}")
        if not out.file(CONTROLLER_SUMMARY).is_file():
            figures = _not_started(f"error: {failure}")
            pids = {"controller": controller.pid, "firmware": firmware.pid}
            try:
                _merge(scenario, out, wall, pids, bus_log.bits, "processes", None, figures)
            except (OSError, ValueError, KeyError, MecanumHilError) as exc:
                log.error("no summary.json: %s", exc)
        raise failure
    node_figures = None
    if interrupted is not None and not out.file(CONTROLLER_SUMMARY).is_file():
        # Interrupted before the controller ran: its summary says so, not a completed run.
        name = "SIGTERM" if isinstance(interrupted, Terminated) else "SIGINT"
        node_figures = _not_started(f"interrupted by {name}")
    with uninterrupted():
        summary = _merge(
            scenario,
            out,
            wall,
            {"controller": controller.pid, "firmware": firmware.pid},
            bus_log.bits,
            "processes",
            died,
            node_figures,
        )
    if interrupted is not None:
        raise interrupted
    return summary


def _start_nodes(
    config_path: Path,
    out: RunDirectory,
    url: str,
    start_at: float,
    noise: bool,
    duration: float | None = None,
    ros: bool = False,
) -> tuple[subprocess.Popen[Any], subprocess.Popen[Any]]:
    """The simulated drives' and the controller's processes of a --processes run, on the bus
    served at ``url``, their t = 0 at monotonic ``start_at``; ``duration``: the controller's
    --duration; ``ros``: both with --ros."""
    common = ["--interface", "remote", "--channel", url, "--out", str(out.path),
              "--start-at", repr(start_at), *(["--ros"] if ros else [])]  # fmt: skip
    command = [sys.executable, "-m", "deploy"]
    env = {"PYTHONUNBUFFERED": "1"}
    firmware = start_child(
        [*command, "firmware-sim", str(config_path), *common, *([] if noise else ["--no-noise"])],
        env=env,
    )
    shorter = [] if duration is None else ["--duration", repr(duration)]
    controller = start_child(
        [*command, "controller", str(config_path), *common, "--operator-port", "0",
         "--part-of-run", *shorter],
        env=env,
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    return firmware, controller


def _wait_out(process: subprocess.Popen[Any], timeout: float) -> int:
    """The exit status of ``process``, killed if it has not ended within ``timeout`` [s]."""
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


@dataclass(frozen=True)
class DriveLink:
    """How a real-time run's controller reaches the simulated drives' process."""

    mode: str
    """The run's mode in summary.json."""
    interface: str
    """The controller's python-can interface."""
    serve: tuple[str, ...]
    """firmware-sim's options that make it serve the bus."""
    announced: str
    """The start of the line in which the drives' process gives the channel."""


REMOTE_LINK = DriveLink("realtime", "remote", ("--serve",), "bus server on ")
"""The drives host a python-can-remote server on 127.0.0.1."""
DATAGRAM_LINK = DriveLink("realtime", "datagram", ("--serve-datagram",), "datagram bus on ")
"""The drives host a two-node datagram bus on 127.0.0.1 (deploy.bus.datagram): what --realtime
runs on, a fraction of the remote server's CPU per frame in either process."""


def run_realtime(
    scenario: config.Scenario,
    config_path: Path,
    out: RunDirectory,
    noise: bool = True,
    operator_port: int | None = None,
    announce: Callable[[str], None] = print,
    link: DriveLink = DATAGRAM_LINK,
    ros: bool = False,
) -> dict[str, Any]:
    """--realtime: the controller in this process, the simulated drives in one of their own.

    As on a robot, the drives are not in the controller's process: they serve the bus (``link``)
    and the controller joins it. The controller's loop is the only busy thread here (its
    outputs go to the recorder process). An interruption stops the robot, then the outputs
    are merged, then it is raised again.
    """
    start_at = time.monotonic() + STARTUP_GRACE
    command = [sys.executable, "-m", "deploy", "firmware-sim", str(config_path), *link.serve]
    command += ["--out", str(out.path), "--start-at", repr(start_at)]
    command += [] if noise else ["--no-noise"]
    command += ["--ros"] if ros else []
    env = {"PYTHONUNBUFFERED": "1"}
    firmware = start_child(command, env=env, stdout=subprocess.PIPE, text=True)
    started = time.perf_counter()
    interrupted: KeyboardInterrupt | None = None
    failure: Exception | None = None
    figures: dict[str, Any] = {}
    try:
        channel = _announced(firmware, link.announced)
        run_controller(
            scenario,
            link.interface,
            channel,
            out,
            start_at,
            operator_port,
            announce=announce,
            recording=False,
            keep=figures,
            ros=ros,
        )
    except KeyboardInterrupt as exc:
        interrupted = exc  # the controller stopped the robot: merge what was recorded
    except Exception as exc:
        failure = exc  # the drives' process may have died: that is what the run reports
    finally:
        with uninterrupted():
            died = process_death(firmware, "simulated drives")
            _end_drives(scenario, firmware)
    with uninterrupted():
        # Ended before the controller ran (a failure, a signal while the drives' process
        # started): no drive was commanded, nothing to merge, but the run's record says so.
        if not figures and failure is not None:
            _startup_summary(scenario, out, started, firmware, link, died, f"error: {failure}")
            raise failure
        if not figures and interrupted is not None:
            name = "SIGTERM" if isinstance(interrupted, Terminated) else "SIGINT"
            _startup_summary(scenario, out, started, firmware, link, died, f"interrupted by {name}")
            raise interrupted
        try:
            summary = _realtime_summary(scenario, out, started, firmware, link, died, figures)
        except (OSError, ValueError, MecanumHilError) as exc:
            if failure is None:
                raise
            log.error("the outputs were not merged: %s", exc)
            raise failure from None  # what ended the run is what the command says
        if failure is not None and died is None:
            raise failure  # the outputs are complete up to it; the command says what it was
    if interrupted is not None:
        raise interrupted
    return summary


def _realtime_summary(
    scenario: config.Scenario,
    out: RunDirectory,
    started: float,
    firmware: subprocess.Popen[Any],
    link: DriveLink,
    died: dict[str, Any] | None,
    figures: dict[str, Any],
) -> dict[str, Any]:
    wall = time.perf_counter() - started
    if not figures:
        raise MecanumHilError("the controller wrote no figures")
    # The bus as the controller saw it (its can.log): the bits it sent and received.
    return _merge(
        scenario,
        out,
        wall,
        {"controller": os.getpid(), "firmware": firmware.pid},
        figures["bus_bits"],
        link.mode,
        died,
        figures,
    )


def _startup_summary(
    scenario: config.Scenario,
    out: RunDirectory,
    started: float,
    firmware: subprocess.Popen[Any],
    link: DriveLink,
    died: dict[str, Any] | None,
    reason: str,
) -> None:
    """summary.json of a run that ended in its start-up, before any drive was commanded, for
    ``reason`` (a disk that cannot take it is logged: the command reports what ended it)."""
    figures = {**_not_started(reason), "stop_time": 0.0}  # bus_bits 0: nothing was sent
    try:
        _realtime_summary(scenario, out, started, firmware, link, died, figures)
    except (OSError, ValueError, KeyError, MecanumHilError) as exc:
        log.error("no summary.json: %s", exc)


def _not_started(reason: str) -> dict[str, Any]:
    """The controller's figures of a run that ended before it commanded a drive."""
    return {**_dead_controller(np.empty((0, 0))), "stop_reason": reason}


def _dead_controller(rows: np.ndarray) -> dict[str, Any]:
    """What a controller killed before it wrote its figures leaves: its trace alone."""
    simulated = float(rows[-1, NODE_COLUMNS.index("t")]) if rows.size else 0.0
    return {
        "events": [], "stop_reason": None, "stop_time": None, "frames_tx": 0, "frames_rx": 0,
        "simulated": simulated, "bus_bits": 0,
    }  # fmt: skip


def process_death(process: subprocess.Popen[Any], name: str) -> dict[str, Any] | None:
    """What summary.json says of a child that ended before the run asked it to (None: alive):
    which process, its exit status and cause; :func:`_merge` adds when the controller noticed
    (``noticed_at``, its stop_time [s of the run])."""
    code = process.poll()
    if code is None:
        return None
    cause = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
    return {"process": name, "pid": process.pid, "exit_status": code, "cause": cause}


def _end_drives(
    scenario: config.Scenario, firmware: subprocess.Popen[Any], watchdogs: bool = False
) -> None:
    """End the simulated drives' process once the controller is done (SIGTERM, then kill).

    ``watchdogs``: the controller died without a stop: its end waits for their watchdogs."""
    faults = scenario.faults
    if watchdogs or (faults is not None and faults.controller_stop_at is not None):
        # A controller that died: the drives go on until their watchdogs have stopped them.
        time.sleep((scenario.drive.watchdog_timeout or 0.0) + SETTLE_AFTER_STOP)
    firmware.send_signal(signal.SIGTERM)
    try:
        firmware.wait(timeout=10)
    except subprocess.TimeoutExpired:
        firmware.kill()
        firmware.wait()


def _announced(process: subprocess.Popen[str], prefix: str, timeout: float = 30.0) -> str:
    """The channel the drives' process announces on a line starting with ``prefix``."""
    assert process.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stdout], [], [], 0.1)
        if ready:
            line = process.stdout.readline()
            if line.startswith(prefix):
                return line[len(prefix) :].strip()
            if not line:
                break
        if process.poll() is not None:
            break
    try:
        code: int | str | None = process.wait(timeout=1.0)
    except subprocess.TimeoutExpired:
        code = "still running"
    cause = (
        f"killed by {signal.Signals(-code).name}"
        if isinstance(code, int) and code < 0
        else f"exit code {code}"
    )
    raise MecanumHilError(f"the simulated drives did not serve their bus ({cause})")


def _merge(
    scenario: config.Scenario,
    out: RunDirectory,
    wall: float,
    pids: dict[str, int],
    bus_bits: int,
    mode: str,
    died: dict[str, Any] | None = None,
    node_figures: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """trace.csv = the controller's rows + the true pose interpolated at their node times.

    ``node_figures``: the controller's figures when it ran in this process (else its
    controller.json, which a full disk may have kept from being written).

    ``died``: a process of the run that died before its end (:func:`process_death`): the
    stop's reason names it, and summary.json's ``process_died`` says how and when."""
    trace_file = out.file(CONTROLLER_TRACE)
    if whole_lines(trace_file) == 0:  # a recorder that died may have torn its last row
        # The controller died before its recorder wrote the header: no row to merge.
        trace_file.write_text(",".join(NODE_COLUMNS) + "\n", encoding="ascii")
    columns, rows = read_trace(trace_file)
    if columns != NODE_COLUMNS:
        raise MecanumHilError(f"{CONTROLLER_TRACE}: unexpected columns")
    plant_file = out.file(PLANT_TRACE)
    plant = np.array(read_plant(plant_file)) if plant_file.is_file() else np.empty((0, 0))
    if not plant.size:  # the drives' process died before its first sample: the pose unknown
        plant = np.full((1, 1 + len(PLANT_COLUMNS)), np.nan)
    node_file = out.file(CONTROLLER_SUMMARY)
    if node_figures:
        node_summary = node_figures
    elif node_file.is_file():
        node_summary = json.loads(node_file.read_text())
    else:
        node_summary = _dead_controller(rows)
    firmware_file = out.file(FIRMWARE_SUMMARY)
    firmware = json.loads(firmware_file.read_text()) if firmware_file.is_file() else {}
    t_node = rows[:, columns.index("t_node")] if rows.size else np.empty(0)
    merged = hil_rows(rows, plant) if rows.size else np.empty((0, len(HIL_COLUMNS)))
    writer = out.trace_writer(HIL_COLUMNS)
    writer.write_all(merged)
    writer.close()
    if writer.error is not None:
        output_failed(f"cannot write {writer.error}: {writer.lost} rows of the trace lost")
    from controller.supervisor import SwitchEvent
    from deploy.record.telemetry import RECORDING, record_trace

    title = f"HIL run ({mode})"
    events = [SwitchEvent.from_dict(e) for e in node_summary["events"]]
    if died is not None:
        died = {**died, "noticed_at": node_summary["stop_time"]}
        reason = node_summary["stop_reason"]
        node_summary["stop_reason"] = f"process {died['process']} died ({died['cause']})" + (
            f": {reason}" if reason else ""
        )
    stop = (node_summary["stop_reason"], node_summary["stop_time"])
    try:
        record_trace(
            out.file(RECORDING), scenario, HIL_COLUMNS, merged, events, "none", title, stop
        )
    except (RuntimeError, OSError) as exc:  # rerun's file writer on a full disk
        output_failed(f"cannot write {out.file(RECORDING)}: {exc}")
    session = RunSession(scenario, out, mode)
    summary = session.summary(
        merged,
        events,
        node_summary,
        firmware,
        wall=wall,
        pids=pids,
        bus_bits=bus_bits,
        elapsed=float(t_node[-1]) if t_node.size else wall,
    )
    if died is not None:
        summary["process_died"] = died
    if writer.error is not None:
        # The merged trace did not fit: controller.csv and plant.csv keep the run's rows.
        summary["recording_lost"] = {**(summary["recording_lost"] or {}), "trace_rows": writer.lost}
    session.finish(merged, summary, title)
    return summary
