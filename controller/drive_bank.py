"""The host's side of four CAN Simple drives: what each last said, and what is sent to them.

One drive bank serves every host of the stack (the controller node, identify): it reads and
dispatches every waiting frame (encoder estimates, heartbeats, powers, versions, SDO answers),
rejects what no drive could have sent, sends with retries, and sends the configuration a run
needs, with the SDO reads that confirm it (CAN Simple acknowledges nothing: a lost
Set_Controller_Mode leaves a drive armed in its default position control, and only reading the
drive back shows it). Times are the host's [s], given by the caller; nothing here reads a clock.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import can

from mecanum_hil.controller.encoder_check import EncoderCheck
from mecanum_hil.controller.energy_meter import EnergyMeter
from mecanum_hil.controller.witness import ImuView
from mecanum_hil.mecanum import config, endpoints
from mecanum_hil.mecanum.endpoints import OPCODE_READ, EndpointTable, Version
from mecanum_hil.mecanum.errors import BusError, ProtocolError, SafetyError
from mecanum_hil.mecanum.imu import ImuCodec
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel
from mecanum_hil.mecanum.protocol import (
    AxisState,
    Codec,
    Command,
    ControlMode,
    InputMode,
    WheelScaling,
    node_filters,
)
from mecanum_hil.mecanum.reception import pending_frames

log = logging.getLogger(__name__)

SEND_ATTEMPTS = 3
SEND_WAIT = 0.25
"""The share of a period one send attempt may wait for a full transmit queue to drain."""
_HEARTBEAT = Command.HEARTBEAT
_ENCODER_ESTIMATES = Command.GET_ENCODER_ESTIMATES
_SET_INPUT_VEL = Command.SET_INPUT_VEL
_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
_IDLE = AxisState.IDLE
_POWERS = Command.GET_POWERS
_BUS_VOLTAGE_CURRENT = Command.GET_BUS_VOLTAGE_CURRENT
_TXSDO = Command.TXSDO
_VERSION = Command.GET_VERSION
_IQ = Command.GET_IQ
_TEMPERATURE = Command.GET_TEMPERATURE
"""Enum members as module constants: a class attribute lookup of a member costs a call."""
KNOWN_AXIS_STATES = frozenset(int(s) for s in AxisState)
"""The axis states of ODrive's 0.6 value table; anything else in a heartbeat is damaged."""
_FOREIGN_KIND = {c: c.name.lower() for c in Command}
"""How a frame the bank does not use is counted in foreign_frames."""
HOST_COMMANDS = frozenset(
    c
    for c in Command
    if c.name.startswith("SET_")
    or c in (Command.ESTOP, Command.CLEAR_ERRORS, Command.REBOOT, Command.RXSDO)
)
"""Commands only a host sends: one on the bus before this host has sent anything means another
host drives the robot."""


@dataclass
class DriveView:
    """What the host last heard from one drive (times on the host's clock [s])."""

    node: int
    heartbeat_at: float | None = None
    state: int = AxisState.UNDEFINED
    errors: int = 0
    encoder_at: float | None = None
    position: float = 0.0  # [rev]
    velocity: float = 0.0  # [rev/s]
    fault_reports: int = 0
    """Consecutive heartbeats that reported an error or a state other than closed loop."""
    encoder_period: float | None = None
    """The shortest gap between two encoder frames seen during start-up [s]."""
    encoder_gaps: int = 0
    """How many such gaps start-up has seen."""
    power_at: float | None = None
    power: float = 0.0  # [W] the drive's last reported electrical power
    energy: float = 0.0  # [J] electrical energy drawn so far
    power_source: Command | None = None
    """Get_Powers or Get_Bus_Voltage_Current: the first the drive sends is the one counted."""
    version: tuple[Version, Version] | None = None
    """(firmware, hardware) from Get_Version."""
    iq_at: float | None = None
    iq: float = 0.0  # [A] Iq_Measured of the drive's last Get_Iq
    temperature_at: float | None = None
    fet_temperature: float = math.nan  # [degC] of the last Get_Temperature
    motor_temperature: float = math.nan  # [degC]
    bus_voltage: float = math.nan  # [V] of the last Get_Bus_Voltage_Current
    sdo: dict[int, tuple[float, int]] = field(default_factory=dict)
    """Endpoint ID -> (time [s], raw Value) of the drive's last TxSdo answer."""
    sdo_asked: dict[int, float] = field(default_factory=dict)
    """Endpoint ID -> when it was last asked by SDO [s]."""
    round_trip: float | None = None
    """The shortest time from an SDO read to its answer [s]: the bus's delay both ways."""
    configured_at: float | None = None
    """When the configuration was last sent to it [s]."""
    confirmed: bool = False
    """Whether its SDO answers since then say it is configured as asked."""
    idle_requested: bool = False
    """Whether this host asked it for IDLE since it last armed it."""
    rebooted_at: float | None = None
    """When the host saw it had restarted (a brown-out?) [s]; None: never."""
    restart_candidate: tuple[float, float] | None = None
    """(time [s], position [rev]) of an encoder frame counting from 0 where the drive cannot
    have turned there, until the next frame shows a restart or a damaged frame."""
    reboot_signs: list[str] = field(default_factory=list)
    """What showed the restart: its heartbeat, its position counted from 0."""
    command: float = 0.0
    """The speed last commanded to it [rev/s]."""


@dataclass
class Counters:
    frames_tx: int = 0
    frames_rx: int = 0
    send_retries: int = 0
    clipped_commands: int = 0
    bad_frames: Counter[str] = field(default_factory=Counter)
    foreign_frames: Counter[str] = field(default_factory=Counter)
    """Well-formed frames for others on the bus (replies other tools asked for, commands of
    another host), by message."""


_Handler = Callable[[DriveView, Command, Mapping[str, float], float], None]
"""What drain hands a drive's frame to: (drive, message, signals, host time [s])."""


def configuration(scenario: config.Scenario) -> dict[str, float]:
    """What each drive must read back before it is commanded: endpoint path -> value."""
    drive = scenario.drive
    mode = InputMode.VEL_RAMP if drive.input_mode == "vel_ramp" else InputMode.PASSTHROUGH
    return {
        endpoints.CONTROL_MODE: float(ControlMode.VELOCITY_CONTROL),
        endpoints.INPUT_MODE: float(mode),
        endpoints.VEL_LIMIT: drive.vel_limit,
        endpoints.CURRENT_LIMIT: drive.current_limit,
    }


def endpoint_table(scenario: config.Scenario) -> EndpointTable:
    """The endpoint table the drives are checked with (``controller.endpoints``, or the built-in
    0.6.10 one)."""
    path = scenario.controller.endpoints
    return endpoints.FIRMWARE_0_6_10 if path is None else endpoints.load(path)


class DriveBank:
    """Four drives, in wheel order, behind one bus."""

    def __init__(
        self,
        scenario: config.Scenario,
        bus: can.BusABC,
        codec: Codec | None = None,
        counters: Counters | None = None,
    ) -> None:
        self.scenario = scenario
        self.bus = bus
        self.codec = codec or Codec()
        self.counters = counters or Counters()
        robot = scenario.robot
        self._init_wheels(robot)
        self.speed_bound = 2.0 * scenario.drive.vel_limit
        """The fastest encoder velocity a drive can report [rev/s]; beyond it a frame is damaged."""
        self.current_bound = 2.0 * scenario.drive.current_limit
        """The largest Iq a drive can report [A]; beyond it a frame is damaged."""
        self._count = 1.0 / scenario.drive.counts_per_rev
        self.period = scenario.period
        self._send_timeout = SEND_WAIT * self.period
        """[s] How long one send may wait for room in the interface's transmit queue."""
        self._now = 0.0
        self._init_filters(robot)
        self.commanded = False
        """Whether this host has sent the drives a command: a stop before it has nothing to undo,
        and a host command on the bus before it is another host's."""
        self.other_host: dict[int, Command] = {}
        """Node ID -> the first host command another host sent it before this one commanded."""
        self.energy = EnergyMeter()
        self.recording_encoder_gaps = True
        """Whether encoder frames still count toward the rate start-up judges (until it arms)."""
        self.table: EndpointTable | None = None
        self.expected: dict[int, tuple[endpoints.Endpoint, float]] = {}
        """Endpoint ID -> (endpoint, value) each drive must read back."""
        self.last_command_at: float | None = None
        self.awaiting_version: set[int] = set()
        """Drives asked their version and not answered yet (other answers are foreign)."""
        self.encoder_check = EncoderCheck(scenario, self.label)
        """Each drive's position against its velocity's integral (controller/encoder_check.py)."""
        self.reconfigured: Counter[str] = Counter()
        """Wheel -> how often start-up sent its configuration again (a frame lost, or the
        drive read back another configuration)."""
        self._handlers = self._frame_handlers()

    def _init_wheels(self, robot: config.Robot) -> None:
        """Each wheel's drive, node ID and scaling, in wheel order."""
        scaling = WheelScaling.of(robot)
        self.drives = {robot.node_id(w): DriveView(robot.node_id(w)) for w in WHEELS}
        self.wheel_of: dict[int, Wheel] = {robot.node_id(w): w for w in WHEELS}
        self.feedback = [(self.drives[robot.node_id(w)], scaling.to_wheel(w, 1.0)) for w in WHEELS]
        """(drive, wheel [rad] per motor [rev]) in wheel order."""
        self.targets = [(robot.node_id(w), scaling.to_motor(w, 1.0)) for w in WHEELS]
        """(node ID, motor [rev/s] per wheel [rad/s]) in wheel order."""

    def _init_filters(self, robot: config.Robot) -> None:
        """The bus's filters: the drives' frames, and the body IMU's when the robot has one."""
        # Only the robot's drives' frames reach the bank (in the kernel, on SocketCAN): another
        # device's traffic on the same bus, however much, costs the loop nothing.
        filters = node_filters(self.drives)
        self.imu: ImuView | None = None
        """What the body IMU last sent, when the robot has one."""
        self._imu_codec: ImuCodec | None = None
        if robot.imu is not None:
            self.imu, self._imu_codec = ImuView(period=1.0 / robot.imu.rate_hz), ImuCodec()
            filters.append(
                can.typechecking.CanFilter(
                    can_id=self._imu_codec.can_id, can_mask=0x1FFFFFFF, extended=True
                )
            )
        self.bus.set_filters(filters)

    def _frame_handlers(self) -> dict[Command, _Handler]:
        """What handles each message a drive sends; any other is foreign (``_on_foreign``)."""
        return {
            _ENCODER_ESTIMATES: self._on_encoder,
            _HEARTBEAT: self._on_heartbeat,
            _POWERS: self._on_power,
            _BUS_VOLTAGE_CURRENT: self._on_power,
            _IQ: self._on_iq,
            _TEMPERATURE: self._on_temperature,
            _TXSDO: self._on_sdo,
            _VERSION: self._on_version,
        }

    def _imu_frame(self, message: can.Message) -> bool:
        """Take the body IMU's frame (a malformed one counted); False for any other."""
        codec, view = self._imu_codec, self.imu
        assert codec is not None and view is not None
        if message.arbitration_id != codec.can_id:
            return False
        try:
            view.receive(codec.decode(message), self._now)
        except ProtocolError as exc:
            self.counters.bad_frames["imu_" + exc.kind] += 1
        return True

    def label(self, node: int) -> str:
        return f"{node} ({self.wheel_of[node].key})"

    def use(self, table: EndpointTable) -> None:
        """Check the configuration through ``table``'s endpoints."""
        self.table = table
        self.expected = {
            table[path].id: (table[path], value)
            for path, value in configuration(self.scenario).items()
        }

    # -- receiving -------------------------------------------------------------------------
    def drain(self, t: float) -> None:
        """Handle every waiting frame at host time t [s]."""
        drives, counters, handlers = self.drives, self.counters, self._handlers
        other = self._imu_frame if self.imu is not None else None
        self._now = t
        for node, command, signals, remote, _ in pending_frames(
            self.bus, self.codec, counters, other
        ):
            drive = drives.get(node)
            if drive is None:
                counters.bad_frames["unexpected_node"] += 1
            elif remote:
                counters.foreign_frames[_FOREIGN_KIND[command] + "_request"] += 1
            else:
                handlers.get(command, self._on_foreign)(drive, command, signals, t)

    def _on_encoder(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Get_Encoder_Estimates: a restart told from a damaged frame, then the estimate taken."""
        position = signals["Pos_Estimate"]
        velocity = signals["Vel_Estimate"]
        plausible = self._plausible(drive, t, position, velocity)
        # A damaged frame can read near 0 once; a restarted drive counts on from there:
        # the next frame tells which
        candidate = drive.restart_candidate
        if candidate is not None:
            drive.restart_candidate = None
            if self._follows(candidate, t, position, velocity):
                self._rebooted(drive, t, "its position counted again from 0")
            else:
                self.counters.bad_frames["implausible"] += 1
        elif not plausible and self._restarted(drive, t, position, velocity):
            drive.restart_candidate = (t, position)
            return
        if drive.rebooted_at is not None:  # counted from 0 now: the speed alone is used
            if abs(velocity) <= self.speed_bound:
                drive.encoder_at, drive.velocity = t, velocity
            return
        if not plausible:
            self.counters.bad_frames["implausible"] += 1
            return
        if self.recording_encoder_gaps:
            self._record_gap(drive, t)
        drive.encoder_at = t
        drive.position = position
        drive.velocity = velocity
        self.encoder_check.sample(
            drive.node, t, position, velocity, drive.command, drive.round_trip
        )

    @staticmethod
    def _record_gap(drive: DriveView, t: float) -> None:
        """The gap since the drive's last encoder frame, toward the rate start-up judges."""
        if drive.encoder_at is not None and t > drive.encoder_at:
            gap = t - drive.encoder_at
            drive.encoder_gaps += 1
            if drive.encoder_period is None or gap < drive.encoder_period:
                drive.encoder_period = gap

    def _on_heartbeat(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Heartbeat: the axis state and error, a restart where it went IDLE unasked."""
        state = int(signals["Axis_State"])
        if state not in KNOWN_AXIS_STATES:
            self.counters.bad_frames["implausible"] += 1
            return
        errors = int(signals["Axis_Error"])
        was_armed = drive.state == _CLOSED_LOOP and self.commanded
        if was_armed and state == _IDLE and not errors and not drive.idle_requested:
            self._rebooted(drive, t, "its heartbeat IDLE without an error, not asked to")
        drive.heartbeat_at = t
        drive.state = state
        drive.errors = errors
        faulty = bool(drive.errors) or state != _CLOSED_LOOP
        drive.fault_reports = drive.fault_reports + 1 if faulty else 0

    def _on_power(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Get_Powers or Get_Bus_Voltage_Current: the energy meter's reading."""
        if command is _BUS_VOLTAGE_CURRENT:
            drive.bus_voltage = signals["Bus_Voltage"]
        if not self.energy.measure(drive, command, signals, t):
            self.counters.foreign_frames[_FOREIGN_KIND[command]] += 1

    def _on_iq(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Get_Iq: the joint's effort (--ros), the torque check's torque."""
        iq = signals["Iq_Measured"]
        if not abs(iq) <= self.current_bound:  # NaN too: a damaged frame
            self.counters.bad_frames["implausible"] += 1
            return
        drive.iq_at, drive.iq = t, iq

    def _on_temperature(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Get_Temperature: the drive's diagnostics (--ros)."""
        drive.temperature_at = t
        drive.fet_temperature = signals["FET_Temperature"]
        drive.motor_temperature = signals["Motor_Temperature"]

    def _on_sdo(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """TxSdo: an endpoint's answer, the round trip since it was asked, the confirmation."""
        endpoint_id = int(signals["Endpoint_ID"])
        drive.sdo[endpoint_id] = (t, int(signals["Value"]))
        asked = drive.sdo_asked.pop(endpoint_id, None)
        if asked is not None and (drive.round_trip is None or t - asked < drive.round_trip):
            drive.round_trip = t - asked
        if endpoint_id in self.expected:
            drive.confirmed = self._confirmed(drive)
        else:
            self.counters.foreign_frames["txsdo"] += 1

    def _on_version(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Get_Version: (firmware, hardware) of a drive asked it; another's answer is foreign."""
        if drive.node not in self.awaiting_version:
            self._on_foreign(drive, command, signals, t)
            return
        self.awaiting_version.discard(drive.node)
        drive.version = (
            (
                int(signals["Fw_Version_Major"]),
                int(signals["Fw_Version_Minor"]),
                int(signals["Fw_Version_Revision"]),
            ),
            (
                int(signals["Hw_Version_Major"]),
                int(signals["Hw_Version_Minor"]),
                int(signals["Hw_Version_Variant"]),
            ),
        )

    def _on_foreign(
        self, drive: DriveView, command: Command, signals: Mapping[str, float], t: float
    ) -> None:
        """Replies other tools asked for, or commands from another host."""
        self.counters.foreign_frames[_FOREIGN_KIND[command]] += 1
        if not self.commanded and command in HOST_COMMANDS:
            self.other_host.setdefault(drive.node, command)

    def _plausible(self, drive: DriveView, t: float, position: float, velocity: float) -> bool:
        """Whether an encoder estimate can be physical: a corrupted frame can decode finely."""
        bound = self.speed_bound
        if not -bound <= velocity <= bound:
            return False
        if drive.encoder_at is None:
            return True
        elapsed = max(t - drive.encoder_at, self.period)
        return abs(position - drive.position) <= bound * elapsed + self._count

    def _restarted(self, drive: DriveView, t: float, position: float, velocity: float) -> bool:
        """Whether an implausible encoder estimate is one of a drive counting from 0 again, as
        0.6 does after a restart: a position within reach of 0 since its last frame, where the
        last was beyond it."""
        if drive.encoder_at is None or not -self.speed_bound <= velocity <= self.speed_bound:
            return False
        reach = self.speed_bound * max(t - drive.encoder_at, self.period) + self._count
        return abs(position) <= reach < abs(drive.position)

    def _follows(
        self, candidate: tuple[float, float], t: float, position: float, velocity: float
    ) -> bool:
        """Whether an encoder estimate is within reach of the ``candidate`` (t, position)."""
        if not -self.speed_bound <= velocity <= self.speed_bound:
            return False
        reach = self.speed_bound * max(t - candidate[0], self.period) + self._count
        return abs(position - candidate[1]) <= reach

    def _rebooted(self, drive: DriveView, t: float, sign: str) -> None:
        if drive.rebooted_at is None:
            drive.rebooted_at = t
        if sign not in drive.reboot_signs:
            drive.reboot_signs.append(sign)

    def reboot_reason(self, node: int) -> str:
        """The stop's line for a drive seen restarting."""
        signs = " and ".join(self.drives[node].reboot_signs)
        return f"drive node {self.label(node)} rebooted (a brown-out?): {signs}"

    def _confirmed(self, drive: DriveView) -> bool:
        """Whether every endpoint the run needs read back, since the drive was last configured,
        as the value it was sent."""
        since = drive.configured_at
        if since is None:
            return False
        for endpoint_id, (endpoint, value) in self.expected.items():
            answer = drive.sdo.get(endpoint_id)
            if answer is None or answer[0] <= since:
                return False
            read = endpoints.decode(endpoint, answer[1])
            if not math.isclose(read, value, rel_tol=1e-6, abs_tol=1e-9):
                return False
        return True

    def mismatches(self, drive: DriveView) -> list[str]:
        """What the drive read back, since it was last configured, that is not what was sent:
        ``path = read (sent value)`` for each endpoint that answered otherwise."""
        table, since = self.table, drive.configured_at
        if table is None or since is None:
            return []
        names = {e.id: path for path, e in table.endpoints.items()}
        found = []
        for endpoint_id, (endpoint, value) in self.expected.items():
            answer = drive.sdo.get(endpoint_id)
            if answer is None or answer[0] <= since:
                continue
            read = endpoints.decode(endpoint, answer[1])
            if not math.isclose(read, value, rel_tol=1e-6, abs_tol=1e-9):
                found.append(f"{names[endpoint_id]} = {read:g} (sent {value:g})")
        return found

    # -- sending ---------------------------------------------------------------------------
    def send(self, message: can.Message) -> None:
        """Send, retrying a refused frame; SafetyError after SEND_ATTEMPTS refusals."""
        failure: can.CanError | None = None
        for attempt in range(SEND_ATTEMPTS):
            try:
                self.bus.send(message, self._send_timeout)
                self.counters.frames_tx += 1
                return
            except can.CanError as exc:
                failure = exc
                self.counters.send_retries += 1
                log.debug("send attempt %d failed: %s", attempt + 1, exc)
        raise SafetyError(
            f"bus send failed {SEND_ATTEMPTS} times (frame 0x{message.arbitration_id:03X}) on "
            f"{interface_name(self.bus)}: {failure}"
        )

    def send_wheels(self, wheels: Sequence[float], t: float) -> None:
        """Set_Input_Vel of each wheel's speed [rad/s], in wheel order."""
        encode, send, drives = self.codec.encode, self.send, self.drives
        for (node, to_motor), speed in zip(self.targets, wheels, strict=True):
            motor = speed * to_motor
            drives[node].command = motor
            signals = {"Input_Vel": motor, "Input_Torque_FF": 0.0}
            send(encode(_SET_INPUT_VEL, node, signals, t))
        self.last_command_at = t

    def send_zero(self, nodes: Iterable[int], t: float) -> None:
        """Zero velocity to each of ``nodes``; a refused send is logged, the others still go."""
        nodes = list(nodes)
        for node in nodes:
            self.drives[node].command = 0.0
        self.send_each(nodes, Command.SET_INPUT_VEL, {"Input_Vel": 0.0, "Input_Torque_FF": 0.0})
        self.last_command_at = t

    def send_idle(self, nodes: Iterable[int], t: float) -> None:
        """Set_Axis_State IDLE to each of ``nodes``, the same way."""
        idle = {"Axis_Requested_State": int(AxisState.IDLE)}
        nodes = list(nodes)
        for node in nodes:
            self.drives[node].idle_requested = True
        self.send_each(nodes, Command.SET_AXIS_STATE, idle)
        self.last_command_at = t

    def send_wheels_each(self, wheels: Sequence[float], t: float) -> None:
        """Set_Input_Vel of each wheel's speed [rad/s], in wheel order, the stop's way: a
        refused send is logged, the others still go."""
        for (node, to_motor), speed in zip(self.targets, wheels, strict=True):
            signals = {"Input_Vel": speed * to_motor, "Input_Torque_FF": 0.0}
            self.send_each((node,), Command.SET_INPUT_VEL, signals)
        self.last_command_at = t

    def send_each(
        self, nodes: Iterable[int], command: Command, signals: Mapping[str, float]
    ) -> None:
        """``command`` to each of ``nodes``; a refused send is logged, the others still go."""
        for node in nodes:
            try:
                self.send(self.codec.encode(command, node, signals))
            except (SafetyError, BusError) as exc:
                # The watchdogs stop drives the stop cannot reach; all_idle says which.
                log.info(
                    "could not send %s to node %d during the stop: %s", command.name, node, exc
                )

    def request(self, command: Command, nodes: Iterable[int], t: float) -> None:
        """A Get message asked of each of ``nodes`` by RTR."""
        for node in nodes:
            self.send(self.codec.request(command, node, t))

    def configure(self, t: float, nodes: Iterable[int]) -> None:
        """Clear errors, set limits and velocity control, zero velocity, arm; then read back
        what must be confirmed (when an endpoint table is in use)."""
        drive = self.scenario.drive
        mode = InputMode.VEL_RAMP if drive.input_mode == "vel_ramp" else InputMode.PASSTHROUGH
        limits = {"Velocity_Limit": drive.vel_limit, "Current_Limit": drive.current_limit}
        modes = {"Control_Mode": int(ControlMode.VELOCITY_CONTROL), "Input_Mode": int(mode)}
        frames = (
            (Command.CLEAR_ERRORS, {"Identify": 0}),
            (Command.SET_LIMITS, limits),
            (Command.SET_CONTROLLER_MODE, modes),
            (Command.SET_INPUT_VEL, {"Input_Vel": 0.0, "Input_Torque_FF": 0.0}),
            (Command.SET_AXIS_STATE, {"Axis_Requested_State": int(_CLOSED_LOOP)}),
        )
        encode = self.codec.encode
        self.commanded = True
        for node in nodes:
            view = self.drives[node]
            view.configured_at = t
            view.confirmed = False
            view.idle_requested = False
            for command, signals in frames:
                self.send(encode(command, node, signals))
            self.read_back(node, t)

    def read_back(self, node: int, t: float) -> None:
        """Ask ``node`` by SDO for each endpoint to confirm that has not answered since it was
        configured."""
        drive = self.drives[node]
        since = drive.configured_at if drive.configured_at is not None else -math.inf
        for endpoint_id in self.expected:
            answer = drive.sdo.get(endpoint_id)
            if answer is not None and answer[0] > since:
                continue
            read = {"Opcode": OPCODE_READ, "Endpoint_ID": endpoint_id, "Reserved": 0, "Value": 0}
            self.send(self.codec.encode(Command.RXSDO, node, read, t))
            drive.sdo_asked.setdefault(endpoint_id, t)

    # -- what the drives say ---------------------------------------------------------------
    def wheel_speeds(self) -> list[float]:
        """The latest measured wheel speeds [rad/s], in wheel order."""
        return [drive.velocity * factor for drive, factor in self.feedback]

    def wheel_angles(self) -> tuple[float, float, float, float]:
        """The wheel angles [rad] at the newest encoder sample (``odometry_at``), in wheel order.

        A wheel whose latest frame is older (lost, or late) is carried to that instant at the
        speed it last reported: odometry from angles sampled at different instants turns the
        robot by what one wheel has not yet reported, and integrates the motion along that
        wrong heading until the wheel's next frame (Simulation 1 with 20 % of the frames to the
        host lost: 39.8 mm of drift without the carry)."""
        feedback = self.feedback
        newest = self._newest_sample()
        angles = []
        for drive, factor in feedback:
            angle, at = drive.position, drive.encoder_at
            if newest is not None and at is not None and at < newest:
                angle += drive.velocity * (newest - at)
            angles.append(angle * factor)
        return angles[0], angles[1], angles[2], angles[3]

    def odometry_at(self, t: float) -> float:
        """The node time of the newest encoder sample [s]: the instant the odometry's pose
        refers to; ``t`` before any sample."""
        newest = self._newest_sample()
        return t if newest is None else newest

    def _newest_sample(self) -> float | None:
        times = [drive.encoder_at for drive, _ in self.feedback if drive.encoder_at is not None]
        return max(times) if times else None


def interface_name(bus: can.BusABC) -> str:
    """What python-can calls the bus's interface: "socketcan channel 'can0'", ..."""
    return str(getattr(bus, "channel_info", "the bus"))


def state_name(state: int) -> str:
    """IDLE, CLOSED_LOOP_CONTROL, ... or the raw number of a state the stack does not use."""
    try:
        return AxisState(state).name
    except ValueError:
        return f"state {state}"
