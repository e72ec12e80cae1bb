"""``mecanum-hil identify``: measure the drives' lag, dead time and ramp over the bus.

The robot stands on the floor with room to move about a metre ahead and behind (the drives
then carry the load they carry when it drives), or on blocks (the wheels free: the drives'
own lag). Every drive is armed in velocity control with the scenario's input mode and driven
through the same excitation (deploy/tools/identification.py), each in its wheel's direction so
that the robot drives straight ahead and back; the commands sent and the speeds the drives
report are fitted, per drive, by the drive model the controller compensates. Whatever happens
(the end, a drive fault, stale encoders, Ctrl-C), every drive is sent zero velocity, then IDLE,
and the node waits for the heartbeats that confirm it.

On the virtual bus the simulated drives run in lockstep beside the node; on SocketCAN or a
remote bus the node runs in real time against whatever drives answer.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import can
import yaml

from mecanum_hil.controller.drive_bank import DriveBank
from mecanum_hil.controller.monitor import fault
from mecanum_hil.controller.shutdown import Shutdown
from mecanum_hil.controller.startup import Startup
from mecanum_hil.deploy.tools.experiment import SimulatedClock, in_lockstep, in_real_time
from mecanum_hil.deploy.tools.identification import (
    FIT_EVALUATIONS,
    DriveEstimate,
    excitation,
    excitation_length,
    fit_drive,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError, SafetyError
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.protocol import Codec, Command

RATE_HZ = 250.0
"""Command and sampling rate of the experiment [Hz]: arrival times are known to 4 ms."""


class Phase(Enum):
    STARTING = "starting"
    EXCITING = "exciting"
    STOPPING = "stopping"
    DONE = "done"


@dataclass
class DriveRecord:
    """One drive's experiment: commands (send time [s], rev/s), speeds (arrival [s], rev/s)."""

    node: int
    wheel: Wheel
    commands: list[tuple[float, float]] = field(default_factory=list)
    samples: list[tuple[float, float]] = field(default_factory=list)


class IdentifyNode:
    """The host end of the experiment; ``step(t)`` each period until it returns False.

    Start-up, the fault checks and the stop are the controller's own (controller/startup.py,
    controller/monitor.py, controller/shutdown.py) on the same drive bank: the configuration is
    read back by SDO before a drive is commanded, and the end brakes, then idles, confirmed.
    """

    def __init__(self, scenario: config.Scenario, bus: can.BusABC, codec: Codec | None = None):
        self.scenario = scenario
        self.bank = DriveBank(scenario, bus, codec)
        robot, drive = scenario.robot, scenario.drive
        self.records = {robot.node_id(w): DriveRecord(robot.node_id(w), w) for w in WHEELS}
        self.signs = {robot.node_id(w): robot.direction(w) for w in WHEELS}
        """Each drive's command sign: every wheel turns forward together."""
        wheel_limit = robot.max_wheel_speed * robot.gear_ratio / (2.0 * math.pi)
        self.amplitude = min(0.3 * drive.vel_limit, 0.5 * wheel_limit)
        """Step height [rev/s at the motor]: well inside the drive's and the robot's limits."""
        self.startup = Startup(self.bank)
        self.shutdown = Shutdown(self.bank)
        self.phase = Phase.STARTING
        self.excite_from = 0.0
        self._sampled: dict[int, float | None] = dict.fromkeys(self.records)

    @property
    def bus(self) -> can.BusABC:
        return self.bank.bus

    @bus.setter
    def bus(self, bus: can.BusABC) -> None:
        self.bank.bus = bus

    @property
    def frames_rx(self) -> int:
        return self.bank.counters.frames_rx

    @property
    def bad_frames(self) -> Counter[str]:
        return self.bank.counters.bad_frames

    @property
    def stop_reason(self) -> str | None:
        return self.shutdown.stop_reason

    @property
    def confirmed_idle(self) -> bool:
        return bool(self.shutdown.figures()["all_idle"])

    # -- the period ----------------------------------------------------------------------
    def step(self, t: float) -> bool:
        bank = self.bank
        bank.drain(t)
        if self.scenario.controller.encoder_polling and self.phase is not Phase.DONE:
            bank.request(Command.GET_ENCODER_ESTIMATES, bank.drives, t)
        phase = self.phase
        if phase is Phase.STARTING:
            if self.startup.step(t):
                self.excite_from = t
                self.phase = Phase.EXCITING
        elif phase is Phase.EXCITING:
            self._record(t)
            reason = fault(bank, t)
            elapsed = t - self.excite_from
            if reason is not None or elapsed >= excitation_length():
                self.stop(reason, t)
                return True
            value = excitation(elapsed, self.amplitude)
            self._send_all(value, t)
            for node, record in self.records.items():
                record.commands.append((t, self.signs[node] * value))
        elif phase is Phase.STOPPING and self.shutdown.step(t):
            self.phase = Phase.DONE
        return self.phase is not Phase.DONE

    def _record(self, t: float) -> None:
        """The speed each drive reported since the last period, at its arrival time."""
        for node, drive in self.bank.drives.items():
            at = drive.encoder_at
            if at is not None and at != self._sampled[node]:
                self._sampled[node] = at
                self.records[node].samples.append((at, drive.velocity))

    def stop(self, reason: str | None, t: float) -> None:
        """The stop: zero velocity until the wheels rest, then IDLE, then its confirmation."""
        if self.phase in (Phase.STOPPING, Phase.DONE):
            return
        self.shutdown.begin(reason, t)
        self.phase = Phase.STOPPING

    def abort(self, reason: str) -> None:
        """Stop at once, no time left to brake: zero velocity and IDLE to every drive."""
        t = self.bank.last_command_at or 0.0
        self.stop(reason, t)
        self.bank.send_idle(self.bank.drives, t)
        self.phase = Phase.DONE

    def _send_all(self, value: float, t: float) -> None:
        """``value`` [rev/s] to every drive in its wheel's direction."""
        encode = self.bank.codec.encode
        for node, sign in self.signs.items():
            signals = {"Input_Vel": sign * value, "Input_Torque_FF": 0.0}
            self.bank.send(encode(Command.SET_INPUT_VEL, node, signals, t))
        self.bank.last_command_at = t

    # -- result ----------------------------------------------------------------------------
    def estimates(
        self, progress: Callable[[str], None] | None = None
    ) -> dict[Wheel, DriveEstimate]:
        """The fit of each drive's experiment (after a complete run); ``progress`` is told
        before each fit (one takes seconds here, a minute or more on a slow computer)."""
        fitted = {}
        for i, record in enumerate(self.records.values(), 1):
            if progress is not None:
                progress(
                    f"fitting {record.wheel.key} ({i} of {len(self.records)}): "
                    f"{len(record.commands)} commands, {len(record.samples)} speeds"
                )
            fitted[record.wheel] = fit_drive(record.commands, record.samples)
        return fitted


@dataclass
class Identification:
    estimates: dict[Wheel, DriveEstimate]
    confirmed_idle: bool
    stop_reason: str | None

    @property
    def unconverged(self) -> list[Wheel]:
        """The wheels whose fit ran out of steps: their values are not to be used."""
        return [wheel for wheel, e in self.estimates.items() if not e.converged]

    def controller_values(self) -> dict[str, Any]:
        """The ``controller`` keys to use: the mean over the wheels (ramp: the slowest)."""
        values = list(self.estimates.values())
        ramps = [e.ramp for e in values if e.ramp is not None]
        return {
            "drive_lag": round(sum(e.lag for e in values) / len(values), 4),
            "dead_time": round(sum(e.dead_time for e in values) / len(values), 4),
            "ramp_rate": round(min(ramps), 1) if len(ramps) == len(values) else None,
        }


def identify(
    scenario: config.Scenario,
    interface: str | None = None,
    channel: str | None = None,
    tap: Callable[[can.BusABC], can.BusABC] | None = None,
    firmware_setup: Callable[[Any], None] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Run the experiment on the configured bus; ``tap`` wraps the host's bus (a log);
    ``progress`` is told what the fit is doing."""
    from mecanum_hil.deploy.bus.buses import open_bus, unique_channel

    interface = interface or scenario.bus.interface
    lockstep = interface == "virtual"
    if channel is None:
        channel = unique_channel() if lockstep else scenario.bus.channel
    host_bus = open_bus(interface, channel)
    bus = tap(host_bus) if tap is not None else host_bus
    node = IdentifyNode(scenario, bus)
    try:
        if lockstep:
            _lockstep(scenario, node, channel, firmware_setup)
        else:
            in_real_time(node, 1.0 / RATE_HZ)
    except BaseException as exc:
        node.abort(f"error: {exc}")
        raise
    finally:
        node.bus.shutdown()  # the fault wrapper, when there is one, shuts the bus it wraps
    if node.stop_reason is not None:
        raise SafetyError(f"identify stopped: {node.stop_reason}")
    return Identification(node.estimates(progress), node.confirmed_idle, node.stop_reason)


def _lockstep(
    scenario: config.Scenario,
    node: IdentifyNode,
    channel: str,
    firmware_setup: Callable[[Any], None] | None,
) -> None:
    from mecanum_hil.deploy.bus.buses import open_bus
    from mecanum_hil.deploy.bus.faults import wrap as wrap_faults
    from mecanum_hil.firmware_sim.node import FirmwareNode

    clock = SimulatedClock()
    faults = scenario.faults
    node.bus = wrap_faults(node.bus, faults, clock, "controller")
    firmware_bus = wrap_faults(open_bus("virtual", channel), faults, clock, "firmware")
    firmware = FirmwareNode(scenario, firmware_bus, noise=False)
    if firmware_setup is not None:
        firmware_setup(firmware)
    in_lockstep(node, firmware, firmware_bus, 1.0 / RATE_HZ, clock)


def format_estimates(result: Identification, scenario: config.Scenario) -> str:
    """The table of per-wheel estimates and the controller values to use."""
    lines = ["wheel  node  lag [ms]  dead time [ms]  ramp [rev/s^2]  fit rms [rev/s]"]
    for wheel, estimate in result.estimates.items():
        ramp = "none" if estimate.ramp is None else f"{estimate.ramp:.1f}"
        lines.append(
            f"{wheel.key:<5}  {scenario.robot.node_id(wheel):>4}  {1000 * estimate.lag:8.2f}  "
            f"{1000 * estimate.dead_time:14.2f}  {ramp:>14}  {estimate.residual:15.4f}"
            + ("" if estimate.converged else "  (did not converge)")
        )
    values = result.controller_values()
    lines.append("controller: " + flow_mapping(values))
    if result.unconverged:
        names = ", ".join(w.key for w in result.unconverged)
        lines.append(
            f"WARNING: the fit of {names} did not converge in {FIT_EVALUATIONS} steps: these "
            "values are not to be used (run identify again on a quieter computer, or on blocks)"
        )
    lines.append(
        "drives at zero velocity and IDLE (confirmed by heartbeat)"
        if result.confirmed_idle
        else "WARNING: the drives did not confirm IDLE: check them before going on"
    )
    return "\n".join(lines)


def flow_mapping(values: dict[str, Any]) -> str:
    return yaml.safe_dump(values, default_flow_style=True, sort_keys=False, width=1 << 16).strip()


_CONTROLLER_LINE = re.compile(r"^controller:(.*)$")


def write_controller(path: Path, values: dict[str, Any]) -> None:
    """Set ``values`` under ``controller`` in the scenario file, keeping every other line."""
    text = path.read_text(encoding="utf-8")
    data = yaml.safe_load(text) or {}
    current = data.get("controller") or {}
    if not isinstance(current, dict):
        raise ConfigError(f"{path.name}: controller is not a mapping")
    merged = {**current, **values}
    lines = text.splitlines()
    new_line = "controller: " + flow_mapping(merged)
    start = next((i for i, line in enumerate(lines) if _CONTROLLER_LINE.match(line)), None)
    if start is None:
        lines.append(new_line)
    else:
        end = start + 1
        if not _CONTROLLER_LINE.match(lines[start]).group(1).strip():  # type: ignore[union-attr]
            while end < len(lines) and (lines[end].startswith((" ", "\t")) or not lines[end]):
                end += 1
        lines[start:end] = [new_line]
    updated = "\n".join(lines) + "\n"
    config.validate(yaml.safe_load(updated), path.name)
    path.write_text(updated, encoding="utf-8")
