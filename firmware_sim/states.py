"""The axis state machine of firmware 0.6: requested states, procedures and their results.

A requested state is either entered, run as a procedure (calibrations, homing) that takes a
configured time and ends in IDLE with SUCCESS, or refused. A refusal leaves the state as it was
and says why in Procedure_Result, the way the firmware reports it in the heartbeat:

- CLOSED_LOOP_CONTROL or a procedure while errors are active: DISARMED;
- CLOSED_LOOP_CONTROL before the motor and the encoder offset are calibrated: NOT_CALIBRATED;
- SENSORLESS_CONTROL (no sensorless estimator configured) or a number outside the value table:
  INVALID_STATE.

IDLE during a procedure cancels it (CANCELLED); an axis that disarms itself (watchdog, Estop,
a bad configuration) reports DISARMED. UNDEFINED is "no request" and changes nothing.
"""

from __future__ import annotations

from mecanum_hil.mecanum.protocol import AxisError, AxisState, ProcedureResult

_VALID = frozenset(int(s) for s in AxisState)


class StateMachine:
    """Current state, the running procedure, the last result and the error bits."""

    def __init__(self, calibration_time: float, homing_time: float, calibrated: bool) -> None:
        self.calibration_time = calibration_time
        self.homing_time = homing_time
        self.state = AxisState.IDLE
        self.result = ProcedureResult.SUCCESS
        self.active_errors = AxisError.NONE
        self.disarm_reason = AxisError.NONE
        self.motor_calibrated = calibrated
        self.encoder_calibrated = calibrated
        self.procedure_ends: float | None = None

    @property
    def armed(self) -> bool:
        return self.state is AxisState.CLOSED_LOOP_CONTROL

    @property
    def errors(self) -> int:
        """The heartbeat's Axis_Error: active errors OR the disarm reason."""
        return int(self.active_errors | self.disarm_reason)

    def request(self, requested: int, t: float) -> bool:
        """Apply a Set_Axis_State; True when the request was acted on, False when refused."""
        if requested not in _VALID:
            self.result = ProcedureResult.INVALID_STATE
            return False
        state = AxisState(requested)
        if state is AxisState.UNDEFINED:
            return True
        if state is AxisState.IDLE:
            if self.procedure_ends is not None:
                self.result = ProcedureResult.CANCELLED
            self.procedure_ends = None
            self.state = AxisState.IDLE
            return True
        if self.errors:
            self.result = ProcedureResult.DISARMED
            return False
        if state is AxisState.SENSORLESS_CONTROL:
            self.result = ProcedureResult.INVALID_STATE
            return False
        if state is AxisState.CLOSED_LOOP_CONTROL:
            if not (self.motor_calibrated and self.encoder_calibrated):
                self.result = ProcedureResult.NOT_CALIBRATED
                return False
            self.procedure_ends = None
            self.state = state
            self.result = ProcedureResult.SUCCESS
            return True
        if state is AxisState.STARTUP_SEQUENCE:
            # No start-up actions are configured: the sequence has nothing to do.
            self.procedure_ends = None
            self.state = AxisState.IDLE
            self.result = ProcedureResult.SUCCESS
            return True
        duration = self.homing_time if state is AxisState.HOMING else self.calibration_time
        self.state = state
        self.result = ProcedureResult.BUSY
        self.procedure_ends = t + duration
        return True

    def finish_due(self, t: float) -> AxisState | None:
        """End the procedure if its time has come; returns the procedure that ended."""
        ends = self.procedure_ends
        if ends is None or t < ends - 1e-12:
            return None
        done = self.state
        if done in (AxisState.FULL_CALIBRATION_SEQUENCE, AxisState.MOTOR_CALIBRATION):
            self.motor_calibrated = True
        if done in (AxisState.FULL_CALIBRATION_SEQUENCE, AxisState.ENCODER_OFFSET_CALIBRATION):
            self.encoder_calibrated = True
        self.state = AxisState.IDLE
        self.result = ProcedureResult.SUCCESS
        self.procedure_ends = None
        return done

    def disarm(self, error: AxisError) -> None:
        """The axis stops itself: the error is latched, the state IDLE."""
        self.active_errors |= error
        self.disarm_reason = error
        if self.state is not AxisState.IDLE:
            self.result = ProcedureResult.DISARMED
        self.procedure_ends = None
        self.state = AxisState.IDLE

    def clear_errors(self) -> None:
        self.active_errors = AxisError.NONE
        self.disarm_reason = AxisError.NONE
