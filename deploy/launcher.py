"""Runs of the nodes: lockstep simulated time, real time in one process, or separate processes.

In lockstep the launcher owns the clock and steps firmware then controller every period over
python-can's virtual bus: deterministic for a seed and as fast as the CPU allows. In real time
each node is paced by ``time.monotonic()``; the node code is the same in both.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

import can
import numpy as np

from controller.node import RECORD_COLUMNS, ControllerNode, NodeState
from deploy.buses import TappedBus, open_bus, unique_channel
from deploy.buslog import CAN_LOG, BusLog
from deploy.faults import DriveSnapshot, NodeFaults
from deploy.faults import wrap as wrap_faults
from deploy.metrics import summarize
from deploy.outputs import BackgroundWriter, RunDirectory, TraceWriter
from firmware_sim.node import FirmwareNode
from mecanum import config

log = logging.getLogger(__name__)

TRUTH_COLUMNS = ("x_true", "y_true", "theta_true")
NODE_COLUMNS: tuple[str, ...] = (*RECORD_COLUMNS, "t_node")
"""A controller's own trace: its record and the node time [s] of each row."""
NOISE_COLUMNS = ("n1", "n2", "n3")
"""The actuation noise the simulated drives add to u (units of u; zero without noise)."""
PLANT_COLUMNS: tuple[str, ...] = (*TRUTH_COLUMNS, *NOISE_COLUMNS)
HIL_COLUMNS: tuple[str, ...] = (*NODE_COLUMNS, *PLANT_COLUMNS)


REALTIME_SWITCH_INTERVAL = 0.0005
"""GIL switch interval during real-time runs [s]."""
COLLECT_EVERY = 0.1
"""How often a real-time loop collects its young garbage [s]: often enough that one pass stays
far below a 1 kHz period (at 1 s a pass took 0.4 ms)."""


SchedulerState = tuple[int, int]


def use_realtime_priority(priority: int | None) -> SchedulerState | None:
    """Put the calling thread (and the threads it starts later) under SCHED_FIFO.

    Threads inherit the policy of their creator, so calling this before a run starts its threads
    keeps a busy lower-priority process from descheduling whichever thread holds the GIL.
    Returns the previous (policy, priority) for :func:`restore_priority`, or None if not applied.
    """
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return None
    previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        log.warning("controller.realtime_priority %d not applied: %s", priority, exc)
        return None
    return previous


def restore_priority(previous: SchedulerState | None) -> None:
    if previous is not None:
        os.sched_setscheduler(0, previous[0], os.sched_param(previous[1]))


class Terminated(KeyboardInterrupt):
    """SIGTERM, delivered like Ctrl-C so that the same clean-up runs."""


@contextmanager
def termination_as_interrupt() -> Iterator[None]:
    """While active, SIGTERM raises :class:`Terminated` in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_terminated(signum: int, frame: FrameType | None) -> None:
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass
class LoopTiming:
    """Real-time pacing figures of the controller loop [s]."""

    jitter: list[float] = field(default_factory=list)
    deadline_misses: int = 0

    def figures(self) -> dict[str, Any]:
        if not self.jitter:
            return {"deadline_misses": self.deadline_misses}
        values = np.abs(np.array(self.jitter)) * 1000.0
        return {
            "deadline_misses": self.deadline_misses,
            "jitter_ms": {
                "p50": float(np.percentile(values, 50)),
                "p99": float(np.percentile(values, 99)),
                "max": float(values.max()),
            },
        }


def paced_loop(
    period: float,
    start: float,
    step: Callable[[float], bool],
    timing: LoopTiming | None = None,
    collect_every: float | None = None,
    phase: float = 0.0,
) -> int:
    """Call ``step(t)`` every ``period`` [s] from monotonic ``start`` until it returns False.

    Deadlines are absolute (no drift), at ``start + phase + k * period``; t is counted from
    ``start``. A step that ends after the next deadline is a miss. With ``collect_every`` [s],
    young garbage is collected that often, in a period's slack. Returns the number of steps.
    """
    gc_every = max(1, round(collect_every / period)) if collect_every else 0
    k = 0
    while True:
        deadline = start + phase + k * period
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now = time.monotonic()
        if timing is not None:
            timing.jitter.append(now - deadline)
        if not step(now - start):
            return k + 1
        finished = time.monotonic()
        if timing is not None and finished > deadline + period:
            timing.deadline_misses += 1
        if gc_every and k % gc_every == 0 and deadline + period - finished > 0.5 * period:
            gc.collect(1)  # the young generations, in the slack of a period
        k += 1


@contextmanager
def quiet_collector() -> Iterator[None]:
    """No automatic garbage collection inside a real-time loop (a full pass takes milliseconds).

    What exists is frozen out of the collector; the loop collects young generations itself when
    a period has slack (see :func:`paced_loop`); a full collection runs at the end.
    """
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
        gc.collect()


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
        realtime_priority: int | None = None,
    ) -> None:
        from deploy.operator import start_channels

        self._previous_scheduler = use_realtime_priority(realtime_priority)
        self.realtime_priority = self._previous_scheduler is not None
        self.scenario = scenario
        self.out = out
        self.channel = channel or unique_channel()
        self.clock = 0.0
        self.bus_log = BusLog(out.file(CAN_LOG)) if out else None
        faults = scenario.faults
        clock = self._now
        self.firmware_bus = wrap_faults(self._bus(to_host=True), faults, clock, "firmware")
        self.controller_bus = wrap_faults(self._bus(to_host=False), faults, clock, "controller")
        self.node_faults = NodeFaults(faults)
        self.firmware = FirmwareNode(scenario, self.firmware_bus, noise=noise)
        self.controller = ControllerNode(scenario, self.controller_bus)
        self.trace: TraceWriter | None = out.trace_writer(HIL_COLUMNS) if out else None
        self.telemetry = None
        if out is not None:
            from deploy.telemetry import RECORDING, Telemetry

            self.telemetry = Telemetry(
                out.file(RECORDING), scenario, HIL_COLUMNS, viewer, "HIL run"
            )
        sinks = [sink for sink in (self.trace, self.telemetry) if sink is not None]
        self.writer = BackgroundWriter(sinks)
        self.rows: list[tuple[float, ...]] = []
        self.timing = LoopTiming()
        self.steps = 0
        self.wall_time = 0.0
        self.mode = "lockstep"
        self.error: str | None = None
        self.channels = (
            start_channels(self.controller, scenario.operator, operator_port) if operator else []
        )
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
        return (
            self.controller.state is NodeState.STOPPED
            or self.controller.tau >= self.scenario.duration - 1e-9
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

    def run(
        self, realtime: bool = False, progress: Callable[[float], None] | None = None
    ) -> dict[str, Any]:
        """Run to the end of the scenario (or a stop); returns the summary."""
        started = time.perf_counter()
        self.mode = "realtime" if realtime else "lockstep"
        try:
            with termination_as_interrupt():
                if realtime:
                    self._run_realtime(progress)
                else:
                    while not self.finished:
                        self.step()
                        if progress is not None and self.steps % 50 == 0:
                            progress(self.controller.tau)
        except KeyboardInterrupt as exc:
            name = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
            self.controller.safe_stop(f"interrupted by {name}", self.clock)
            raise
        except BaseException as exc:
            self.controller.safe_stop(f"error: {exc}", self.clock)
            self.error = str(exc)
            raise
        finally:
            # Whatever ended the run, its outputs are flushed and complete up to this moment.
            self.wall_time = time.perf_counter() - started
            summary = self.close()
        return summary

    def _run_realtime(self, progress: Callable[[float], None] | None) -> None:
        stop = threading.Event()
        start = time.monotonic()
        # Python hands the GIL over every 5 ms by default: a busy thread (the operator channel
        # under a flood) could hold the control loop that long. 0.5 ms bounds the wait.
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(REALTIME_SWITCH_INTERVAL)

        def firmware_step(t: float) -> bool:
            self._step_firmware(t)
            return not stop.is_set()

        def controller_step(t: float) -> bool:
            self.clock = t
            self._step_controller(t)
            self.steps += 1
            if progress is not None and self.steps % 50 == 0:
                progress(self.controller.tau)
            return not self.finished

        tick = max(self.scenario.drive.physics_step, 0.001)
        # The simulated drives tick half a tick after the controller's deadlines: woken at the
        # same instant, the two threads would queue for the interpreter every period.
        worker = threading.Thread(
            target=paced_loop,
            args=(tick, start, firmware_step),
            kwargs={"phase": tick / 2},
            name="firmware",
            daemon=True,
        )
        worker.start()
        try:
            with quiet_collector():
                paced_loop(self.scenario.period, start, controller_step, self.timing, COLLECT_EVERY)
        finally:
            stop.set()
            worker.join(timeout=1.0)
            sys.setswitchinterval(previous_interval)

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
                "wall_time": self.wall_time,
                "realtime_factor": simulated / self.wall_time if self.wall_time > 0 else math.inf,
                "stop_reason": self.controller.stop_reason,
                "stop_time": self.controller.stop_time,
                "error": self.error,
                "pids": {"controller": os.getpid(), "firmware": os.getpid()},
                "operator_refused": sum(getattr(c, "refused", 0) for c in self.channels),
                **self.timing.figures(),
                "realtime_priority": self.realtime_priority,
            }
        )
        return summary

    def close(self) -> dict[str, Any]:
        """Flush and close every output; write summary.json. Safe to call twice."""
        if self._closed:
            return self.summary()
        self._closed = True
        from deploy.operator import close_channels

        close_channels(self.channels)
        self.writer.drain()
        restore_priority(self._previous_scheduler)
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
                from deploy.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure
                from deploy.outputs import FIGURE

                rows = np.array(self.rows)
                save_paper_figure(HIL_COLUMNS, rows, self.out.file(FIGURE), "HIL run")
                save_noise_figure(HIL_COLUMNS, rows, self.out.file(NOISE_FIGURE), "HIL run")
            self.out.write_summary(summary)
        return summary
