"""Four simulated axes behind one bus: the motor-driver process.

Time comes from the caller (lockstep or wall clock); the axes and the plant advance in integer
ticks of ``drive.physics_step``, so a run is deterministic for a seed.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Sequence

import can

from firmware_sim.axis import Axis, AxisParams
from firmware_sim.plant import Plant
from mecanum import config
from mecanum.kinematics import WHEELS, Wheel, inverse
from mecanum.noise import VelocityDisturbance, noise_process
from mecanum.protocol import Codec, Command, WheelScaling
from mecanum.reception import pending_frames

log = logging.getLogger(__name__)

_HEARTBEAT = Command.HEARTBEAT
_ENCODER_ESTIMATES = Command.GET_ENCODER_ESTIMATES
_DRIVE_TO_HOST = frozenset({Command.HEARTBEAT, Command.GET_ENCODER_ESTIMATES, Command.GET_ERROR})
"""Messages only a drive sends: one arriving at a drive is counted, not obeyed."""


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
        self.scaling = WheelScaling.of(robot)
        self.wheel_of: dict[int, Wheel] = {robot.node_id(w): w for w in WHEELS}
        self.axes = {node: Axis(node, AxisParams.of(drive)) for node in self.wheel_of}
        start = scenario.initial_state
        self.plant = Plant(robot.geometry, (start.x, start.y, start.theta))
        self.geometry = robot.geometry
        spec = scenario.noise
        self.noise: VelocityDisturbance | None = None
        if noise and spec is not None and spec.q > 0:
            process = noise_process(spec.model, spec.q, spec.k, spec.step, spec.seed)
            self.noise = VelocityDisturbance(process)
        self.dt = drive.physics_step
        self.encoder_every = max(1, round(drive.encoder_period / self.dt))
        self.heartbeat_every = max(1, round(drive.heartbeat_period / self.dt))
        self.ticks = 0
        self.bad_frames: Counter[str] = Counter()
        self.frames_rx = 0
        self.frames_tx = 0
        self.send_errors = 0
        self.silent_nodes: set[int] = set()
        """Drives without power: they neither send nor handle frames (fault injection)."""
        self._wheel_axes = [(w, self.axes[robot.node_id(w)]) for w in WHEELS]
        self._wheel_factors = [self.scaling.to_wheel(w, 1.0) for w in WHEELS]
        self._cyclic_every = math.gcd(self.encoder_every, self.heartbeat_every)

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

    def poll(self) -> None:
        """Handle every frame waiting on the bus (bad ones are counted and ignored)."""
        axes, silent = self.axes, self.silent_nodes
        for frame in pending_frames(self.bus, self.codec, self):
            axis = axes.get(frame.node)
            if axis is None or frame.node in silent:
                continue  # another device on the bus, or a drive without power
            command = frame.command
            if frame.remote:
                if command is _ENCODER_ESTIMATES:
                    self._send_encoder(axis)
                elif command is _HEARTBEAT:
                    self._send_heartbeat(axis)
                axis.last_frame = self.t
                continue
            if command in _DRIVE_TO_HOST:
                self.bad_frames["unexpected_direction"] += 1
                continue
            if not axis.handle(frame, self.t):
                self.bad_frames["invalid_value"] += 1

    def step(self, t: float) -> None:
        """Handle pending frames, then advance to time t [s], emitting the cyclic frames."""
        self.poll()
        target = round(t / self.dt)
        dt, plant, noise = self.dt, self.plant, self.noise
        axes = [axis for _, axis in self._wheel_axes]
        factors = self._wheel_factors
        cyclic_every = self._cyclic_every
        while self.ticks < target:
            self.ticks += 1
            now = self.ticks * dt
            if noise is not None:
                self._disturb(noise.advance(now))
            for axis in axes:
                axis.advance(now, dt)
            fl, fr, rr, rl = axes
            plant.advance(
                (
                    fl.velocity * factors[0],
                    fr.velocity * factors[1],
                    rr.velocity * factors[2],
                    rl.velocity * factors[3],
                ),
                dt,
            )
            if self.ticks % cyclic_every == 0:
                self._cyclic()
        if self.ticks == 0 and target == 0:
            self._cyclic()

    def _disturb(self, twist: Sequence[float]) -> None:
        """The paper's noise on u (eq. lowpass-noise) as the body twist it adds to the robot's.

        ``twist`` = (integral of n1 [m/s], integral of n2 [m/s], n3 [rad/s]): the noise on the
        accelerations u1, u2 moves the velocities, the noise on u3 the yaw rate, as in the
        offline model. Mapped onto the four wheels by the inverse kinematics, so the encoders see
        it and the controller can correct it (a slip the encoders cannot see would be a
        different fault).
        """
        for wheel, speed in zip(WHEELS, inverse(self.geometry, *twist), strict=True):
            self._wheel_axes[wheel][1].disturbance = self.scaling.to_motor(wheel, speed)

    def _cyclic(self) -> None:
        heartbeat = self.ticks % self.heartbeat_every == 0
        encoder = self.ticks % self.encoder_every == 0
        if not (heartbeat or encoder):
            return
        for node, axis in self.axes.items():
            if node in self.silent_nodes:
                continue
            if heartbeat:
                self._send_heartbeat(axis)
            if encoder:
                self._send_encoder(axis)

    def _send(self, message: can.Message) -> None:
        try:
            self.bus.send(message)
            self.frames_tx += 1
        except can.CanError as exc:
            self.send_errors += 1
            log.debug("firmware send failed: %s", exc)

    def _send_heartbeat(self, axis: Axis) -> None:
        signals = {
            "Axis_Error": int(axis.errors),
            "Axis_State": int(axis.state),
            "Procedure_Result": 0,
            "Trajectory_Done_Flag": 0,
        }
        self._send(self.codec.encode(_HEARTBEAT, axis.node, signals, self.t))

    def _send_encoder(self, axis: Axis) -> None:
        position, velocity = axis.encoder_estimate()
        signals = {"Pos_Estimate": position, "Vel_Estimate": velocity}
        self._send(self.codec.encode(_ENCODER_ESTIMATES, axis.node, signals, self.t))
