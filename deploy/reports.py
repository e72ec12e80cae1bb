"""What each side of a run reports, as records: the controller's (controller.json), the
simulated drives' (firmware.json), a process that died, and the run's summary.json.

Each record's :meth:`as_dict` is its JSON, keys in the order the files have them; the run's
summary orders its keys by ``metrics.RUN_SUMMARY_KEYS`` (a key that does not apply is null).
"""

from __future__ import annotations

import json
import signal
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mecanum_hil.deploy.record.metrics import complete_run_summary


@dataclass(frozen=True)
class ProcessDeath:
    """A process of the run that ended before the run asked it to: which, how and when."""

    process: str
    """'simulated drives', 'controller' or 'recorder'."""
    cause: str
    """'killed by SIGKILL', 'exit status 3', or what the recorder's end said."""
    pid: int | None = None
    """Its process id (None: not a child the run started, the recorder)."""
    exit_status: int | None = None
    noticed_at: float | None = None
    """When the controller noticed [s of the run]: its stop_time, or the period it saw it."""

    @classmethod
    def of(cls, process: subprocess.Popen[Any], name: str) -> ProcessDeath | None:
        """The death of child ``process`` called ``name``, or None while it lives."""
        code = process.poll()
        if code is None:
            return None
        cause = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
        return cls(name, cause, process.pid, code)

    def noticed(self, at: float | None) -> ProcessDeath:
        """This death, noticed by the controller at ``at`` [s]."""
        return ProcessDeath(self.process, self.cause, self.pid, self.exit_status, at)

    def stop_reason(self, reason: str | None) -> str:
        """The run's stop reason once this death is known (the controller's ``reason`` after)."""
        return f"process {self.process} died ({self.cause})" + (f": {reason}" if reason else "")

    def as_dict(self) -> dict[str, Any]:
        if self.pid is None:  # the recorder: no child of the run's own
            return {"process": self.process, "cause": self.cause, "noticed_at": self.noticed_at}
        return {
            "process": self.process, "pid": self.pid, "exit_status": self.exit_status,
            "cause": self.cause, "noticed_at": self.noticed_at,
        }  # fmt: skip


@dataclass(frozen=True)
class DriveReport:
    """What the simulated drives' side counted (firmware.json in a run of processes)."""

    frames_tx: int
    frames_rx: int
    bad_frames: dict[str, int]
    drive_refusals: dict[str, int]
    fault_counts: dict[str, int]
    """The frames the scenario's faults did to the drives' frames (empty without faults)."""
    energy_account: dict[str, Any]
    firmware_stopped_at: float | None = None
    """The injected death of the drives [s] (real time; lockstep's runner counts its own)."""
    behind_wall_clock_max: float | None = None
    """The most the simulated time fell behind the wall clock [s] (real time)."""
    ros: dict[str, Any] | None = None
    """The true pose's publisher's counts on ROS 2 (``--ros``; deploy/ros/truth.py)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames_tx": self.frames_tx, "frames_rx": self.frames_rx,
            "bad_frames": self.bad_frames, "drive_refusals": self.drive_refusals,
            "fault_counts": self.fault_counts, "energy_account": self.energy_account,
            "firmware_stopped_at": self.firmware_stopped_at,
            "behind_wall_clock_max": self.behind_wall_clock_max,
            "ros": self.ros,
        }  # fmt: skip

    @classmethod
    def read(cls, path: Path) -> DriveReport | None:
        """firmware.json as the drives' process wrote it; None where it wrote none."""
        return cls(**json.loads(path.read_text())) if path.is_file() else None


@dataclass(frozen=True)
class ControllerReport:
    """What a real-time controller reports of its run (controller.json)."""

    counts: Mapping[str, Any]
    """What the node counted (``session.controller_figures``: frames, commands, stop...)."""
    node_faults: Mapping[str, float | None]
    """The injected node deaths' figures it can know (``NodeFaults.figures``)."""
    bus_bits: int
    """The bits its bus log counted."""
    recording_lost: dict[str, int]
    """Rows and frames its recorder did not write."""
    wall_time: float
    """[s] from the loop's start to its end."""
    process_died: ProcessDeath | None
    """The recorder, when it died during the run."""
    ros: dict[str, Any] | None
    interrupted: str | None
    """'SIGINT' or 'SIGTERM' when a signal ended the run."""
    realtime_priority: bool
    scheduler_slice: Any
    memory_locked: bool
    timing: Mapping[str, Any]
    """The loop's deadline misses and jitter (``LoopTiming.figures``)."""

    def as_dict(self) -> dict[str, Any]:
        died = None if self.process_died is None else self.process_died.as_dict()
        return {
            **self.counts,
            **self.node_faults,
            "bus_bits": self.bus_bits,
            "recording_lost": self.recording_lost,
            "wall_time": self.wall_time,
            "process_died": died,
            "ros": self.ros,
            "interrupted": self.interrupted,
            "realtime_priority": self.realtime_priority,
            "scheduler_slice": self.scheduler_slice,
            "memory_locked": self.memory_locked,
            **self.timing,
        }


def not_started(
    reason: str | None, simulated: float = 0.0, stop_time: float | None = None
) -> dict[str, Any]:
    """A controller's figures where it commanded no drive (ended in its start-up for
    ``reason``), or where it was killed before it wrote them (``reason`` None: its trace alone
    says how far it came, ``simulated`` [s])."""
    return {
        "events": [], "stop_reason": reason, "stop_time": stop_time, "frames_tx": 0,
        "frames_rx": 0, "simulated": simulated, "bus_bits": 0,
    }  # fmt: skip


@dataclass
class RunSummary:
    """summary.json: the run's figures from both sides (``RunSession.summary``), and what the
    runner adds once it knows it."""

    figures: dict[str, Any]
    """The summary's keys as the session made them (``metrics.RUN_SUMMARY_KEYS``)."""
    process_died: ProcessDeath | None = None
    """A process of the run that died before its end: it replaces the controller's own, and
    the stop's reason names it first."""
    trace_rows_lost: int | None = None
    """Rows of the merged trace a full disk kept out (controller.csv and plant.csv keep them)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Keys a runner adds after the schema's (``adapter`` of a run through the SLCAN adapter)."""

    def as_dict(self) -> dict[str, Any]:
        summary = dict(self.figures)
        if self.process_died is not None:
            summary["process_died"] = self.process_died.as_dict()
            summary["stop_reason"] = self.process_died.stop_reason(summary["stop_reason"])
        if self.trace_rows_lost is not None:
            summary["recording_lost"] = {
                **(summary["recording_lost"] or {}), "trace_rows": self.trace_rows_lost
            }  # fmt: skip
        summary.update(self.extra)
        return complete_run_summary(summary)
