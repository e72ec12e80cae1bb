"""``mecanum-hil identify --energy``: the robot's losses from what its drives report.

The experiment (``identification`` keys): first, unless ``stand`` is false, the wheels spin free
(the robot on a stand; the simulated one ``plant.on_blocks``) forward and back at each speed;
then, on the floor, the robot drives forward, sideways, diagonally and spins in place at each
speed, each leg followed by its reverse, which brings it back to where it stood. Every leg
commands the wheel speeds of its twist (the inverse kinematics: no feedback of the pose), holds
them through the drives' ramp and ``settle``, and measures ``window`` of steady motion: the
mean of every Get_Powers the drives send (asked by RTR when they send none of their own) and of
the encoders' speeds. The legs' mechanical power is fitted by the loss model
(deploy/tools/losses.py). Start-up, the fault checks and the stop are the controller's own
(controller/startup.py, monitor.py, shutdown.py): whatever happens every drive ends at zero and
IDLE, confirmed by its heartbeat.
"""

from __future__ import annotations

import math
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
from mecanum_hil.deploy.tools.experiment import in_lockstep, in_real_time
from mecanum_hil.deploy.tools.losses import (
    Leg,
    LossFit,
    fit,
    kinetic_energy,
    proxy,
    roller_keys,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError, ProtocolError, SafetyError
from mecanum_hil.mecanum.kinematics import WHEELS, inverse
from mecanum_hil.mecanum.protocol import Codec, Command

REST = 0.3
"""[s] at zero after the drives' ramp down, before the next leg."""
RAMP_MARGIN = 0.05
"""[s] added to the drives' ramp time to a leg's speed."""
POLL_PERIOD = 0.05
"""[s] between the RTRs for Get_Powers to drives that send none cyclically."""
MOTIONS: dict[str, tuple[float, float, float]] = {
    "forward": (1.0, 0.0, 0.0),
    "sideways": (0.0, 1.0, 0.0),
    "diagonal": (math.sqrt(0.5), math.sqrt(0.5), 0.0),
    "spin": (0.0, 0.0, 1.0),
}
"""Each motion's twist per m/s: (u, v) [m/s], and the spin's yaw rate in rim speed / k."""


@dataclass(frozen=True)
class PlannedLeg:
    motion: str
    speed: float
    """[m/s], signed."""
    twist: tuple[float, float, float]
    """(u [m/s], v [m/s], w [rad/s])."""
    motor: tuple[float, float, float, float]
    """The drives' commands [rev/s], wheel order."""
    window: tuple[float, float]
    """[s] from the leg's start."""
    length: float
    """[s] to the next leg's start."""


def plan(scenario: config.Scenario, on_stand: bool) -> list[PlannedLeg]:
    """The legs of one phase, each speed's legs and their reverses; ConfigError when a leg
    would leave the area or ask more than the robot's wheel speed limit."""
    robot, drive, spec = scenario.robot, scenario.drive, scenario.identification
    legs = []
    motions = {"stand": MOTIONS["forward"]} if on_stand else MOTIONS
    for speed in spec.speeds:
        for motion, (du, dv, dw) in motions.items():
            for sign in (1.0, -1.0):
                v = sign * speed
                twist = (du * v, dv * v, dw * v / robot.geometry.k)
                wheels = inverse(robot.geometry, *twist)
                if max(abs(om) for om in wheels) > robot.max_wheel_speed:
                    raise ConfigError(
                        f"identification.speeds: {motion} at {speed:g} m/s turns the wheels "
                        f"faster than robot.max_wheel_speed {robot.max_wheel_speed} rad/s"
                    )
                motor = tuple(
                    robot.direction(w) * om * robot.gear_ratio / (2.0 * math.pi)
                    for w, om in zip(WHEELS, wheels, strict=True)
                )
                ramp = 0.0
                if drive.input_mode == "vel_ramp":
                    ramp = max(abs(m) for m in motor) / drive.vel_ramp_rate
                ramp += RAMP_MARGIN
                start = ramp + spec.settle
                moving = start + spec.window
                if not on_stand:
                    _inside(spec, motion, speed, twist, moving)
                commands = (motor[0], motor[1], motor[2], motor[3])
                window = (start, moving)
                legs.append(PlannedLeg(motion, v, twist, commands, window, moving + ramp + REST))
    return legs


def _inside(
    spec: config.Identification,
    motion: str,
    speed: float,
    twist: tuple[float, float, float],
    moving: float,
) -> None:
    """The leg's excursion (its speed over its ramp, settle and window) within the area."""
    sides = ((twist[0], spec.area[0] / 2, "length"), (twist[1], spec.area[1] / 2, "width"))
    for along, half, side in sides:
        reach = abs(along) * moving
        if reach > half + 1e-9:
            raise ConfigError(
                f"identification.area: {motion} at {speed:g} m/s goes {reach:.2f} m from where "
                f"the robot stands, more than half the area's {side} ({half:.2f} m): enlarge "
                "the area, or lower the speeds, settle or window"
            )


class Phase(Enum):
    STARTING = "starting"
    MOVING = "moving"
    STOPPING = "stopping"
    DONE = "done"


@dataclass
class _Window:
    """What a leg's window collects."""

    sums: list[float] = field(default_factory=lambda: [0.0] * 4)
    """The encoders' speeds summed over the periods [rev/s], wheel order."""
    periods: int = 0
    first: tuple[float, float] | None = None
    """(time [s], kinetic energy [J]) at the first period."""
    last: tuple[float, float] = (0.0, 0.0)
    powers: dict[int, list[tuple[float, float]]] = field(default_factory=dict)


class EnergyNode:
    """The host end of one phase; ``step(t)`` each period until it returns False."""

    def __init__(
        self,
        scenario: config.Scenario,
        bus: can.BusABC,
        on_stand: bool,
        codec: Codec | None = None,
    ) -> None:
        from mecanum_hil.deploy.bus.buses import TappedBus

        self.scenario = scenario
        self.on_stand = on_stand
        self.legs = plan(scenario, on_stand)
        self.bank = DriveBank(scenario, TappedBus(bus, lambda m: None, self._received), codec)
        self.nodes = [scenario.robot.node_id(w) for w in WHEELS]
        self.poll = scenario.drive.powers_period <= 0.0
        self.startup = Startup(self.bank)
        self.shutdown = Shutdown(self.bank)
        self.phase = Phase.STARTING
        self.moving_from = 0.0
        self.results: list[Leg] = []
        self._leg = 0
        self._leg_from = 0.0
        self._window: _Window | None = None
        self._polled_at = -math.inf
        self._now = 0.0

    @property
    def duration(self) -> float:
        """[s] of the legs, start-up and stop not counted."""
        return sum(leg.length for leg in self.legs)

    @property
    def stop_reason(self) -> str | None:
        return self.shutdown.stop_reason

    @property
    def confirmed_idle(self) -> bool:
        return bool(self.shutdown.figures()["all_idle"])

    def _received(self, message: can.Message) -> None:
        """A Get_Powers inside a window: kept (its arrival is this period's time)."""
        window = self._window
        if window is None:
            return
        try:
            frame = self.bank.codec.decode(message)
        except ProtocolError:
            return  # the bank counts it
        if frame.command is Command.GET_POWERS and not frame.remote and frame.node in self.nodes:
            signals = frame.signals
            window.powers.setdefault(frame.node, []).append(
                (signals["Mechanical_Power"], signals["Electrical_Power"])
            )

    def step(self, t: float) -> bool:
        self._now = t
        bank = self.bank
        bank.drain(t)
        if self.scenario.controller.encoder_polling and self.phase is not Phase.DONE:
            bank.request(Command.GET_ENCODER_ESTIMATES, bank.drives, t)
        if self.phase is Phase.STARTING:
            if self.startup.step(t):
                self.moving_from = self._leg_from = t
                self.phase = Phase.MOVING
        elif self.phase is Phase.MOVING:
            reason = fault(bank, t)
            if reason is not None:
                self.stop(reason, t)
                return True
            self._moving(t)
        elif self.phase is Phase.STOPPING and self.shutdown.step(t):
            self.phase = Phase.DONE
        return self.phase is not Phase.DONE

    def _moving(self, t: float) -> None:
        leg = self.legs[self._leg]
        elapsed = t - self._leg_from
        if elapsed >= leg.length - 1e-9:
            self._leg += 1
            if self._leg == len(self.legs):
                self.stop(None, t)
                return
            self._leg_from = t
            leg, elapsed = self.legs[self._leg], 0.0
        start, end = leg.window
        if start <= elapsed < end:
            if self._window is None:
                self._window = _Window()
            self._sample(self._window)
        elif self._window is not None:
            self.results.append(self._close(leg, self._window))
            self._window = None
        moving = elapsed < end
        self._send(leg.motor if moving else (0.0, 0.0, 0.0, 0.0), t)
        if self.poll and moving and t - self._polled_at >= POLL_PERIOD - 1e-9:
            self._polled_at = t
            self.bank.request(Command.GET_POWERS, self.nodes, t)

    def _sample(self, window: _Window) -> None:
        speeds = [self.bank.drives[n].velocity for n in self.nodes]
        for i, x in enumerate(speeds):
            window.sums[i] += x
        window.periods += 1
        window.last = (self._now, kinetic_energy(self.scenario, speeds, self.on_stand))
        if window.first is None:
            window.first = window.last

    def _close(self, leg: PlannedLeg, window: _Window) -> Leg:
        mechanical = electrical = 0.0
        samples = 0
        for node in self.nodes:
            reports = window.powers.get(node, [])
            if not reports:
                raise SafetyError(
                    f"identify --energy: no Get_Powers from node {node} over a window of "
                    f"{leg.motion} at {leg.speed:g} m/s"
                )
            mechanical += sum(m for m, _ in reports) / len(reports)
            electrical += sum(e for _, e in reports) / len(reports)
            samples += len(reports)
        mean = tuple(s / max(window.periods, 1) for s in window.sums)
        gained = 0.0
        if window.first is not None and window.last[0] > window.first[0]:
            gained = (window.last[1] - window.first[1]) / (window.last[0] - window.first[0])
        return Leg(
            leg.motion, leg.speed, mechanical - gained, electrical - gained,
            (mean[0], mean[1], mean[2], mean[3]), samples,
        )  # fmt: skip

    def _send(self, motor: tuple[float, float, float, float], t: float) -> None:
        encode = self.bank.codec.encode
        for node, value in zip(self.nodes, motor, strict=True):
            signals = {"Input_Vel": value, "Input_Torque_FF": 0.0}
            self.bank.send(encode(Command.SET_INPUT_VEL, node, signals, t))
        self.bank.last_command_at = t

    def stop(self, reason: str | None, t: float) -> None:
        if self.phase in (Phase.STOPPING, Phase.DONE):
            return
        self._window = None
        self.shutdown.begin(reason, t)
        self.phase = Phase.STOPPING

    def abort(self, reason: str) -> None:
        """Stop at once: zero velocity and IDLE to every drive."""
        t = self.bank.last_command_at or 0.0
        self.stop(reason, t)
        self.bank.send_idle(self.bank.drives, t)
        self.phase = Phase.DONE


@dataclass(frozen=True)
class EnergyIdentification:
    fit: LossFit
    confirmed_idle: bool


def identify_energy(
    scenario: config.Scenario,
    interface: str | None = None,
    channel: str | None = None,
    tap: Callable[[can.BusABC], can.BusABC] | None = None,
    between: Callable[[bool], None] | None = None,
    simulated: config.Scenario | None = None,
    progress: Callable[[str], None] | None = None,
) -> EnergyIdentification:
    """Run the experiment's phases and fit them. ``between(on_stand)`` is called before each
    phase on a real bus (the operator puts the robot on its stand, or on the floor);
    ``simulated``: the robot the lockstep drives move (default: the scenario's own)."""
    from mecanum_hil.deploy.bus.buses import open_bus, unique_channel

    if scenario.plant.on_blocks:
        raise ConfigError(
            "identify --energy: plant.on_blocks is true, the floor phase needs the wheels on "
            "the floor (the stand phase is the experiment's own: identification.stand)"
        )
    interface = interface or scenario.bus.interface
    lockstep = interface == "virtual"
    stands = (True, False) if scenario.identification.stand else (False,)
    for on_stand in stands:
        plan(scenario, on_stand)  # a leg outside the area is refused before anything moves
    legs: list[Leg] = []
    idle = True
    for on_stand in stands:
        if progress is not None:
            progress("the wheels free, on the stand" if on_stand else "on the floor")
        if not lockstep and between is not None:
            between(on_stand)
        phase_channel = unique_channel() if lockstep and channel is None else channel
        phase_channel = phase_channel or scenario.bus.channel
        host_bus = open_bus(interface, phase_channel)
        bus = tap(host_bus) if tap is not None else host_bus
        node = EnergyNode(scenario, bus, on_stand)
        try:
            if lockstep:
                robot = simulated or scenario
                if on_stand:
                    plant = robot.plant.model_copy(update={"on_blocks": True})
                    robot = robot.model_copy(update={"plant": plant})
                _lockstep(robot, node, phase_channel)
            else:
                in_real_time(node, scenario.period)
        except BaseException as exc:
            node.abort(f"error: {exc}")
            raise
        finally:
            node.bank.bus.shutdown()
        if node.stop_reason is not None:
            raise SafetyError(f"identify --energy stopped: {node.stop_reason}")
        legs.extend(node.results)
        idle = idle and node.confirmed_idle
    return EnergyIdentification(fit(legs, scenario), idle)


def _lockstep(robot: config.Scenario, node: EnergyNode, channel: str) -> None:
    from mecanum_hil.deploy.bus.buses import open_bus
    from mecanum_hil.firmware_sim.node import FirmwareNode

    firmware_bus = open_bus("virtual", channel)
    firmware = FirmwareNode(robot, firmware_bus, noise=False)
    in_lockstep(node, firmware, firmware_bus, node.scenario.period)


def written_values(result: LossFit, scenario: config.Scenario) -> dict[str, dict[str, float]]:
    """The scenario keys the fit sets, by section."""
    drive = {
        "viscous_friction": result.value("viscous_friction"),
        "coulomb_friction": result.value("coulomb_friction"),
    }
    plant = {
        "rolling_resistance": result.value("rolling_resistance"),
        **roller_keys(scenario, result.value("roller_bearing")),
    }
    p = proxy(result, scenario)
    energy = {
        "sagittal_force": p.sagittal_force,
        "transversal_factor": p.transversal_factor,
        "yaw_torque": p.yaw_torque,
    }
    return {
        section: {k: float(f"{max(v, 0.0):.4g}") for k, v in values.items()}
        for section, values in (("drive", drive), ("plant", plant), ("energy", energy))
    }


def write_scenario(source: Path, out: Path, values: dict[str, dict[str, float]]) -> None:
    """``source``'s scenario with ``values`` set, validated, written whole to ``out``."""
    data = yaml.safe_load(source.read_text(encoding="utf-8")) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source.name}: not a mapping")
    for section, keys in values.items():
        current = data.get(section) or {}
        if not isinstance(current, dict):
            raise ConfigError(f"{source.name}: {section} is not a mapping")
        data[section] = {**current, **keys}
    config.validate(data, out.name)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    out.write_text(text, encoding="utf-8")


def format_fit(result: EnergyIdentification, scenario: config.Scenario) -> str:
    """The legs, the parameters with their intervals, the keys to write."""
    from mecanum_hil.deploy.tools.losses import CONFIDENCE, UNITS

    fitted = result.fit
    lines = [
        "| leg | speed [m/s] | mechanical [W] | electrical [W] | model [W] |",
        "|---|---|---|---|---|",
    ]
    for leg, model in zip(fitted.legs, fitted.predicted, strict=True):
        lines.append(
            f"| {leg.motion} | {leg.speed:+g} | {leg.mechanical:.3f} | {leg.electrical:.3f} | "
            f"{model:.3f} |"
        )
    lines += [
        "",
        f"| parameter | value | {100 * CONFIDENCE:.0f} % interval | unit |",
        "|---|---|---|---|",
    ]
    for name, estimate in fitted.estimates.items():
        if estimate is None:
            lines.append(f"| {name} | in coulomb_friction | | {UNITS[name]} |")
        else:
            lines.append(
                f"| {name} | {estimate.value:.5g} | +/- {estimate.half_width:.2g} | {UNITS[name]} |"
            )
    lines.append(
        f"fit: RMS relative residual {100 * fitted.rms_relative:.2f} % ({fitted.iterations} "
        "fixed-point steps); plant.roller_rolling_resistance held at the scenario's "
        f"{scenario.plant.roller_rolling_resistance:g} (steady motion tells it from the "
        "bearing's friction only through the rolling resistances' vector sum)"
    )
    if not fitted.separated:
        lines.append(
            "no stand phase: the drivetrain's Coulomb friction and the wheels' rolling "
            "resistance are fitted as one (coulomb_friction; rolling_resistance written 0)"
        )
    values: Any = written_values(fitted, scenario)
    for section, keys in values.items():
        lines.append(f"{section}: " + yaml.safe_dump(keys, default_flow_style=True).strip())
    lines.append(
        "drives at zero velocity and IDLE (confirmed by heartbeat)"
        if result.confirmed_idle
        else "WARNING: the drives did not confirm IDLE: check them before going on"
    )
    return "\n".join(lines)
