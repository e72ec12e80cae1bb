"""Real-time runs whose nodes are separate OS processes.

--realtime: the controller in this process, the simulated drives in one of their own, which
serves the bus (a datagram bus, or a simulated SLCAN adapter). --processes: the controller and
the simulated drives each in a process of its own, meeting on a python-can-remote server bound
to 127.0.0.1 over a private virtual channel; the launcher logs the bus as a third client.

Either run writes its scenario once (scenario.yaml in its folder), which its processes read,
then merges the plant's true pose into the trace (:func:`merge`).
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from mecanum_hil.deploy.bus.buses import LoopbackServer, open_bus
from mecanum_hil.deploy.bus.buslog import CAN_LOG, BusLog
from mecanum_hil.deploy.bus.faults import SETTLE_AFTER_STOP
from mecanum_hil.deploy.lifetime import HeldSignals, start_child, uninterrupted
from mecanum_hil.deploy.pacing import Terminated, signal_name
from mecanum_hil.deploy.record.columns import HIL_COLUMNS, NODE_COLUMNS, hil_rows
from mecanum_hil.deploy.record.outputs import RunDirectory, output_failed, read_trace
from mecanum_hil.deploy.record.recorder import whole_lines
from mecanum_hil.deploy.reports import DriveReport, ProcessDeath, RunSummary, not_started
from mecanum_hil.deploy.runs.nodes import (
    CONTROLLER_SUMMARY,
    CONTROLLER_TRACE,
    FIRMWARE_SUMMARY,
    PLANT_TRACE,
    ControllerOptions,
    RealtimeController,
    read_plant,
)
from mecanum_hil.deploy.session import RunSession, shutdown_bus
from mecanum_hil.firmware_sim.node import PLANT_COLUMNS
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ERROR_EXIT_STATUS, MecanumHilError, ReportedError

log = logging.getLogger(__name__)

STARTUP_GRACE = 1.5
"""Seconds between launching the processes and their shared t = 0 (imports take time)."""
CHILD_ENV = {"PYTHONUNBUFFERED": "1"}
DEPLOY = [sys.executable, "-m", "mecanum_hil"]
"""The command of a process of the run: this interpreter, the stack's command line."""


class DrivesProcess:
    """The simulated drives' process of a run: started, watched, ended (SIGTERM, then kill)."""

    def __init__(self, scenario: config.Scenario, process: subprocess.Popen[Any]) -> None:
        self.scenario = scenario
        self.process = process
        self.death: ProcessDeath | None = None
        """How it died, if it ended before the run ended it (:meth:`check`)."""
        self._ended = False

    @classmethod
    def start(
        cls, scenario: config.Scenario, arguments: list[str], **options: Any
    ) -> DrivesProcess:
        """``firmware-sim`` with ``arguments``, a child of this run."""
        command = [*DEPLOY, "firmware-sim", *arguments]
        return cls(scenario, start_child(command, env=CHILD_ENV, **options))

    @property
    def pid(self) -> int:
        return self.process.pid

    def check(self) -> ProcessDeath | None:
        """Whether it died before the run ended it (and how)."""
        if self.death is None and not self._ended:
            self.death = ProcessDeath.of(self.process, "simulated drives")
        return self.death

    def end(self, watchdogs: bool = False) -> None:
        """End it once the controller is done; safe to call twice. ``watchdogs``: the
        controller died without a stop: its end waits for their watchdogs."""
        if self._ended:
            return
        self.check()
        self._ended = True
        faults, drive = self.scenario.faults, self.scenario.drive
        if watchdogs or (faults is not None and faults.controller_stop_at is not None):
            # A controller that died: the drives go on until their watchdogs have stopped them.
            time.sleep((drive.watchdog_timeout or 0.0) + SETTLE_AFTER_STOP)
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()

    def announced(self, prefix: str, timeout: float = 30.0) -> str:
        """The channel it announces on a line starting with ``prefix``."""
        process = self.process
        assert process.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ready, _, _ = select.select([process.stdout], [], [], 0.1)
            if ready:
                line = process.stdout.readline()
                if line.startswith(prefix):
                    return str(line[len(prefix) :].strip())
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


@dataclass(frozen=True)
class RunEnd:
    """What a run of separate processes knows once they ended, for :func:`merge`."""

    wall: float
    """[s] from the start of the processes to their end."""
    pids: dict[str, int]
    bus_bits: int
    """The bits the run's bus log counted."""
    died: ProcessDeath | None = None
    """A process of the run that died before its end: the stop's reason names it."""
    controller: Mapping[str, Any] | None = None
    """The controller's figures when it ran in this process (else its controller.json, which
    a full disk may have kept from being written)."""
    summaries: tuple[tuple[str, str], ...] = ()
    """(summary key, file): JSON the drives' process wrote that joins the summary."""


@dataclass(frozen=True)
class ProcessesOptions:
    """A --processes run's options."""

    noise: bool = True
    ros: bool = False
    """Both processes with --ros."""


class ProcessesRun:
    """--processes: the simulated drives and the controller each in a process of its own, on a
    bus served here; both read the scenario from the run's scenario.yaml (``scenario``, as
    --duration may have shortened it)."""

    def __init__(
        self, scenario: config.Scenario, out: RunDirectory, options: ProcessesOptions
    ) -> None:
        self.scenario = scenario
        self.out = out
        self.options = options
        self.session = RunSession(scenario, out, "processes")

    def run(self) -> dict[str, Any]:
        """Both processes to the run's end; returns the run's summary."""
        # Until the wait below, what is acquired here is not yet in its cleanup's hands: a
        # signal meanwhile is kept, and acts in the wait, as one during the run does.
        held = HeldSignals()
        try:
            self._start()
        except BaseException:
            held.release()
            self.session.close()
            raise
        started = time.perf_counter()
        controller = self.controller
        interrupted: KeyboardInterrupt | None = None
        try:
            timeout = STARTUP_GRACE + self.scenario.duration * 2 + 30
            code = _wait_controller(controller, timeout, held)
        except KeyboardInterrupt as exc:
            interrupted, code = exc, controller.returncode
        finally:
            with uninterrupted():
                died = self._end()
        end = RunEnd(
            time.perf_counter() - started,
            {"controller": controller.pid, "firmware": self.drives.pid}, self.bus_log.bits, died,
        )  # fmt: skip
        if interrupted is None and died is None and code not in (0, 1):
            _controller_failed(self.session, end, code)
        if interrupted is not None and not self.out.file(CONTROLLER_SUMMARY).is_file():
            # Interrupted before the controller ran: its summary says so, not a completed run.
            figures = not_started(f"interrupted by {signal_name(interrupted)}")
            end = RunEnd(end.wall, end.pids, end.bus_bits, died, figures)
        with uninterrupted():
            summary = merge(self.session, end)
        if interrupted is not None:
            raise interrupted
        return summary.as_dict()

    def _start(self) -> None:
        """The bus server, its log (a third client), then both processes, t = 0 in common."""
        out, session, options = self.out, self.session, self.options
        scenario_path = out.write_scenario(self.scenario)
        server = session.acquire(LoopbackServer(), LoopbackServer.close)
        bus_log = self.bus_log = session.acquire(BusLog(out.file(CAN_LOG)), BusLog.close)
        start_at = time.monotonic() + STARTUP_GRACE
        logger_bus = session.acquire(open_bus("remote", server.url), shutdown_bus)
        session.acquire(
            can.Notifier(logger_bus, [lambda m: bus_log.record(m, time.monotonic() - start_at)]),
            can.Notifier.stop,
        )
        common = ["--interface", "remote", "--channel", server.url, "--out", str(out.path),
                  "--start-at", repr(start_at), *(["--ros"] if options.ros else [])]  # fmt: skip
        noise = [] if options.noise else ["--no-noise"]
        self.drives = DrivesProcess.start(self.scenario, [str(scenario_path), *common, *noise])
        self.controller = start_child(
            [*DEPLOY, "controller", str(scenario_path), *common, "--operator-port", "0",
             "--part-of-run"],
            env=CHILD_ENV,
            stdout=subprocess.DEVNULL,
        )  # fmt: skip

    def _end(self) -> ProcessDeath | None:
        """The drives ended (after their watchdogs where the controller died), the bus closed;
        the process of the run that died before its end, if one did."""
        controller = self.controller
        died = self.drives.check()
        if died is None and controller.poll() is not None and controller.returncode < 0:
            died = ProcessDeath.of(controller, "controller")
        self.drives.end(watchdogs=died is not None and died.process == "controller")
        self.session.close()
        return died


def run_processes(
    scenario: config.Scenario, out: RunDirectory, options: ProcessesOptions
) -> dict[str, Any]:
    """--processes (:class:`ProcessesRun`); returns the run's summary."""
    return ProcessesRun(scenario, out, options).run()


def _wait_controller(controller: subprocess.Popen[Any], timeout: float, held: HeldSignals) -> int:
    """The controller process's exit status, once ``held`` signals act. A signal here is
    forwarded to it (it is in a process group of its own): it stops the drives over the bus
    (still served here), writes its files, and ends; the signal is raised again then
    (``returncode`` is its status)."""
    try:
        held.release()
        return controller.wait(timeout=timeout)
    except KeyboardInterrupt as exc:
        with uninterrupted():
            forward = signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT
            controller.send_signal(forward)
            _wait_out(controller, 30.0)
        raise
    except BaseException:
        controller.send_signal(signal.SIGTERM)
        _wait_out(controller, 10.0)
        raise


def _controller_failed(session: RunSession, end: RunEnd, code: int) -> None:
    """The controller said why it failed, in its line (a recorder that did not start, a bad
    frame at start-up: exit 2); the run's record says that it ended there, then it is raised."""
    said = ReportedError if code == ERROR_EXIT_STATUS else MecanumHilError
    failure = said(f"the controller process exited with code {code}")
    out = session.out
    assert out is not None
    if not out.file(CONTROLLER_SUMMARY).is_file():
        figures = not_started(f"error: {failure}")
        try:
            merge(session, RunEnd(end.wall, end.pids, end.bus_bits, None, figures))
        except (OSError, ValueError, KeyError, MecanumHilError) as exc:
            log.error("no summary.json: %s", exc)
    raise failure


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
    summaries: tuple[tuple[str, str], ...] = ()
    """(summary key, file): what the drives' side writes beside firmware.json that joins the
    summary (the adapter's counts of a run through the SLCAN adapter)."""


DATAGRAM_LINK = DriveLink("realtime", "datagram", ("--serve-datagram",), "datagram bus on ")
"""The drives host a two-node datagram bus on 127.0.0.1 (deploy.bus.datagram): what --realtime
runs on, a fraction of the remote server's CPU per frame in either process."""


@dataclass(frozen=True)
class RealtimeOptions:
    """A --realtime run's options."""

    noise: bool = True
    operator_port: int | None = None
    """The operator's TCP port (None: the scenario's; 0: any free one)."""
    announce: Callable[[str], None] = print
    """Where the operator channel's address is said."""
    link: DriveLink = DATAGRAM_LINK
    ros: bool = False


class RealtimeRun:
    """--realtime: the controller in this process, the simulated drives in one of their own.

    As on a robot, the drives are not in the controller's process: they serve the bus (the
    options' ``link``) and the controller joins it. The controller's loop is the only busy
    thread here (its outputs go to the recorder process). An interruption stops the robot,
    then the outputs are merged, then it is raised again.
    """

    def __init__(self, scenario: config.Scenario, out: RunDirectory, options: RealtimeOptions):
        self.scenario = scenario
        self.out = out
        self.options = options
        self.session = RunSession(scenario, out, options.link.mode)
        self.controller: RealtimeController | None = None
        """The controller, once its resources are acquired."""
        self.interrupted: KeyboardInterrupt | None = None
        self.failure: Exception | None = None
        """What ended the run early: the drives' process may have died, which the run reports."""

    def run(self) -> dict[str, Any]:
        """Both nodes to the run's end; returns the run's summary."""
        drives = self._start_drives()
        started = time.perf_counter()
        options = self.options
        try:
            channel = drives.announced(options.link.announced)
            self.controller = RealtimeController(
                self.scenario,
                self.out,
                ControllerOptions(
                    options.link.interface, channel, self.start_at, options.operator_port,
                    announce=options.announce, recording=False, ros=options.ros,
                ),
            )  # fmt: skip
            self.controller.run()
        except KeyboardInterrupt as exc:
            self.interrupted = exc  # the controller stopped the robot: merge what was recorded
        except Exception as exc:
            self.failure = exc  # the drives' process may have died: that is what the run reports
        finally:
            with uninterrupted():
                self.session.close()  # the drives' process is ended: the run is over
        with uninterrupted():
            summary = self._summary(started, drives)
        if self.interrupted is not None:
            raise self.interrupted
        return summary.as_dict()

    def _start_drives(self) -> DrivesProcess:
        """The drives' process, serving the bus the link says from ``start_at``."""
        options, out = self.options, self.out
        self.start_at = time.monotonic() + STARTUP_GRACE
        arguments = [str(out.write_scenario(self.scenario)), *options.link.serve]
        arguments += ["--out", str(out.path), "--start-at", repr(self.start_at)]
        arguments += [] if options.noise else ["--no-noise"]
        arguments += ["--ros"] if options.ros else []
        drives = DrivesProcess.start(self.scenario, arguments, stdout=subprocess.PIPE, text=True)
        return self.session.acquire(drives, DrivesProcess.end)

    def _summary(self, started: float, drives: DrivesProcess) -> RunSummary:
        """The merged outputs, or summary.json of a run that ended in its start-up; what ended
        the run early is raised (the outputs are complete up to it)."""
        report = None if self.controller is None else self.controller.report
        failure, died = self.failure, drives.death
        if report is None:
            # Ended before the controller ran (a failure, a signal while the drives' process
            # started): no drive was commanded, nothing to merge, but the run's record says so.
            self._startup_summary(started, drives)
            raise failure or self.interrupted or MecanumHilError("the controller wrote no figures")
        figures = report.as_dict()
        # The bus as the controller saw it (its can.log): the bits it sent and received.
        end = RunEnd(
            time.perf_counter() - started, {"controller": os.getpid(), "firmware": drives.pid},
            report.bus_bits, died, figures, self.options.link.summaries,
        )  # fmt: skip
        try:
            summary = merge(self.session, end)
        except (OSError, ValueError, MecanumHilError) as exc:
            if failure is None:
                raise
            log.error("the outputs were not merged: %s", exc)
            raise failure from None  # what ended the run is what the command says
        if failure is not None and died is None:
            raise failure  # the outputs are complete up to it; the command says what it was
        return summary

    def _startup_summary(self, started: float, drives: DrivesProcess) -> None:
        """summary.json of a run that ended in its start-up, before any drive was commanded
        (a disk that cannot take it is logged: the command reports what ended it)."""
        if self.failure is None and self.interrupted is not None:
            reason = f"interrupted by {signal_name(self.interrupted)}"
        else:
            reason = f"error: {self.failure}"
        figures = not_started(reason, stop_time=0.0)  # bus_bits 0: nothing was sent
        end = RunEnd(
            time.perf_counter() - started, {"controller": os.getpid(), "firmware": drives.pid},
            0, drives.death, figures,
        )  # fmt: skip
        try:
            merge(self.session, end)
        except (OSError, ValueError, KeyError, MecanumHilError) as exc:
            log.error("no summary.json: %s", exc)


def run_realtime(
    scenario: config.Scenario, out: RunDirectory, options: RealtimeOptions
) -> dict[str, Any]:
    """--realtime (:class:`RealtimeRun`); returns the run's summary."""
    return RealtimeRun(scenario, out, options).run()


def merge(session: RunSession, end: RunEnd) -> RunSummary:
    """trace.csv = the controller's rows + the true pose interpolated at their node times;
    then run.rrd, the figures and summary.json, which is returned."""
    from mecanum_hil.controller.supervisor import SwitchEvent
    from mecanum_hil.deploy.record.telemetry import RECORDING, record_trace

    out, scenario = session.out, session.scenario
    assert out is not None
    rows = _controller_rows(out)
    controller = _controller_figures(out, rows, end.controller)
    merged, lost = _write_merged(out, rows)
    title = f"HIL run ({session.mode})"
    events = [SwitchEvent.from_dict(e) for e in controller["events"]]
    died = None if end.died is None else end.died.noticed(controller["stop_time"])
    stop_reason = controller["stop_reason"] if died is None else died.stop_reason(
        controller["stop_reason"]
    )  # fmt: skip
    try:
        record_trace(
            out.file(RECORDING), scenario, HIL_COLUMNS, merged, events, "none", title,
            (stop_reason, controller["stop_time"]),
        )  # fmt: skip
    except (RuntimeError, OSError) as exc:  # rerun's file writer on a full disk
        output_failed(f"cannot write {out.file(RECORDING)}: {exc}")
    t_node = rows[:, NODE_COLUMNS.index("t_node")] if rows.size else np.empty(0)
    summary = session.summary(
        merged, events, controller, DriveReport.read(out.file(FIRMWARE_SUMMARY)),
        wall=end.wall, pids=end.pids, bus_bits=end.bus_bits,
        elapsed=float(t_node[-1]) if t_node.size else end.wall,
    )  # fmt: skip
    summary.process_died = died
    summary.trace_rows_lost = lost
    for key, name in end.summaries:
        path = out.file(name)
        summary.extra[key] = json.loads(path.read_text()) if path.is_file() else None
    session.finish(merged, summary, title)
    return summary


def _controller_rows(out: RunDirectory) -> np.ndarray:
    """The controller's rows (controller.csv; none where it died before its first)."""
    trace_file = out.file(CONTROLLER_TRACE)
    if whole_lines(trace_file) == 0:  # a recorder that died may have torn its last row
        # The controller died before its recorder wrote the header: no row to merge.
        trace_file.write_text(",".join(NODE_COLUMNS) + "\n", encoding="ascii")
    columns, rows = read_trace(trace_file)
    if columns != NODE_COLUMNS:
        raise MecanumHilError(f"{CONTROLLER_TRACE}: unexpected columns")
    return rows


def _controller_figures(
    out: RunDirectory, rows: np.ndarray, given: Mapping[str, Any] | None
) -> Mapping[str, Any]:
    """The controller's figures: ``given`` (it ran in this process), else its
    controller.json, else what a controller killed before it wrote them leaves: its trace."""
    node_file = out.file(CONTROLLER_SUMMARY)
    if given:
        return given
    if node_file.is_file():
        figures: dict[str, Any] = json.loads(node_file.read_text())
        return figures
    simulated = float(rows[-1, NODE_COLUMNS.index("t")]) if rows.size else 0.0
    return not_started(None, simulated)


def _write_merged(out: RunDirectory, rows: np.ndarray) -> tuple[np.ndarray, int | None]:
    """trace.csv of the controller's rows with the plant's pose; the rows it could not write
    (None: all were), said in one line (controller.csv and plant.csv keep them)."""
    plant_file = out.file(PLANT_TRACE)
    plant = np.array(read_plant(plant_file)) if plant_file.is_file() else np.empty((0, 0))
    if not plant.size:  # the drives' process died before its first sample: the pose unknown
        plant = np.full((1, 1 + len(PLANT_COLUMNS)), np.nan)
    merged = hil_rows(rows, plant) if rows.size else np.empty((0, len(HIL_COLUMNS)))
    writer = out.trace_writer(HIL_COLUMNS)
    writer.write_all(merged)
    writer.close()
    if writer.error is None:
        return merged, None
    output_failed(f"cannot write {writer.error}: {writer.lost} rows of the trace lost")
    return merged, writer.lost
