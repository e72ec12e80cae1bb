"""One ODrive-like axis: the state machine, the controller, the velocity loop, encoder, watchdog.

Motor units throughout: [rev], [rev/s], [Nm]. Each physics step the axis turns its setpoints
into the torque law its loop applies, as the firmware's velocity loop does (Set_Vel_Gains):
``tau = vel_gain (v_des - v) + integrator + torque feed-forward``, bounded by
``Kt * current_limit`` (Set_Limits), the integrator growing with ``vel_integrator_gain`` and
decaying while the torque is limited. The drivetrain (:mod:`firmware_sim.mechanics`) turns the
four laws into motion, and the axis reads its motor's speed and angle back: the lag and the
load follow from the physics. In IDLE the motor is unpowered. Above ``vel_limit`` times the
firmware's tolerance (1.2) the axis disarms with VELOCITY_LIMIT_VIOLATION (overspeed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.firmware_sim.control import Controller, Settings
from mecanum_hil.firmware_sim.electrical import TWO_PI, MotorModel, Readings, Thermal, readings
from mecanum_hil.firmware_sim.mechanics import TorqueLaw
from mecanum_hil.firmware_sim.states import StateMachine
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.protocol import AxisError, AxisState, ControlMode, InputMode

_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
_FAST_INPUTS = frozenset({InputMode.PASSTHROUGH, InputMode.VEL_RAMP})
VEL_LIMIT_TOLERANCE = 1.2
"""The firmware's overspeed bound, as a multiple of vel_limit (vel_limit_tolerance)."""
INTEGRATOR_DECAY = 0.99
"""The firmware's decay of the velocity integrator per control cycle while the torque is
limited."""
CONTROL_CYCLE = 1.0 / 8000.0
"""The firmware's control loop period [s]."""
POWER_BANDWIDTH = 20.0
"""[rad/s] the firmware's first-order filter of the powers it reports (Get_Powers), its
electrical_power_bandwidth and mechanical_power_bandwidth."""


@dataclass
class AxisParams:
    """The drive's configuration [rev/s, rev/s^2, counts/rev, s]; None: watchdog off."""

    vel_limit: float
    vel_ramp_rate: float
    counts_per_rev: int
    watchdog_timeout: float | None
    drive: config.Drive | None = None

    @classmethod
    def of(cls, drive: config.Drive) -> AxisParams:
        return cls(
            drive.vel_limit,
            drive.vel_ramp_rate,
            drive.counts_per_rev,
            drive.watchdog_timeout,
            drive,
        )


class Axis:
    """One axis: frames in through the handlers; each physics step :meth:`law`, then the
    drivetrain, then :meth:`settle`."""

    def __init__(
        self, node: int, params: AxisParams, inertia: float, integrates: bool = True
    ) -> None:
        """``inertia``: what the motor drives, at its shaft [kg m^2] (the drivetrain's);
        ``integrates``: whether the loop's integrator acts (not on the kinematic plant's ideal
        loop)."""
        drive = params.drive or config.Drive()
        self.node = node
        self.params = params
        self.motor = MotorModel.of(drive)
        self.inertia_rev = inertia * TWO_PI
        """The driven inertia as the firmware counts it [Nm/(rev/s^2)]."""
        self.integrates = integrates
        self.saved = Settings.of(drive)
        self.saved.vel_limit = params.vel_limit
        self.saved.vel_ramp_rate = params.vel_ramp_rate
        self.states = StateMachine(drive.calibration_time, drive.homing_time, drive.calibrated)
        self.control = Controller(self.saved.copy())
        self.velocity = 0.0
        """The motor's speed [rev/s] (the encoder's velocity estimate)."""
        self.offset = 0.5 / params.counts_per_rev
        """Encoder estimate minus shaft angle [rev]: a wheel at rest sits inside a count, not on
        its edge (starting on an edge would bias every later, truncated, estimate by half a
        count against the first one); Set_Absolute_Position and Reboot move it."""
        self.position = self.offset
        """The encoder's position estimate [rev]."""
        self.torque = 0.0
        """The torque the motor made over the last step [Nm]."""
        self.mean_velocity = 0.0
        """The mean speed over the last step [rev/s]: the one the torque's power is taken at."""
        self.integrator = 0.0
        """The velocity loop's integrator [Nm]."""
        self.powers = (0.0, 0.0)
        """(electrical, mechanical) power as the firmware filters it for Get_Powers [W]."""
        self._power_filter = (0.0, 0.0)
        self._copper_per_nm2 = self.motor.copper_loss(1.0 / self.motor.torque_constant)
        """Copper loss per squared torque [W/Nm^2]."""
        """(step, 1 - exp(-POWER_BANDWIDTH step)): the filter's gain at the last step."""
        self.thermal = Thermal()
        self._thermal_at = 0.0
        self.last_frame = 0.0
        self.watchdog_enabled = params.watchdog_timeout is not None
        self.watchdog_timeout = params.watchdog_timeout
        """[s] (axis.config.watchdog_timeout); None: never configured."""
        self.disarmed_at: float | None = None
        """When the axis last disarmed itself (watchdog, Estop, overspeed) [s]."""
        self.offline_until: float | None = None
        """While rebooting: the axis neither sends nor handles frames until then [s]."""
        self._law = TorqueLaw()
        self._v_des = 0.0
        self._limited = False
        self.update_mode()

    def configure(self, time_constant: float, vel_ramp_rate: float) -> None:
        """Give the drive another velocity lag [s] (the gain whose loop on the driven inertia
        has that lag) and VEL_RAMP rate [rev/s^2], as if saved in its configuration (a drive set
        up differently from the scenario's ``drive``)."""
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
        self._torque_limit = self.motor.torque_constant * control.settings.current_limit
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
            self.integrator = 0.0
        self.update_mode()
        return accepted

    def set_absolute_position(self, position: float) -> None:
        delta = position - self.position
        self.position = position
        self.offset += delta
        self.control.shift(delta)

    def disarm(self, error: AxisError) -> None:
        self.states.disarm(error)
        self._armed = self._fast = False

    # -- time ----------------------------------------------------------------------------
    def law(self, t: float, dt: float) -> TorqueLaw:
        """The torque law the axis applies from t - dt to t."""
        law = self._law
        if self._armed:
            watchdog = self.watchdog_timeout
            if self.watchdog_enabled and watchdog is not None and t - self.last_frame > watchdog:
                self.disarm(AxisError.WATCHDOG_TIMER_EXPIRED)
                self.disarmed_at = t
            elif abs(self.velocity) > VEL_LIMIT_TOLERANCE * self.control.settings.vel_limit:
                self.disarm(AxisError.VELOCITY_LIMIT_VIOLATION)
                self.disarmed_at = t
        elif self.states.procedure_ends is not None:
            done = self.states.finish_due(t)
            if done is AxisState.HOMING:
                self.set_absolute_position(0.0)
        control = self.control
        settings = control.settings
        law.limit = self._torque_limit
        if self._fast:
            feed_forward = control.input_torque
            if self._ramped:
                step = settings.vel_ramp_rate * dt
                change = self._target - control.vel_setpoint
                step = step if change > step else -step if change < -step else change
                control.vel_setpoint += step
                feed_forward += step / dt * settings.traj_inertia
            else:
                control.vel_setpoint = self._target
            self._velocity_law(control.vel_setpoint, feed_forward, dt)
        elif self._armed:
            control.update(t, dt)
            if self._torque_mode:
                # Torque control, its speed bounded the firmware's way (limitVel).
                limit, gain, speed = settings.vel_limit, settings.vel_gain, self.velocity
                torque = max(
                    (-limit - speed) * gain, min((limit - speed) * gain, control.torque_setpoint)
                )
                law.powered, law.gain, law.offset, law.target = True, 0.0, torque, 0.0
            else:
                self._velocity_law(
                    control.velocity_command(self.position), control.torque_setpoint, dt
                )
        else:
            control.vel_setpoint = 0.0
            law.powered, law.gain, law.offset, law.target = False, -settings.vel_gain, 0.0, 0.0
        return law

    def _velocity_law(self, v_des: float, feed_forward: float, dt: float) -> None:
        """tau = vel_gain (v_des - v) + integrator + feed-forward, the integrator's growth over
        the step taken at its end (implicit, as the loop at 8 kHz is to a physics step)."""
        law, settings = self._law, self.control.settings
        gain = settings.vel_gain
        self._v_des = v_des
        if self.integrates:
            gain += settings.vel_integrator_gain * dt
            offset = gain * v_des + self.integrator + feed_forward
        else:
            offset = gain * v_des + feed_forward
        law.powered, law.gain, law.offset, law.target = True, -gain, offset, v_des

    def settle(self, speed: float, angle: float, torque: float, mean: float, dt: float) -> None:
        """Take the drivetrain's step: the motor's speed [rev/s], shaft angle [rev], the torque
        it made [Nm] and its mean speed [rev/s]; the integrator follows the loop."""
        self.velocity = speed
        self.position = angle + self.offset
        self.mean_velocity = mean
        law = self._law
        self.torque = torque if law.powered else 0.0
        if self.integrates and law.powered and law.gain < 0.0:
            limited = abs(law.offset + law.gain * speed) >= law.limit
            if limited:
                self.integrator *= INTEGRATOR_DECAY ** (dt / CONTROL_CYCLE)
            else:
                self.integrator += (
                    self.control.settings.vel_integrator_gain * dt * (self._v_des - speed)
                )
        elif not law.powered:
            self.integrator = 0.0
        step, gain = self._power_filter
        if step != dt:
            gain = 1.0 - math.exp(-POWER_BANDWIDTH * dt)
            self._power_filter = (dt, gain)
        torque = self.torque
        mechanical_now = torque * mean * TWO_PI
        electrical_now = mechanical_now + self._copper_per_nm2 * torque * torque
        electrical, mechanical = self.powers
        self.powers = (
            electrical + gain * (electrical_now - electrical),
            mechanical + gain * (mechanical_now - mechanical),
        )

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
        self.offset -= self.position
        self.position = 0.0
        self.torque = 0.0
        self.integrator = 0.0
        self.offline_until = t + restart_time
        self.last_frame = t
        self.update_mode()
