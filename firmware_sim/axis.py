"""One ODrive-like axis: state machine, velocity loop, ramp, limits, encoder, watchdog.

Motor units throughout: [rev], [rev/s]. The velocity loop is a first-order lag with time
constant ``tau`` behind the (ramped, limited) setpoint. In IDLE the motor is unpowered and the
wheel coasts to rest with the same lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum import config
from mecanum.protocol import AxisError, AxisState, Command, ControlMode, Frame, InputMode

_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
_SET_INPUT_VEL = Command.SET_INPUT_VEL


@dataclass
class AxisParams:
    """The drive's configuration [s, rev/s, rev/s^2, counts/rev]."""

    time_constant: float
    vel_limit: float
    vel_ramp_rate: float
    counts_per_rev: int
    watchdog_timeout: float

    @classmethod
    def of(cls, drive: config.Drive) -> AxisParams:
        return cls(
            drive.velocity_time_constant,
            drive.vel_limit,
            drive.vel_ramp_rate,
            drive.counts_per_rev,
            drive.watchdog_timeout,
        )


class Axis:
    """One axis: frames in through :meth:`handle`, time through :meth:`advance`."""

    def __init__(self, node: int, params: AxisParams) -> None:
        self.node = node
        self.params = params
        self.state = AxisState.IDLE
        self.control_mode = ControlMode.POSITION_CONTROL  # the firmware's default
        self.input_mode = InputMode.PASSTHROUGH
        self.input_vel = 0.0
        self.setpoint = 0.0
        self.velocity = 0.0
        self.position = 0.5 / params.counts_per_rev
        """[rev]; a wheel at rest sits inside a count, not on its edge: starting on an edge would
        bias every later (truncated) estimate by half a count against the first one."""
        self.errors = AxisError.NONE
        self.disarm_reason = AxisError.NONE
        self.current_limit = 10.0
        self.last_frame = 0.0
        self.watchdog_enabled = True
        self.disarmed_at: float | None = None
        """When the axis last disarmed itself (watchdog or Estop) [s]."""
        self.disturbance = 0.0
        """Actuation noise added to the velocity the loop achieves [rev/s] (only while armed)."""
        self._lag_dt = -1.0
        self._lag = 0.0
        self._update_mode()

    def _update_mode(self) -> None:
        """Derived flags, recomputed when a frame changes them rather than every tick."""
        self._armed = self.state is _CLOSED_LOOP
        self._follows_velocity = self._armed and self.control_mode is ControlMode.VELOCITY_CONTROL
        self._ramped = self.input_mode is InputMode.VEL_RAMP
        limit = self.params.vel_limit
        self._target = max(-limit, min(limit, self.input_vel))

    def handle(self, frame: Frame, t: float) -> bool:
        """Apply a host frame addressed to this node; every such frame feeds the watchdog.

        Returns False for a value the drive does not accept (an unknown state or mode).
        """
        self.last_frame = t
        command, signals = frame.command, frame.signals
        accepted = True
        if command is _SET_INPUT_VEL:  # the frame of every period: only the target changes
            self.input_vel = float(signals["Input_Vel"])
            limit = self.params.vel_limit
            self._target = max(-limit, min(limit, self.input_vel))
            return True
        if command is Command.SET_AXIS_STATE:
            requested = int(signals["Axis_Requested_State"])
            if requested == _CLOSED_LOOP:
                if not self.errors:
                    self.state = _CLOSED_LOOP
                    self.setpoint = self.velocity
                    self.input_vel = 0.0
            elif requested == AxisState.IDLE:
                self.state = AxisState.IDLE
            else:
                accepted = False
        elif command is Command.SET_CONTROLLER_MODE:
            try:
                control_mode = ControlMode(int(signals["Control_Mode"]))
                input_mode = InputMode(int(signals["Input_Mode"]))
            except ValueError:
                accepted = False
            else:
                self.control_mode, self.input_mode = control_mode, input_mode
        elif command is Command.SET_LIMITS:
            self.params.vel_limit = abs(float(signals["Velocity_Limit"]))
            self.current_limit = float(signals["Current_Limit"])
        elif command is Command.CLEAR_ERRORS:
            self.errors = AxisError.NONE
        elif command is Command.ESTOP:
            self._disarm(AxisError.ESTOP_REQUESTED)
        self._update_mode()
        return accepted

    def _disarm(self, error: AxisError) -> None:
        self.errors |= error
        self.disarm_reason = error
        self.state = AxisState.IDLE
        self._update_mode()

    def advance(self, t: float, dt: float) -> None:
        """Integrate from t - dt to t."""
        watchdog = self.params.watchdog_timeout
        if self._armed and self.watchdog_enabled and t - self.last_frame > watchdog:
            self._disarm(AxisError.WATCHDOG_TIMER_EXPIRED)
            self.disarmed_at = t
        if self._follows_velocity:
            if self._ramped:
                step = self.params.vel_ramp_rate * dt
                change = self._target - self.setpoint
                self.setpoint += step if change > step else -step if change < -step else change
            else:
                self.setpoint = self._target
        elif not self._armed:
            self.setpoint = 0.0  # unpowered: the wheel coasts to rest
        achieved = self.setpoint + self.disturbance if self._armed else 0.0
        if dt != self._lag_dt:
            self._lag_dt = dt
            self._lag = 1.0 - math.exp(-dt / self.params.time_constant)
        previous = self.velocity
        self.velocity = previous + (achieved - previous) * self._lag
        self.position += 0.5 * (previous + self.velocity) * dt

    def encoder_estimate(self) -> tuple[float, float]:
        """(Pos_Estimate [rev], quantized to the encoder's counts; Vel_Estimate [rev/s])."""
        cpr = self.params.counts_per_rev
        return math.floor(self.position * cpr) / cpr, self.velocity
