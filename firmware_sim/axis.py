"""One ODrive-like axis: the state machine, the controller, the wheel's motion, encoder, watchdog.

Motor units throughout: [rev], [rev/s]. The velocity loop is a first-order lag with time
constant tau = J' / vel_gain behind the velocity command (J' the reflected inertia in
[Nm/(rev/s^2)]), so Set_Vel_Gains changes how fast the wheel follows; in torque control the
torque accelerates the inertia against friction. In IDLE the motor is unpowered and the wheel
coasts to rest with the lag. The torque the motor makes is what the motion needs (see
:mod:`firmware_sim.electrical`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_sim.control import Controller, Settings
from firmware_sim.electrical import TWO_PI, MotorModel, Readings, Thermal, readings
from firmware_sim.states import StateMachine
from mecanum import config
from mecanum.protocol import AxisError, AxisState, ControlMode, InputMode

_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
_FAST_INPUTS = frozenset({InputMode.PASSTHROUGH, InputMode.VEL_RAMP})


@dataclass
class AxisParams:
    """The drive's configuration [s, rev/s, rev/s^2, counts/rev]; None: watchdog off."""

    time_constant: float
    vel_limit: float
    vel_ramp_rate: float
    counts_per_rev: int
    watchdog_timeout: float | None
    drive: config.Drive | None = None

    @classmethod
    def of(cls, drive: config.Drive) -> AxisParams:
        return cls(
            drive.velocity_time_constant,
            drive.vel_limit,
            drive.vel_ramp_rate,
            drive.counts_per_rev,
            drive.watchdog_timeout,
            drive,
        )


class Axis:
    """One axis: frames in through the handlers, time through :meth:`advance`."""

    def __init__(self, node: int, params: AxisParams) -> None:
        drive = params.drive or config.Drive()
        self.node = node
        self.params = params
        self.motor = MotorModel.of(drive)
        self.inertia_rev = self.motor.inertia * TWO_PI
        """Reflected inertia as the firmware counts it [Nm/(rev/s^2)]."""
        self.saved = Settings.of(drive, self.inertia_rev)
        self.saved.vel_limit = params.vel_limit
        self.saved.vel_ramp_rate = params.vel_ramp_rate
        self.saved.vel_gain = self.inertia_rev / params.time_constant
        self.states = StateMachine(drive.calibration_time, drive.homing_time, drive.calibrated)
        self.control = Controller(self.saved.copy())
        self.velocity = 0.0
        self.position = 0.5 / params.counts_per_rev
        """[rev]; a wheel at rest sits inside a count, not on its edge: starting on an edge would
        bias every later (truncated) estimate by half a count against the first one."""
        self.torque = 0.0
        """The torque the motor made over the last step [Nm]."""
        self.mean_velocity = 0.0
        """The mean speed over the last step [rev/s]: the one the torque's power is taken at."""
        self.thermal = Thermal()
        self._thermal_at = 0.0
        self.last_frame = 0.0
        self.watchdog_enabled = params.watchdog_timeout is not None
        self.disarmed_at: float | None = None
        """When the axis last disarmed itself (watchdog or Estop) [s]."""
        self.disturbance = 0.0
        """Actuation noise added to the velocity the loop achieves [rev/s] (only while armed)."""
        self.offline_until: float | None = None
        """While rebooting: the axis neither sends nor handles frames until then [s]."""
        self._lag_dt = -1.0
        self._lag = 0.0
        self._time_constant = params.time_constant
        self.update_mode()

    def configure(self, time_constant: float, vel_ramp_rate: float) -> None:
        """Give the drive another velocity lag [s] and VEL_RAMP rate [rev/s^2], as if saved in
        its configuration (a drive set up differently from the scenario's ``drive``)."""
        for settings in (self.saved, self.control.settings):
            settings.vel_gain = self.inertia_rev / time_constant
            settings.vel_ramp_rate = vel_ramp_rate
        self.update_mode()

    # -- what the rest of the simulator reads -------------------------------------------
    @property
    def state(self) -> AxisState:
        return self.states.state

    @property
    def errors(self) -> int:
        return self.states.errors

    @property
    def input_vel(self) -> float:
        return self.control.input_vel

    def update_mode(self) -> None:
        """Derived flags, recomputed when a frame changes them rather than every tick."""
        control = self.control
        self._armed = self.states.state is _CLOSED_LOOP
        velocity_mode = control.control_mode is ControlMode.VELOCITY_CONTROL
        self._fast = self._armed and velocity_mode and control.input_mode in _FAST_INPUTS
        self._ramped = control.input_mode is InputMode.VEL_RAMP
        self._torque_mode = control.control_mode is ControlMode.TORQUE_CONTROL
        limit = control.settings.vel_limit
        self._target = max(-limit, min(limit, control.input_vel))
        gain = control.settings.vel_gain
        time_constant = self.inertia_rev / gain if gain > 0 else math.inf
        if time_constant != self._time_constant:
            self._time_constant = time_constant
            self._lag_dt = -1.0
        if self._armed and not control.supported:
            self.disarm(AxisError.BAD_CONFIG)

    # -- commands ------------------------------------------------------------------------
    def set_input_vel(self, velocity: float, torque_ff: float) -> None:
        control = self.control
        control.input_vel = velocity
        control.input_torque = torque_ff
        limit = control.settings.vel_limit
        self._target = max(-limit, min(limit, velocity))

    def request_state(self, requested: int, t: float) -> bool:
        """Set_Axis_State: True when acted on, False when refused (see Procedure_Result)."""
        was_armed = self._armed
        if requested == _CLOSED_LOOP and not self.control.supported and not self.errors:
            self.disarm(AxisError.BAD_CONFIG)
            return False
        accepted = self.states.request(requested, t)
        if self.states.armed and not was_armed:
            self.control.reset(self.position, self.velocity)
        self.update_mode()
        return accepted

    def set_absolute_position(self, position: float) -> None:
        delta = position - self.position
        self.position = position
        self.control.shift(delta)

    def disarm(self, error: AxisError) -> None:
        self.states.disarm(error)
        self._armed = self._fast = False

    # -- time ----------------------------------------------------------------------------
    def advance(self, t: float, dt: float) -> None:
        """Integrate from t - dt to t."""
        if self._armed:
            watchdog = self.params.watchdog_timeout
            if self.watchdog_enabled and watchdog is not None and t - self.last_frame > watchdog:
                self.disarm(AxisError.WATCHDOG_TIMER_EXPIRED)
                self.disarmed_at = t
        elif self.states.procedure_ends is not None:
            done = self.states.finish_due(t)
            if done is AxisState.HOMING:
                self.set_absolute_position(0.0)
        previous = self.velocity
        control = self.control
        if self._fast:
            if self._ramped:
                step = control.settings.vel_ramp_rate * dt
                change = self._target - control.vel_setpoint
                control.vel_setpoint += (
                    step if change > step else -step if change < -step else change
                )
            else:
                control.vel_setpoint = self._target
            achieved = control.vel_setpoint + self.disturbance
        elif self._armed:
            control.update(t, dt)
            if self._torque_mode:
                self._torque_step(dt)
                return
            achieved = control.velocity_command(self.position) + self.disturbance
        else:
            control.vel_setpoint = 0.0  # unpowered: the wheel coasts to rest
            achieved = 0.0
        if dt != self._lag_dt:
            self._lag_dt = dt
            self._lag = 1.0 - math.exp(-dt / self._time_constant)
        velocity = previous + (achieved - previous) * self._lag
        self.velocity = velocity
        self.position += 0.5 * (previous + velocity) * dt
        if self._armed:
            # The torque this motion took: J alpha plus friction, at the step's mean speed.
            mean = 0.5 * (previous + velocity)
            self.mean_velocity = mean
            friction = self.motor.friction(mean * TWO_PI)
            self.torque = self.inertia_rev * (velocity - previous) / dt + friction
        else:
            self.torque = 0.0

    def _torque_step(self, dt: float) -> None:
        """Torque control: the (limited) torque setpoint accelerates the inertia."""
        motor, settings = self.motor, self.control.settings
        bound = motor.torque_constant * settings.current_limit
        torque = max(-bound, min(bound, self.control.torque_setpoint))
        previous = self.velocity
        friction = motor.friction(previous * TWO_PI)
        if abs(previous) >= settings.vel_limit and torque * previous > 0:
            torque = min(abs(torque), abs(friction)) * (1.0 if previous > 0 else -1.0)
        velocity = previous + (torque - friction) / self.inertia_rev * dt
        self.velocity = velocity
        self.position += 0.5 * (previous + velocity) * dt
        self.mean_velocity = 0.5 * (previous + velocity)
        self.torque = torque

    # -- measurements --------------------------------------------------------------------
    def encoder_estimate(self) -> tuple[float, float]:
        """(Pos_Estimate [rev], quantized to the encoder's counts; Vel_Estimate [rev/s])."""
        cpr = self.params.counts_per_rev
        return math.floor(self.position * cpr) / cpr, self.velocity

    def readings(self) -> Readings:
        return readings(self.motor, self.torque, self.mean_velocity)

    def torque_target(self) -> float:
        """What the controller asks of the motor [Nm] (the torque setpoint in torque control)."""
        if not self._armed:
            return 0.0
        if self._torque_mode:
            return self.control.torque_setpoint
        return self.torque

    def temperatures(self, t: float) -> tuple[float, float]:
        """(FET, motor) [degC], the loss taken as the present one since the last reading."""
        if t > self._thermal_at:
            iq = self.torque / self.motor.torque_constant
            self.thermal.advance(self.motor.copper_loss(iq), t - self._thermal_at)
            self._thermal_at = t
        return self.thermal.fet, self.thermal.motor

    def reboot(self, t: float, restart_time: float) -> None:
        """The firmware restarts: IDLE, errors cleared, saved settings, position counted anew."""
        self.states = StateMachine(
            self.states.calibration_time,
            self.states.homing_time,
            self.states.motor_calibrated and self.states.encoder_calibrated,
        )
        self.control = Controller(self.saved.copy())
        self.position = 0.0
        self.torque = 0.0
        self.offline_until = t + restart_time
        self.last_frame = t
        self.update_mode()
