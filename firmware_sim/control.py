"""The drive's controller: input modes turn the host's inputs into setpoints, control modes
turn setpoints into a velocity command (position and velocity control) or a torque (torque
control), bounded by the limits.

Motor units: [rev], [rev/s], [rev/s^2], [Nm]. Input modes as in firmware 0.6: PASSTHROUGH
(setpoints = inputs), VEL_RAMP (the velocity setpoint moves at ``vel_ramp_rate``), TORQUE_RAMP
(the torque setpoint moves at ``torque_ramp_rate``), POS_FILTER (a critically damped
second-order filter of bandwidth ``input_filter_bandwidth`` on the position input), TRAP_TRAJ (a
trapezoidal move to each new position input within the Set_Traj_* limits), INACTIVE (inputs
ignored). VOLTAGE_CONTROL, MIX_CHANNELS, MIRROR and TUNING are not simulated: an axis armed with
them disarms with BAD_CONFIG.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

from mecanum_hil.firmware_sim.trajectory import TrapezoidalMove
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.protocol import ControlMode, InputMode

SUPPORTED_CONTROL = frozenset(
    {ControlMode.TORQUE_CONTROL, ControlMode.VELOCITY_CONTROL, ControlMode.POSITION_CONTROL}
)
SUPPORTED_INPUT = frozenset(
    {
        InputMode.INACTIVE,
        InputMode.PASSTHROUGH,
        InputMode.VEL_RAMP,
        InputMode.POS_FILTER,
        InputMode.TRAP_TRAJ,
        InputMode.TORQUE_RAMP,
    }
)


@dataclass
class Settings:
    """What the host can set over CAN; a reboot restores the saved copy."""

    vel_limit: float  # [rev/s]
    current_limit: float  # [A]
    vel_ramp_rate: float  # [rev/s^2]
    torque_ramp_rate: float  # [Nm/s]
    input_filter_bandwidth: float  # [rad/s]
    pos_gain: float  # [(rev/s)/rev]
    vel_gain: float  # [Nm/(rev/s)]
    vel_integrator_gain: float  # [Nm/(rev/s s)]
    traj_vel_limit: float  # [rev/s]
    traj_accel_limit: float  # [rev/s^2]
    traj_decel_limit: float  # [rev/s^2]
    traj_inertia: float  # [Nm/(rev/s^2)]

    @classmethod
    def of(cls, drive: config.Drive) -> Settings:
        """The configured defaults."""
        return cls(
            vel_limit=drive.vel_limit,
            current_limit=drive.current_limit,
            vel_ramp_rate=drive.vel_ramp_rate,
            torque_ramp_rate=drive.torque_ramp_rate,
            input_filter_bandwidth=drive.input_filter_bandwidth,
            pos_gain=drive.pos_gain,
            vel_gain=drive.vel_gain,
            vel_integrator_gain=drive.vel_integrator_gain,
            traj_vel_limit=drive.vel_limit / 2.0,
            traj_accel_limit=drive.vel_ramp_rate / 2.0,
            traj_decel_limit=drive.vel_ramp_rate / 2.0,
            traj_inertia=0.0,
        )

    def copy(self) -> Settings:
        return copy.copy(self)


class Controller:
    """Inputs, setpoints and the running trapezoidal move of one axis."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.control_mode = ControlMode.POSITION_CONTROL  # the firmware's default
        self.input_mode = InputMode.PASSTHROUGH
        self.input_pos = 0.0
        self.input_vel = 0.0
        self.input_torque = 0.0
        self.pos_setpoint = 0.0
        self.vel_setpoint = 0.0
        self.torque_setpoint = 0.0
        self.move: TrapezoidalMove | None = None
        self.move_started = 0.0
        self._new_position = False

    @property
    def supported(self) -> bool:
        return self.control_mode in SUPPORTED_CONTROL and self.input_mode in SUPPORTED_INPUT

    @property
    def trajectory_done(self) -> bool:
        """The heartbeat's Trajectory_Done_Flag: no trapezoidal move under way."""
        return self.move is None and not self._new_position

    def reset(self, position: float, velocity: float) -> None:
        """On arming: hold where the axis is."""
        self.input_pos = self.pos_setpoint = position
        self.vel_setpoint = velocity
        self.input_vel = self.input_torque = self.torque_setpoint = 0.0
        self.move = None
        self._new_position = False

    def set_input_pos(self, position: float, vel_ff: float, torque_ff: float) -> None:
        self.input_pos, self.input_vel, self.input_torque = position, vel_ff, torque_ff
        self._new_position = self.input_mode is InputMode.TRAP_TRAJ

    def shift(self, delta: float) -> None:
        """The position estimate was set: move every position with it, so nothing jumps."""
        self.input_pos += delta
        self.pos_setpoint += delta
        if self.move is not None:
            move = self.move
            self.move = TrapezoidalMove(
                move.start + delta, move.start_speed, move.target + delta, move.accel,
                move.cruise, move.decel, move.t_accel, move.t_cruise, move.t_decel,
            )  # fmt: skip

    def update(self, t: float, dt: float) -> None:
        """Advance the setpoints by one step of the input mode."""
        mode, s = self.input_mode, self.settings
        if mode is InputMode.PASSTHROUGH:
            self.pos_setpoint = self.input_pos
            self.vel_setpoint = self.input_vel
            self.torque_setpoint = self.input_torque
        elif mode is InputMode.VEL_RAMP:
            self.vel_setpoint = _toward(self.vel_setpoint, self.input_vel, s.vel_ramp_rate * dt)
            self.torque_setpoint = self.input_torque
        elif mode is InputMode.TORQUE_RAMP:
            step = s.torque_ramp_rate * dt
            self.torque_setpoint = _toward(self.torque_setpoint, self.input_torque, step)
        elif mode is InputMode.POS_FILTER:
            w = s.input_filter_bandwidth
            accel = w * w * (self.input_pos - self.pos_setpoint) + 2.0 * w * (
                self.input_vel - self.vel_setpoint
            )
            self.vel_setpoint += accel * dt
            self.pos_setpoint += self.vel_setpoint * dt
            self.torque_setpoint = self.input_torque + accel * s.traj_inertia
        elif mode is InputMode.TRAP_TRAJ:
            if self._new_position:
                self._new_position = False
                self.move = TrapezoidalMove.plan(
                    self.pos_setpoint, self.vel_setpoint, self.input_pos,
                    abs(s.traj_vel_limit), abs(s.traj_accel_limit), abs(s.traj_decel_limit),
                )  # fmt: skip
                self.move_started = t - dt
            if self.move is not None:
                elapsed = t - self.move_started
                self.pos_setpoint, self.vel_setpoint, accel = self.move(elapsed)
                self.torque_setpoint = accel * s.traj_inertia
                if elapsed >= self.move.duration:
                    self.move = None

    def velocity_command(self, position: float) -> float:
        """The velocity the loop is asked for [rev/s]: position loop (POSITION_CONTROL) or the
        velocity setpoint, within the velocity limit."""
        command = self.vel_setpoint
        if self.control_mode is ControlMode.POSITION_CONTROL:
            command += self.settings.pos_gain * (self.pos_setpoint - position)
        limit = self.settings.vel_limit
        return limit if command > limit else -limit if command < -limit else command


def _toward(value: float, target: float, step: float) -> float:
    change = target - value
    return value + (step if change > step else -step if change < -step else change)
