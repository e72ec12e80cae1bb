"""One run's session: what every runner opens, owns, closes and reports, whatever its clock.

A runner decides only how time advances (lockstep, paced real time, one process or several).
What it runs on is the session's:

- each node's bus through one chain: the interface, the tap that feeds the bus log (what
  crosses the wire), then the scenario's faults in front of the node (``faults:`` acts in
  every runner, on the frames that node sends: a dropped frame never reaches the log);
- the resources it acquires (buses, operator channels, writers, the recorder process), released
  in reverse order by one :meth:`RunSession.close`, also when acquiring a later one failed;
- one summary schema (``metrics.RUN_SUMMARY_KEYS``; a key that does not apply is null), built
  from what each side counted: :func:`controller_figures` and :func:`firmware_figures` in the
  process that ran the node, :meth:`RunSession.summary` where the run ends;
- the run's last outputs: figure.png, noise.png and summary.json (:meth:`RunSession.finish`).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import ExitStack
from typing import Any, NamedTuple, TypeVar

import can
import numpy as np

from mecanum_hil.controller.node import SHUTDOWN_KEYS, ControllerNode
from mecanum_hil.controller.supervisor import SwitchEvent
from mecanum_hil.deploy.bus.buses import Tap, TappedBus, open_bus
from mecanum_hil.deploy.bus.faults import wrap as wrap_faults
from mecanum_hil.deploy.lifetime import signals_after
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.record.metrics import realtime_factor, summarize
from mecanum_hil.deploy.record.outputs import FIGURE, RunDirectory, output_failed
from mecanum_hil.deploy.reports import DriveReport, RunSummary
from mecanum_hil.firmware_sim.node import FirmwareNode
from mecanum_hil.mecanum import config

T = TypeVar("T")
log = logging.getLogger(__name__)


class NodeBus(NamedTuple):
    """A node's end of the bus, faults (if any) outermost."""

    bus: can.BusABC

    @property
    def fault_counts(self) -> dict[str, int]:
        """The frames the scenario's faults dropped, delayed, corrupted... (empty without)."""
        return dict(getattr(self.bus, "counts", {}))


def shutdown_bus(bus: can.BusABC) -> None:
    """Shut ``bus`` down; a peer that is gone already (its process died, the socket reset) is
    not an error of the run's end: its websocket's close fails, and the bus is let go."""
    try:
        bus.shutdown()
    except (OSError, can.CanError) as exc:
        log.info("%s: closed with the peer gone (%s)", getattr(bus, "channel_info", "bus"), exc)
        inner: can.BusABC | None = bus
        while inner is not None:  # mark every layer shut down: no second try when collected
            inner._is_shutdown = True
            inner = getattr(inner, "inner", None)


class RunSession:
    """The buses, resources and outputs of one run (or of one node's process in a run)."""

    def __init__(self, scenario: config.Scenario, out: RunDirectory | None, mode: str) -> None:
        self.scenario = scenario
        self.out = out
        self.mode = mode
        self._release = ExitStack()
        self._closed = False

    def acquire(self, resource: T, release: Callable[[T], object]) -> T:
        """Hold ``resource`` until :meth:`close`, which calls ``release(resource)``."""
        self._release.callback(release, resource)
        return resource

    def node_bus(
        self,
        role: str,
        interface: str,
        channel: str,
        clock: Callable[[], float],
        on_send: Tap | None = None,
        on_recv: Tap | None = None,
    ) -> NodeBus:
        """``role`` ('controller' or 'firmware') opens its bus through the one chain.

        ``clock``: the node's time [s], which the faults schedule by; ``on_send``/``on_recv``:
        the bus log's taps on the interface (the frames that crossed the wire).
        """
        with signals_after():  # the bus is the session's before a signal can end the run
            bus = open_bus(interface, channel, bitrate=self.scenario.bus.bitrate)
            if on_send is not None:
                bus = TappedBus(bus, on_send, on_recv)
            faulty = wrap_faults(bus, self.scenario.faults, clock, role)
            self.acquire(faulty, shutdown_bus)
        return NodeBus(faulty)

    def close(self) -> None:
        """Release everything acquired, newest first. Safe to call twice."""
        if not self._closed:
            self._closed = True
            self._release.close()

    def __enter__(self) -> RunSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the summary -------------------------------------------------------------------------
    def summary(
        self,
        trace: np.ndarray,
        events: Iterable[SwitchEvent],
        controller: Mapping[str, Any],
        firmware: DriveReport | None,
        *,
        wall: float,
        pids: dict[str, int],
        bus_bits: int,
        node_faults: dict[str, Any] | None = None,
        elapsed: float | None = None,
        columns: Sequence[str] = HIL_COLUMNS,
    ) -> RunSummary:
        """The run's summary.json from both sides' figures; ``trace``: rows of ``columns``.

        ``controller``: what the controller's side counted (:func:`controller_figures` and
        the runner's own, a :class:`ControllerReport`'s JSON); ``firmware``: the drives' side
        (None: a controller alone, or drives that wrote none).

        The position error is the true pose's where the trace has it (a HIL run), else the
        odometry's (a controller alone on a robot: the error it knows).

        ``node_faults``: the injected node deaths' figures where the runner saw both nodes
        (in-process); otherwise each side's own (controller_stopped_at, firmware_stopped_at).
        ``elapsed``: the node time the bus log covers [s] (default: the trace's last row).
        """
        scenario = self.scenario
        events = list(events)
        if elapsed is None:
            elapsed = float(trace[-1, list(columns).index("t_node")]) if trace.size else 0.0
        drives = firmware or NO_DRIVES
        bad_frames = Counter(controller.get("bad_frames", {})) + Counter(drives.bad_frames)
        figures = {
            "controller": "unified",
            "mode": self.mode,
            **self._trace_figures(trace, events, columns),
            "switches": [event.as_dict() for event in events],
            "faults": self._fault_figures(controller, firmware, node_faults),
            "frames_tx": controller["frames_tx"] + drives.frames_tx,
            "frames_rx": controller["frames_rx"] + drives.frames_rx,
            "bus_load": bus_bits / (elapsed * scenario.bus.bitrate) if elapsed > 0 else 0.0,
            "bad_frames": dict(bad_frames),
            "drive_refusals": None if firmware is None else firmware.drive_refusals,
            "energy_account": None if firmware is None else firmware.energy_account,
            "wall_time": wall,
            "realtime_factor": realtime_factor(controller["simulated"], wall),
            "pids": pids,
            **{key: controller.get(key) for key in CONTROLLER_SUMMARY_KEYS},
        }
        return RunSummary(figures)

    def _trace_figures(
        self, trace: np.ndarray, events: list[SwitchEvent], columns: Sequence[str]
    ) -> dict[str, Any]:
        """The trace's figures (:func:`metrics.summarize`); a run without rows has none."""
        if not trace.size:
            return {"duration": 0.0}
        suffix = "_true" if "x_true" in columns else ""
        return summarize(self.scenario, trace, events, None, columns, suffix)

    def _fault_figures(
        self,
        controller: Mapping[str, Any],
        firmware: DriveReport | None,
        node_faults: dict[str, Any] | None,
    ) -> dict[str, Any] | None:
        """summary.json's ``faults``: what the scenario's faults did on each side's bus, and
        the injected node deaths (None without a faults section)."""
        if self.scenario.faults is None:
            return None
        # Each side wrapped its own bus: the controller's frames go to the drives, and back.
        figures = node_faults or {
            "controller_stopped_at": controller.get("controller_stopped_at"),
            "last_command_at": controller.get("last_command_at"),
            "firmware_stopped_at": None if firmware is None else firmware.firmware_stopped_at,
        }
        to_host = {} if firmware is None else firmware.fault_counts
        return {
            "bus": {"to_drives": controller.get("fault_counts", {}), "to_host": to_host},
            **figures,
        }

    def finish(
        self,
        trace: np.ndarray,
        summary: RunSummary,
        title: str,
        columns: Sequence[str] = HIL_COLUMNS,
        figures: bool = True,
    ) -> None:
        """The run's figures (from its trace) and summary.json, when it has an output folder.

        ``figures``: draw figure.png and noise.png (matplotlib; ``mecanum-hil plot`` draws them
        later from the trace)."""
        out = self.out
        if out is None:
            return
        if trace.size and figures:
            from mecanum_hil.deploy.record.figures import (
                NOISE_FIGURE,
                save_noise_figure,
                save_paper_figure,
            )

            try:
                save_paper_figure(columns, trace, out.file(FIGURE), title)
                save_noise_figure(columns, trace, out.file(NOISE_FIGURE), title)
            except OSError as exc:  # a full disk: the summary matters more than the figures
                output_failed(f"figures not written: {exc}")
                for name in (FIGURE, NOISE_FIGURE):
                    out.file(name).unlink(missing_ok=True)  # no torn image left behind
        out.write_summary(summary.as_dict())


CONTROLLER_SUMMARY_KEYS = (
    "clipped_commands", "shaped_commands", "limited_commands", "limited_share", "min_scale",
    "join", "join_end", "rms_after_join", "limited", "imu", "warnings", "warned_periods",
    "round_trip", "send_retries",
    "foreign_frames",
    "energy_measured",
    "stop_reason", "stop_time", *SHUTDOWN_KEYS, "configuration_retries", "wheel_watch",
    "encoder_disagreement", "encoder_disagreement_window", "operator_refused",
    "error", "deadline_misses", "jitter_ms",
    "realtime_priority", "scheduler_slice", "memory_locked", "recording_lost", "process_died",
    "ros",
)  # fmt: skip
"""What summary.json takes from the controller's side as it is (null where a runner has none:
no deadlines in lockstep, no recorder process)."""


def controller_figures(
    node: ControllerNode, bus: NodeBus, channels: Iterable[object] = ()
) -> dict[str, Any]:
    """What the controller's side counted: its frames, commands, stop and faults, and what its
    operator ``channels`` refused."""
    counters = node.counters
    return {
        "frames_tx": counters.frames_tx,
        "frames_rx": counters.frames_rx,
        "clipped_commands": counters.clipped_commands,
        "shaped_commands": node.limiter.shaped,
        "min_scale": node.limiter.min_scale,
        "join": None
        if node.join is None
        else {"duration": node.join.duration, "distance": math.hypot(*node.join.position)},
        "limited": node.limited_reason,
        "imu": None if node.witness is None else node.witness.figures(),
        "warnings": list(node.warnings),
        "warned_periods": node.warned_periods,
        "round_trip": node.round_trip,
        **node.following.figures(),
        "send_retries": counters.send_retries,
        "bad_frames": dict(counters.bad_frames),
        "foreign_frames": dict(counters.foreign_frames),
        "fault_counts": bus.fault_counts,
        "energy_measured": node.measured_energy,
        "simulated": node.tau,
        "stop_reason": node.stop_reason,
        "stop_time": node.stop_time,
        **node.shutdown_figures(),
        **node.drive_figures(),
        "events": [event.as_dict() for event in node.supervisor.events],
        "operator_refused": sum(getattr(channel, "refused", 0) for channel in channels),
    }


def firmware_figures(node: FirmwareNode, bus: NodeBus) -> DriveReport:
    """What the simulated drives' side counted."""
    return DriveReport(
        frames_tx=node.frames_tx,
        frames_rx=node.frames_rx,
        bad_frames=dict(node.bad_frames),
        drive_refusals=dict(node.refused),
        fault_counts=bus.fault_counts,
        energy_account=node.plant.account(),
    )


NO_DRIVES = DriveReport(0, 0, {}, {}, {}, {})
"""The drives' side of a run that has none (a controller alone) or whose drives wrote none."""
