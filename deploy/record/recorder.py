"""The recorder: a process of its own that writes a run's trace, bus log and recording.

A real-time control loop must not write files, format log lines or feed rerun: each of those
holds the interpreter lock, and a thread doing it beside the loop can stall the loop whenever
the machine is busy. The loop puts rows and frames into shared-memory rings
(:mod:`deploy.record.rings`); the recorder process takes them in batches every few
milliseconds and does the I/O. A ring that fills is not waited for in real time: the loss is
counted and reported (``recording_lost`` in summary.json).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from mecanum_hil.controller.supervisor import SwitchEvent
from mecanum_hil.deploy.lifetime import (
    group_signals_blocked,
    ignore_group_signals,
    parent_death_signal,
)
from mecanum_hil.deploy.record.rings import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_REMOTE,
    FLAG_RX,
    FRAME_DTYPE,
    SharedRing,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import MecanumHilError

if TYPE_CHECKING:
    from mecanum_hil.deploy.bus.buslog import BusLog
    from mecanum_hil.deploy.record.outputs import TraceWriter
    from mecanum_hil.deploy.record.telemetry import Telemetry

log = logging.getLogger(__name__)

POLL = 0.01
"""How often the recorder takes what the rings hold [s]."""
ROW_SECONDS = 30.0
FRAME_SECONDS = 10.0
"""What the rings hold, in seconds of the run: far more than the recorder ever falls behind."""
STARTUP_POLL = 0.5
"""How often the wait for the recorder's start-up looks whether its process still lives [s]."""


@dataclass(frozen=True)
class RecorderSpec:
    """What the recorder process needs, in picklable form."""

    out: str
    scenario: dict[str, Any]
    columns: tuple[str, ...]
    title: str
    trace_name: str
    rows_ring: str
    frames_ring: str
    row_capacity: int
    frame_capacity: int
    bus_log: bool
    recording: bool
    stream_to: str | None


def _frame_message(record: Any) -> can.Message:
    flags, dlc = int(record["flags"]), int(record["dlc"])
    remote = bool(flags & FLAG_REMOTE)
    return can.Message(
        timestamp=float(record["t"]),
        arbitration_id=int(record["id"]),
        is_extended_id=bool(flags & FLAG_EXTENDED),
        is_remote_frame=remote,
        is_error_frame=bool(flags & FLAG_ERROR),
        is_rx=bool(flags & FLAG_RX),
        dlc=dlc,
        data=None if remote else bytes(record["data"])[:dlc],
    )


WRITE_FAILED = 3
"""The recorder's exit status when one of its files could not be written (a full disk)."""


def _log_frames(bus_log: Any, batch: Any) -> None:
    """Write a batch of the frames ring's records to the bus log, in order."""
    flags = batch["flags"]
    if (flags & FLAG_ERROR).any():  # never on a healthy bus: the Message path, one by one
        for record in batch:
            message = _frame_message(record)
            bus_log.record(message, message.timestamp, rx=message.is_rx)
        return
    bus_log.record_many(
        (t, can_id, bool(f & FLAG_EXTENDED), bool(f & FLAG_REMOTE), bool(f & FLAG_RX), d[:n])
        for t, can_id, f, n, d in zip(
            batch["t"].tolist(), batch["id"].tolist(), flags.tolist(), batch["dlc"].tolist(),
            batch["data"].tolist(), strict=True,
        )
    )  # fmt: skip


RECORDER_NICE = 10
"""How much lower than the run's the recorder's scheduling priority is (nice increment)."""


def _serve(spec: RecorderSpec, conn: Any) -> None:
    """The recorder process: take, write, until the run says it has ended (or vanishes)."""
    # Ctrl-C reaches the whole process group: the run decides when recording ends, not it. The
    # run started this process with both signals blocked: none is lost before they are ignored.
    ignore_group_signals()
    # Until it is ready it has nothing to keep: a run killed meanwhile takes it along at once
    # (its imports take seconds on a busy machine, rerun's half a minute on a slow one).
    parent = multiprocessing.parent_process()
    parent_death_signal(signal.SIGKILL)
    if parent is not None and os.getppid() != parent.pid:
        return  # the run died before the request took effect
    # Background work: on a busy machine the loop and the drives go first, the rings wait.
    os.nice(RECORDER_NICE)
    from mecanum_hil.deploy.bus.buslog import CAN_LOG, BusLog
    from mecanum_hil.deploy.record.outputs import RunDirectory, TraceWriter

    out = RunDirectory(spec.out)
    rows = SharedRing((float, (len(spec.columns),)), spec.row_capacity, spec.rows_ring)
    frames = SharedRing(FRAME_DTYPE, spec.frame_capacity, spec.frames_ring)
    scenario = config.Scenario.model_validate(spec.scenario)
    trace = TraceWriter(out.file(spec.trace_name), spec.columns)
    bus_log = BusLog(out.file(CAN_LOG)) if spec.bus_log else None
    telemetry = None
    if spec.recording:  # rerun's import (25 s in the emulated guest) only where it is used
        from mecanum_hil.deploy.record.telemetry import RECORDING, Telemetry

        telemetry = Telemetry(
            out.file(RECORDING), scenario, spec.columns, title=spec.title, stream_to=spec.stream_to
        )
    try:
        conn.send("ready")
    except OSError:
        return  # the run died while this process started: nothing will come
    # From now on its files are kept whole to the end: the pipe's end tells it the run died.
    parent_death_signal(0)
    recording = _Recording(conn, rows, frames, trace, bus_log, telemetry)
    try:
        recording.until_ended()
    finally:
        recording.close()
        rows.release()
        frames.release()
        with contextlib.suppress(BrokenPipeError, OSError):  # the run may be gone
            conn.send(recording.figures())
    ending = recording.ending
    if ending == ("failed",):
        sys.exit(WRITE_FAILED)


class _Recording:
    """The recorder process's writing, from its rings to its files, until the run's end."""

    def __init__(
        self,
        conn: Any,
        rows: SharedRing,
        frames: SharedRing,
        trace: TraceWriter,
        bus_log: BusLog | None,
        telemetry: Telemetry | None,
    ) -> None:
        self.conn = conn
        self.rows, self.frames = rows, frames
        self.trace, self.bus_log, self.telemetry = trace, bus_log, telemetry
        self.ending: tuple[Any, ...] | None = None
        """What ended it: ("close", events, stop_reason, stop_time), ("vanished",) (the run's
        process died: what arrived is kept), ("failed",) (a file could not be written)."""
        self.failed: str | None = None
        """``PATH: reason`` of the file that could not be written."""

    def until_ended(self) -> None:
        """Take and write until the run says it has ended, vanishes, or a file fails."""
        conn, trace, bus_log, telemetry = self.conn, self.trace, self.bus_log, self.telemetry
        while True:
            try:
                if conn.poll(POLL):
                    self.ending = conn.recv()
            except (EOFError, OSError):
                self.ending = ("vanished",)  # the run's process died: keep what arrived
            batch = self.frames.take()
            if bus_log is not None and len(batch):
                _log_frames(bus_log, batch)
            for row in self.rows.take():
                values = row.tolist()
                trace.write(values)
                if telemetry is not None:
                    telemetry.write(values)
            self.failed = trace.error or (bus_log.error if bus_log is not None else None)
            if self.failed is not None:
                # Its files are whole up to the failure: the run notices this process's end
                # (WRITE_FAILED), reads which file failed and why, and stops, or goes on
                # unrecorded (recording.on_loss). The run says it, in one line.
                self.ending = ("failed",)
            if self.ending is not None:
                return

    def close(self) -> None:
        """Its files closed; run.rrd gets the switch events and the stop the run sent."""
        self.trace.close()
        if self.bus_log is not None:
            self.bus_log.close()
        telemetry, ending = self.telemetry, self.ending
        if telemetry is not None:
            if ending is not None and ending[0] == "close":
                _, events, stop_reason, stop_time = ending
                telemetry.events([SwitchEvent.from_dict(e) for e in events], stop_reason, stop_time)
            telemetry.close()

    def figures(self) -> dict[str, Any]:
        """What it wrote, for the run: can.log's frames and bits, the file that failed."""
        bus_log = self.bus_log
        if bus_log is None:
            return {"frames": 0, "bits": 0, "failed": self.failed}
        return {"frames": bus_log.frames, "bits": bus_log.bits, "failed": self.failed}


def whole_lines(path: Path) -> int:
    """Cut ``path`` after its last complete line (a writer killed mid-line leaves a torn one);
    returns how many lines it keeps (0 if it does not exist)."""
    if not path.is_file():
        return 0
    with path.open("rb+") as handle:
        data = handle.read()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            handle.truncate(end)
    return data.count(b"\n", 0, end)


class Recorder:
    """The run's side of the recorder: puts rows and frames, never waits in real time."""

    def __init__(
        self,
        out: Path,
        scenario: config.Scenario,
        columns: Sequence[str],
        title: str,
        bus_log: bool = True,
        recording: bool = True,
        stream_to: str | None = None,
        wait_for_room: bool = False,
        trace_name: str = "trace.csv",
    ) -> None:
        """``wait_for_room``: lockstep runs wait for the recorder rather than lose a record."""
        rate = scenario.controller.rate_hz
        row_capacity = int(ROW_SECONDS * rate)
        frame_capacity = int(FRAME_SECONDS * (12 * rate + 200))
        self.rows = SharedRing((float, (len(columns),)), row_capacity)
        self.frames = SharedRing(FRAME_DTYPE, frame_capacity)
        self.bits = 0
        self.frame_count = 0
        self._wait = wait_for_room
        spec = RecorderSpec(
            str(out), scenario.model_dump(mode="json"), tuple(columns), title, trace_name,
            self.rows.name, self.frames.name, row_capacity, frame_capacity,
            bus_log, recording, stream_to,
        )  # fmt: skip
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve, args=(spec, child), name="recorder", daemon=True
        )
        with group_signals_blocked():
            self.process.start()
        child.close()
        self._closed = False
        self._files = (out / trace_name, out / "can.log" if bus_log else None)
        self._columns = tuple(columns)
        self.died: str | None = None
        """How the recorder process ended before the run closed it (None: it did not)."""
        self.figures: dict[str, int] = {}
        """What the recorder reported at its close: bits logged, rows and frames lost."""
        try:
            started = self._started()
        except BaseException:
            # A Ctrl-C while it starts: no one will close it, and it ignores SIGTERM (the
            # interpreter's exit would wait for it forever).
            self._abandon()
            raise
        if not started:
            self._abandon()
            raise MecanumHilError(f"the recorder process did not start ({self._exit_text()})")

    def _started(self) -> bool:
        """Wait for the recorder's "ready", as long as its process lives: its imports take what
        the machine's speed makes them take (tens of seconds on a slow computer), so no fixed
        time would be right; a recorder that fails ends its process, and that ends the wait."""
        while self.process.is_alive():
            try:
                if self._conn.poll(STARTUP_POLL):
                    return bool(self._conn.recv() == "ready")
            except (EOFError, OSError):
                return False
        return bool(self._conn.poll(0) and self._conn.recv() == "ready")

    def _exit_text(self) -> str:
        self.process.join(timeout=1)
        code = self.process.exitcode
        return "still running" if code is None else f"exit code {code}"

    def row(self, values: Sequence[float]) -> None:
        if self._wait:
            self.rows.put_waiting(values)
        else:
            self.rows.put(values)

    def frame(self, message: can.Message, timestamp: float, rx: bool) -> None:
        flags = (
            (FLAG_RX if rx else 0)
            | (FLAG_REMOTE if message.is_remote_frame else 0)
            | (FLAG_EXTENDED if message.is_extended_id else 0)
            | (FLAG_ERROR if message.is_error_frame else 0)
        )
        record = (timestamp, message.arbitration_id, flags, message.dlc, bytes(message.data[:8]))
        if self._wait:
            self.frames.put_waiting(record)
        else:
            self.frames.put(record)

    @property
    def lost(self) -> dict[str, int]:
        return {"rows": self.rows.lost, "frames": self.frames.lost}

    def close(
        self,
        events: Sequence[SwitchEvent] = (),
        stop_reason: str | None = None,
        stop_time: float | None = None,
        timeout: float = 120.0,
    ) -> dict[str, int]:
        """Let the recorder write what is left and close its files; returns its figures."""
        if self._closed:
            return self.figures
        self._closed = True
        if self.check_alive():
            lost = self.lost
            figures: dict[str, int] = {}
            try:
                self._conn.send(("close", [e.as_dict() for e in events], stop_reason, stop_time))
                if self._conn.poll(timeout):
                    figures = self._conn.recv()
            except (EOFError, OSError) as exc:
                self.died = f"it ended before the run closed it: {exc}"
            self.process.join(timeout=10)
        if self.died is not None:
            figures, lost = self._salvage()
        self._abandon()
        self.figures = {**figures, "lost_rows": lost["rows"], "lost_frames": lost["frames"]}
        return self.figures

    def check_alive(self) -> bool:
        """Whether the recorder process still runs (one waitpid); records how it died."""
        if self.died is None and not self.process.is_alive():
            code = self.process.exitcode
            if code == WRITE_FAILED:
                cause = f"cannot write {self._failure() or 'its files'}"
            elif code is not None and code < 0:
                cause = f"killed by {signal.Signals(-code).name}"
            else:
                cause = f"exit status {code}"
            self.died = f"the recorder process died ({cause})"
        return self.died is None

    def _failure(self) -> str | None:
        """Which file a recorder that could not write failed on, and why (its last figures)."""
        with contextlib.suppress(EOFError, OSError):
            while self._conn.poll(0):
                message = self._conn.recv()
                if isinstance(message, dict):
                    return message.get("failed")
        return None

    def _salvage(self) -> tuple[dict[str, int], dict[str, int]]:
        """A dead recorder's files: cut to their last whole record, then what the rings still
        hold written here (the stop that followed the loss among it, on the wire in can.log).

        What the recorder had taken from the rings but not yet written is gone with it: the
        records the run put, less the whole records in the files, are the loss."""
        from mecanum_hil.deploy.bus.buslog import BusLog
        from mecanum_hil.deploy.record.outputs import WholeLineFile, format_row

        trace, bus_log = self._files
        header = whole_lines(trace) > 0
        handle = WholeLineFile(trace, append=True)  # a full disk: whole rows, as far as it goes
        if not header:  # it died before its first flush
            handle.write(",".join(self._columns) + "\n")
        for row in self.rows.take():
            handle.write(format_row(row.tolist()))
        handle.close()
        rows = max(0, whole_lines(trace) - 1)  # the header
        frames = bits = 0
        if bus_log is not None:
            whole_lines(bus_log)
            log_file = BusLog(bus_log, append=True)
            for record in self.frames.take():
                message = _frame_message(record)
                log_file.record(message, message.timestamp, rx=message.is_rx)
            log_file.close()
            frames, bits = whole_lines(bus_log), log_file.bits
        lost = {
            "rows": max(0, self.rows.offered - rows),
            "frames": max(0, self.frames.offered - frames) if bus_log is not None else 0,
        }
        return {"frames": frames, "bits": bits}, lost

    def _abandon(self) -> None:
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=5)
        self._conn.close()
        self.rows.release()
        self.frames.release()
