"""Four simulated axes behind one bus, and the robot they drive: the motor-driver process.

Time comes from the caller (lockstep or wall clock); the axes and the drivetrain
(:mod:`firmware_sim.mechanics`, ``plant.model``) advance in integer ticks of the scenario's
physics step, so a run is deterministic for a seed. Every frame addressed to
an axis feeds its watchdog, decoded or not, as in the firmware; what each message does is in
:mod:`firmware_sim.handlers`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping

import can

from mecanum_hil.firmware_sim import mechanics
from mecanum_hil.firmware_sim.axis import Axis, AxisParams
from mecanum_hil.firmware_sim.endpoints import serve
from mecanum_hil.firmware_sim.faults import (
    HEARTBEAT_SIGNALS,
    EncoderFreeze,
    FloorAndPush,
    ForeignHeartbeats,
    simulated_robot,
)
from mecanum_hil.firmware_sim.handlers import COMMANDS, REPLIES, reboot_action
from mecanum_hil.firmware_sim.imu import SimulatedImu
from mecanum_hil.firmware_sim.mechanics.vehicle import Vehicle
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ProtocolError
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.noise import VelocityDisturbance, noise_process
from mecanum_hil.mecanum.protocol import (
    CMD_BITS,
    DRIVE_TO_HOST,
    Codec,
    Command,
    Frame,
    RebootAction,
    WheelScaling,
)

log = logging.getLogger(__name__)

_HEARTBEAT = Command.HEARTBEAT
_ENCODER_ESTIMATES = Command.GET_ENCODER_ESTIMATES
_SET_INPUT_VEL = Command.SET_INPUT_VEL
_REBOOT = Command.REBOOT
_RXSDO = Command.RXSDO
_ADDRESS = Command.ADDRESS
BROADCAST_NODE = 0x3F
"""Address discovery sent to node 0x3F reaches every drive."""


def cyclic_periods(drive: config.Drive) -> dict[Command, float]:
    """Each cyclic message's period [s] (0: not sent), as the firmware's ``*_msg_rate_ms``."""
    return {
        Command.HEARTBEAT: drive.heartbeat_period,
        Command.GET_ENCODER_ESTIMATES: drive.encoder_period,
        Command.GET_ERROR: drive.error_period,
        Command.GET_IQ: drive.iq_period,
        Command.GET_TEMPERATURE: drive.temperature_period,
        Command.GET_BUS_VOLTAGE_CURRENT: drive.bus_voltage_period,
        Command.GET_TORQUES: drive.torques_period,
        Command.GET_POWERS: drive.powers_period,
    }


def _disturbance(spec: config.Noise | None) -> VelocityDisturbance | None:
    """The paper's noise on the robot as the scenario's ``noise`` gives it; None without noise."""
    if spec is not None and spec.q > 0:
        process = noise_process(spec.model, spec.q, spec.k, spec.step, spec.seed)
        return VelocityDisturbance(process)
    return None


PLANT_COLUMNS: tuple[str, ...] = (
    "x_true", "y_true", "theta_true", "n1", "n2", "n3", *mechanics.TELEMETRY_COLUMNS,
)  # fmt: skip
"""What the simulated drives know of the robot, by row: its true pose [m, rad], the noise on u
(units of u; zero without noise), and per wheel slip, roller spin and electrical power."""


class FirmwareNode:
    """ODrive-like drives for the four wheels, and the plant they move."""

    def __init__(
        self,
        scenario: config.Scenario,
        bus: can.BusABC,
        codec: Codec | None = None,
        noise: bool = True,
    ) -> None:
        self.bus = bus
        self.codec = codec or Codec()
        robot, drive = scenario.robot, scenario.drive
        self.scaling = WheelScaling.of(simulated_robot(scenario).robot)
        """The wheels as the plant turns them (``faults.plant`` may reverse one)."""
        self.wheel_of: dict[int, Wheel] = {robot.node_id(w): w for w in WHEELS}
        self.plant = mechanics.build(scenario)
        """The drivetrain and the robot: its pose is the true one, never sent to the host."""
        integrates = scenario.plant.model == "dynamic"
        params = AxisParams.of(drive)
        self.axes = {
            node: Axis(node, params, self.plant.motor_inertia, integrates) for node in self.wheel_of
        }
        self.noise = _disturbance(scenario.noise) if noise else None
        self.dt = scenario.physics_step
        self.reboot_time = drive.reboot_time
        self._schedule_cyclic(drive)
        self.ticks = 0
        self.bad_frames: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        """Frames decoded but not acted on, by kind (a refused state request, an RxSdo...)."""
        self.frames_rx = 0
        self.frames_tx = 0
        self.send_errors = 0
        self.silent_nodes: set[int] = set()
        """Drives without power: they neither send nor handle frames (fault injection)."""
        self._wheel_axes = [(w, self.axes[robot.node_id(w)]) for w in WHEELS]
        self.imu = (
            None if robot.imu is None else SimulatedImu(robot.imu, self.plant.pose, self._send)
        )
        """The robot's body IMU, when it has one: it sends from the plant's true motion."""
        self._inject_faults(scenario)

    def _schedule_cyclic(self, drive: config.Drive) -> None:
        """Every how many ticks the drives send each cyclic message (``drive.*_period``)."""
        self.cyclic_every = {
            command: max(1, round(period / self.dt))
            for command, period in cyclic_periods(drive).items()
            if period > 0
        }
        """Ticks between two sends of each cyclic message that is on."""
        self._cyclic_every = math.gcd(*self.cyclic_every.values()) if self.cyclic_every else 0

    def _inject_faults(self, scenario: config.Scenario) -> None:
        """The faults the scenario injects (``faults``) that the drives and the plant act out."""
        robot = scenario.robot
        reboot = scenario.faults.reboot if scenario.faults is not None else None
        self.reboot_at: tuple[int, int] | None = (
            None if reboot is None else (max(1, math.ceil(reboot.at / self.dt - 1e-9)), reboot.node)
        )
        """(tick, node) of the drive restarting on its own (``faults.reboot``), until it has."""
        faults = scenario.faults
        freeze = faults.encoder_freeze if faults is not None else None
        self.freeze = (
            None if freeze is None else EncoderFreeze(freeze, robot.node_ids[freeze.wheel])
        )
        """``faults.encoder_freeze``: the drive whose encoder frames freeze, or None."""
        foreign = faults.foreign if faults is not None else None
        self.foreign = None if foreign is None else ForeignHeartbeats(foreign)
        """``faults.foreign``: another device's heartbeats, or None."""
        forces = faults is not None and (faults.patch is not None or faults.push is not None)
        plant = self.plant
        self.floor = (
            FloorAndPush(scenario, plant) if forces and isinstance(plant, Vehicle) else None
        )
        """``faults.patch`` and ``faults.push`` on the dynamic plant, or None."""

    def silence(self, node: int | None = None) -> None:
        """Cut one drive (or all of them, ``node=None``) off the bus."""
        self.silent_nodes |= set(self.axes) if node is None else {node}

    @property
    def silent(self) -> bool:
        return self.silent_nodes == set(self.axes)

    @property
    def noise_value(self) -> tuple[float, float, float]:
        """The noise on u now (n1, n2, n3), zero without noise."""
        return (0.0, 0.0, 0.0) if self.noise is None else self.noise.value

    @property
    def t(self) -> float:
        return self.ticks * self.dt

    def wheel_speeds(self) -> tuple[float, float, float, float]:
        """Actual wheel speeds (FL, FR, RR, RL) [rad/s]."""
        to_wheel = self.scaling.to_wheel
        return tuple(to_wheel(w, a.velocity) for w, a in self._wheel_axes)  # type: ignore[return-value]

    def poll(self, now: float | None = None) -> None:
        """Handle every frame waiting on the bus (bad ones are counted and ignored); ``now``
        [s], the present the frames arrived by (default the simulated time), feeds the
        watchdogs."""
        t = self.t
        fed = t if now is None else max(t, now)
        recv = self.bus.recv
        while True:
            message = recv(timeout=0.0)
            if message is None:
                return
            self.frames_rx += 1
            self._receive(message, t, fed)

    def _receive(self, message: can.Message, t: float, fed: float) -> None:
        """One frame off the bus at simulated time t [s]: it feeds the watchdog of the axis it
        is addressed to (with ``fed`` [s]), then is decoded and handled."""
        silent = self.silent_nodes
        can_id = message.arbitration_id
        axis = None
        if not (message.is_extended_id or message.is_error_frame):
            axis = self.axes.get(can_id >> CMD_BITS)
            if axis is not None and axis.offline_until is not None:
                if t < axis.offline_until:
                    return  # rebooting: not on the bus
                axis.offline_until = None
            if axis is not None and can_id >> CMD_BITS not in silent:
                axis.last_frame = fed  # any frame addressed to the axis feeds its watchdog
        try:
            frame = self.codec.decode(message)
        except ProtocolError as exc:
            self.bad_frames[exc.kind] += 1
            return
        if frame.node in silent:
            return  # a drive without power
        if axis is None:
            self._discover(frame)  # another device on the bus
        else:
            self._handle(axis, frame, t)

    def _discover(self, frame: Frame) -> None:
        """A frame for no axis: address discovery sent to every drive is answered by each."""
        if frame.command is _ADDRESS and frame.node == BROADCAST_NODE and frame.remote:
            for other, target in self.axes.items():
                if other not in self.silent_nodes and target.offline_until is None:
                    self._reply(target, _ADDRESS)

    def _handle(self, axis: Axis, frame: Frame, t: float) -> None:
        """What a decoded frame addressed to ``axis`` does at simulated time t [s]."""
        command, remote = frame.command, frame.remote
        if command is _SET_INPUT_VEL and not remote:  # every period's frame: to the axis
            signals = frame.signals
            axis.set_input_vel(signals["Input_Vel"], signals["Input_Torque_FF"])
        elif remote:
            if command in REPLIES:
                self._reply(axis, command)
            else:
                self.refused["request_of_a_command"] += 1
        elif command in DRIVE_TO_HOST:
            self.bad_frames["unexpected_direction"] += 1
        elif command is _RXSDO:
            self._serve_sdo(axis, frame.signals)
        elif command is _REBOOT:
            action = reboot_action(axis, frame.signals)
            if isinstance(action, RebootAction):
                axis.reboot(t, self.reboot_time)
            else:
                self._count(action)
        else:
            refusal = COMMANDS[command](axis, frame.signals, t)
            if refusal is not None:
                self._count(refusal)

    def _serve_sdo(self, axis: Axis, signals: Mapping[str, float]) -> None:
        """An RxSdo to ``axis``: its endpoint read or written, the TxSdo answer sent."""
        answer = serve(
            axis,
            int(signals["Opcode"]),
            int(signals["Endpoint_ID"]),
            int(signals["Value"]),
        )
        if isinstance(answer, tuple):
            self._sdo_reply(axis, *answer)
        elif answer is not None:
            self._count(answer)

    def _count(self, kind: str) -> None:
        if kind == "invalid_value":
            self.bad_frames[kind] += 1  # a value outside the DBC's table: a damaged frame
        else:
            self.refused[kind] += 1

    def step(self, t: float, max_ticks: int | None = None) -> None:
        """Handle pending frames, then advance to time t [s], emitting the cyclic frames; at
        most ``max_ticks`` physics steps (the simulated time then lags t: see :attr:`t`)."""
        # The frames arrived by t: a simulation running behind the wall clock (a slow host)
        # must not read the span it catches up on as silence on the bus.
        self.poll(t)
        target = round(t / self.dt)
        if max_ticks is not None:
            target = min(target, self.ticks + max_ticks)
        dt, plant, noise = self.dt, self.plant, self.noise
        axes = [axis for _, axis in self._wheel_axes]
        speeds, angles, torques, means = (
            plant.motor_speed, plant.motor_angle, plant.motor_torque, plant.mean_speed,
        )  # fmt: skip
        cyclic_every, imu = self._cyclic_every, self.imu
        floor, foreign = self.floor, self.foreign
        while self.ticks < target:
            self.ticks += 1
            now = self.ticks * dt
            if noise is not None:
                plant.disturb(noise, now)
            if self.reboot_at is not None and self.ticks >= self.reboot_at[0]:
                self.axes[self.reboot_at[1]].reboot(now, self.reboot_time)  # a brown-out
                self.reboot_at = None
            if floor is not None:
                floor.apply(now)
            laws = [axis.law(now, dt) for axis in axes]
            plant.step(laws, dt)
            for i, axis in enumerate(axes):
                axis.settle(speeds[i], angles[i], torques[i], means[i], dt)
            if imu is not None:
                imu.step(now, plant.pose)
            if foreign is not None:
                self._foreign(foreign, now)
            if cyclic_every and self.ticks % cyclic_every == 0:
                self._cyclic()
        if self.ticks == 0 and target == 0:
            self._cyclic()

    def plant_row(self) -> tuple[float, ...]:
        """PLANT_COLUMNS now: the true pose, the noise, and the drivetrain's telemetry."""
        return (*self.plant.pose, *self.noise_value, *self.plant.telemetry())

    def _cyclic(self) -> None:
        ticks = self.ticks
        due = [c for c, every in self.cyclic_every.items() if ticks % every == 0]
        if not due:
            return
        now = self.t
        for node, axis in self.axes.items():
            if node in self.silent_nodes:
                continue
            if axis.offline_until is not None:
                if now < axis.offline_until:
                    continue  # rebooting: the heartbeats pause
                axis.offline_until = None
            for command in due:
                self._reply(axis, command)

    def _foreign(self, foreign: ForeignHeartbeats, now: float) -> None:
        """The foreign device's heartbeats due by now [s] (``faults.foreign``)."""
        for _ in range(foreign.due(now)):
            self._send(self.codec.encode(_HEARTBEAT, foreign.spec.node, HEARTBEAT_SIGNALS, now))

    def _send(self, message: can.Message) -> None:
        try:
            self.bus.send(message)
            self.frames_tx += 1
        except can.CanError as exc:
            self.send_errors += 1
            log.debug("firmware send failed: %s", exc)

    def _sdo_reply(self, axis: Axis, endpoint_id: int, value: int) -> None:
        signals = {"Reserved0": 0, "Endpoint_ID": endpoint_id, "Reserved1": 0, "Value": value}
        self._send(self.codec.encode(Command.TXSDO, axis.node, signals, self.t))

    def _reply(self, axis: Axis, command: Command) -> None:
        """Send ``command``'s message of ``axis`` (a cyclic send, or the answer to a request)."""
        signals = REPLIES[command](axis, self.t)
        if command is _ENCODER_ESTIMATES and self.freeze is not None:
            signals = self.freeze.signals(axis.node, signals, self.t)
        self._send(self.codec.encode(command, axis.node, signals, self.t))
