"""One writer for every run's outputs: trace.csv, summary.json (written last), figure.png.

A run directory is finished when it holds ``summary.json``: the summary is written atomically
after everything else, and a stale one is removed when a run starts in the same directory.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import queue
import threading
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import yaml

from mecanum_hil.mecanum.errors import MecanumHilError

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config

TRACE = "trace.csv"
SUMMARY = "summary.json"
FIGURE = "figure.png"
SCENARIO = "scenario.yaml"
RESERVE = ".summary-room"
RESERVE_BYTES = 64 * 1024
"""Room kept for summary.json (a few kilobytes) from a run's start to its end [bytes]."""


def _format(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else str(value)


class OutputError(MecanumHilError):
    """A run's output could not be written (a full disk): the path and the system's reason."""


log = logging.getLogger(__name__)


class _Failures:
    said: str | None = None
    """The output failure this process said, if any."""
    quiet = False
    """A process a run started: its run says what failed."""


def output_failed(text: str, said: bool = False) -> None:
    """An output of this process could not be written (``text``: what, and the system's reason).

    The first is said in one line; the next ones are the same full disk, most often, and are
    logged at debug level only (the summary counts what was lost). ``said``: the caller has
    already said it, in its own words."""
    first = _Failures.said is None
    if first:
        _Failures.said = text
    if not said:
        (log.error if first and not _Failures.quiet else log.debug)("%s", text)


def quiet_output_failures() -> None:
    """This process is part of a run: its output failures are the run's to say."""
    _Failures.quiet = True


def format_row(row: Iterable[float]) -> str:
    """One trace row, a whole line."""
    return ",".join(_format(v) for v in row) + "\n"


class WholeLineFile:
    """A text file that only ever holds whole lines, and that a failing disk never raises from.

    Lines are buffered here and written with ``os.write`` at each flush; a write that fails
    (a full disk: ENOSPC, an I/O error) cuts the file back to the last whole line written,
    records the error and drops everything after it (``lost_lines``). The owner asks
    :attr:`error`: the run, not the file, decides what a failed output means.
    """

    def __init__(self, path: Path, append: bool = False) -> None:
        self.path = path
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
        self._fd: int | None = os.open(path, flags, 0o644)
        self._committed = os.lseek(self._fd, 0, os.SEEK_END)
        self._pending: list[str] = []
        self.error: str | None = None
        """``PATH: the system's reason`` once a write failed (then nothing more is written)."""
        self.lost_lines = 0

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(self, text: str) -> int:
        if self.error is not None:
            self.lost_lines += text.count("\n")
        else:
            self._pending.append(text)
        return len(text)

    def flush(self) -> None:
        if self._fd is None or not self._pending:
            return
        data = "".join(self._pending).encode("ascii", errors="replace")
        self._pending = []
        if self.error is not None:
            return
        end = data.rfind(b"\n") + 1
        if end < len(data):  # a caller's line not yet ended: kept for the next flush
            self._pending.append(data[end:].decode("ascii"))
            data = data[:end]
        view = memoryview(data)
        try:
            while view:
                written = os.write(self._fd, view)
                view = view[written:]
        except OSError as exc:
            self.error = f"{self.path}: {exc.strerror or exc}"
            self.lost_lines += data.count(b"\n")
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._committed)  # the torn batch out: whole lines only
            return
        self._committed += len(data)

    def close(self) -> None:
        """Flush, sync (once, at the end: never on the control path) and close."""
        if self._fd is None:
            return
        self.flush()
        try:
            os.fsync(self._fd)
        except OSError as exc:
            self.error = self.error or f"{self.path}: {exc.strerror or exc}"
        os.close(self._fd)
        self._fd = None


class TraceWriter:
    """Streams rows to a CSV with a header; flushes every ``flush_every`` rows and on close.

    A failing disk leaves the file whole up to its last complete row (:class:`WholeLineFile`):
    ``error`` says which file and why, ``lost`` how many rows were not written."""

    def __init__(self, path: Path, columns: Sequence[str], flush_every: int = 100) -> None:
        self.path = path
        self.columns = tuple(columns)
        self._file = WholeLineFile(path)
        self._file.write(",".join(self.columns) + "\n")
        self._pending = 0
        self._flush_every = flush_every
        self.rows = 0

    @property
    def error(self) -> str | None:
        return self._file.error

    @property
    def lost(self) -> int:
        return self._file.lost_lines

    def write(self, row: Iterable[float]) -> None:
        self._file.write(format_row(row))
        self.rows += 1
        self._pending += 1
        if self._pending >= self._flush_every:
            self.flush()

    def write_all(self, rows: np.ndarray) -> None:
        for row in rows:
            self.write(row)

    def flush(self) -> None:
        """Hand the rows to the OS: they survive the process (not a power cut: see close)."""
        self._file.flush()
        self._pending = 0

    def close(self) -> None:
        self._file.close()


def make_directory(path: Path) -> Path:
    """Create the output directory ``path`` and its parents (there already: kept), or raise a
    one-line OutputError naming it and the system's reason."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{path}: exists and is not a directory") from None
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the directory: {exc.strerror}") from None
    return path


class RunDirectory:
    """The output directory of one run."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def begin(self) -> None:
        """Create the directory and remove a previous run's summary, so it cannot mislead.

        The space summary.json takes is set aside now (:data:`RESERVE`): a disk that the run's
        other files fill still takes the summary of what happened."""
        _Failures.said = None  # a new run: its first failure is said again
        make_directory(self.path)
        try:
            (self.path / SUMMARY).unlink(missing_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.file(SUMMARY)}: cannot remove: {exc.strerror}") from None
        try:
            self.file(RESERVE).write_bytes(b"\0" * RESERVE_BYTES)
        except OSError:
            self.file(RESERVE).unlink(missing_ok=True)  # no room even now: the run will say so

    def file(self, name: str) -> Path:
        return self.path / name

    def write_scenario(self, scenario: config.Scenario) -> Path:
        """The run's scenario, as it runs (shortened, with --ros's reports), in scenario.yaml:
        written once, what a process of the run started reads (none derives it again)."""
        path = self.file(SCENARIO)
        try:
            path.write_text(yaml.safe_dump(scenario.model_dump(mode="json")), encoding="utf-8")
        except OSError as exc:
            path.unlink(missing_ok=True)
            raise OutputError(f"{path}: not written: {exc.strerror or exc}") from None
        return path

    def trace_writer(self, columns: Sequence[str]) -> TraceWriter:
        return TraceWriter(self.file(TRACE), columns)

    def write_summary(self, summary: dict[str, Any]) -> Path:
        """Atomically write summary.json: the mark of a finished (or cleanly stopped) run."""
        target = self.file(SUMMARY)
        temporary = target.with_suffix(".json.tmp")
        self.file(RESERVE).unlink(missing_ok=True)  # its room is the summary's
        try:
            temporary.write_text(
                json.dumps(summary, indent=2, sort_keys=False) + "\n", encoding="utf-8"
            )
            os.replace(temporary, target)
        except OSError as exc:
            temporary.unlink(missing_ok=True)
            raise OutputError(f"{target}: not written: {exc.strerror or exc}") from None
        return target


def read_trace(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """(columns, rows) of a trace.csv."""
    path = Path(path)
    with path.open(encoding="ascii") as handle:
        columns = tuple(handle.readline().strip().split(","))
        if not handle.readline().strip():  # a run stopped before its first period: no rows
            return columns, np.empty((0, len(columns)))
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, rows


class RowSink(Protocol):
    def write(self, row: Sequence[float]) -> None: ...


class BackgroundWriter:
    """Hands rows to sinks (trace, telemetry) from a thread: the control loop only enqueues.

    :meth:`drain` waits until every row queued so far is written; an error in a sink is raised
    there, in the caller's thread.
    """

    _STOP = object()

    def __init__(self, sinks: Sequence[RowSink]) -> None:
        self.sinks = list(sinks)
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="outputs", daemon=True)
        if self.sinks:  # else a thread would wake for every row only to drop it
            self._thread.start()

    def write(self, row: Sequence[float]) -> None:
        if self.sinks:
            self._queue.put(row)

    def _work(self) -> None:
        while True:
            row = self._queue.get()
            if row is self._STOP:
                return
            if self._error is not None:
                continue
            try:
                for sink in self.sinks:
                    sink.write(row)  # type: ignore[arg-type]
            except BaseException as exc:  # re-raised by drain()
                self._error = exc

    def drain(self) -> None:
        if self._thread.is_alive():
            self._queue.put(self._STOP)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            raise error
