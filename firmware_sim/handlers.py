"""What a simulated drive does with each CAN Simple 0.6 message addressed to it.

``COMMANDS`` maps a host command to its handler; a handler returns None when the drive acts on
the frame, or the kind of refusal (counted by the node). ``REPLIES`` maps each message a drive
answers on request (RTR of any length, or an empty data frame) to the signals it sends.

RxSdo is the node's (firmware_sim/endpoints.py: it may answer with TxSdo). Enter_DFU_Mode (and
Reboot's enter_dfu_mode action) is counted and ignored: the simulated drive has no bootloader to
enter. An Address frame that
would give a drive another node ID is counted and ignored too: node IDs are the scenario's.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from mecanum_hil.firmware_sim.axis import Axis
from mecanum_hil.firmware_sim.control import Settings
from mecanum_hil.firmware_sim.endpoints import apply_controller_mode
from mecanum_hil.mecanum.protocol import (
    AxisError,
    AxisState,
    Command,
    ControlMode,
    InputMode,
    RebootAction,
)

FIRMWARE_VERSION = (0, 6, 10, 0)
"""(major, minor, revision, unreleased) reported by Get_Version."""
HARDWARE_VERSION = (6, 2, 0)
"""(major, minor, variant): the hardware of the firmware build whose endpoint table the drive
serves (mecanum.endpoints.FIRMWARE_0_6_10)."""
PROTOCOL_VERSION = 2
SERIAL_BASE = 0x3A5F_2082_0000
"""Serial numbers are this plus the node ID (48 bits)."""

Signals = Mapping[str, float]
Handler = Callable[[Axis, Signals, float], str | None]
_CONTROL_MODES = frozenset(int(m) for m in ControlMode)
_INPUT_MODES = frozenset(int(m) for m in InputMode)


def serial_number(node: int) -> int:
    return SERIAL_BASE + node


def _estop(axis: Axis, signals: Signals, t: float) -> str | None:
    if axis.state is not AxisState.IDLE:
        axis.disarmed_at = t
    axis.disarm(AxisError.ESTOP_REQUESTED)
    return None


def _set_axis_state(axis: Axis, signals: Signals, t: float) -> str | None:
    return None if axis.request_state(int(signals["Axis_Requested_State"]), t) else "state"


def _set_controller_mode(axis: Axis, signals: Signals, t: float) -> str | None:
    control_mode, input_mode = int(signals["Control_Mode"]), int(signals["Input_Mode"])
    if control_mode not in _CONTROL_MODES or input_mode not in _INPUT_MODES:
        return "invalid_value"
    apply_controller_mode(axis, ControlMode(control_mode), InputMode(input_mode))
    return None


def _set_input_pos(axis: Axis, signals: Signals, t: float) -> str | None:
    axis.control.set_input_pos(
        float(signals["Input_Pos"]), float(signals["Vel_FF"]), float(signals["Torque_FF"])
    )
    return None


def _set_input_vel(axis: Axis, signals: Signals, t: float) -> str | None:
    axis.set_input_vel(float(signals["Input_Vel"]), float(signals["Input_Torque_FF"]))
    return None


def _set_input_torque(axis: Axis, signals: Signals, t: float) -> str | None:
    axis.control.input_torque = float(signals["Input_Torque"])
    return None


def _setter(**fields: str) -> Handler:
    """A handler that copies signals into the axis's settings (absolute values: limits)."""

    def handle(axis: Axis, signals: Signals, t: float) -> str | None:
        settings = axis.control.settings
        for attribute, signal in fields.items():
            setattr(settings, attribute, abs(float(signals[signal])))
        axis.update_mode()
        return None

    return handle


def _clear_errors(axis: Axis, signals: Signals, t: float) -> str | None:
    axis.states.clear_errors()  # Identify only blinks the LED
    return None


def _set_absolute_position(axis: Axis, signals: Signals, t: float) -> str | None:
    axis.set_absolute_position(float(signals["Position"]))
    return None


def _ignored(kind: str) -> Handler:
    def handle(axis: Axis, signals: Signals, t: float) -> str | None:
        return kind

    return handle


def _address(axis: Axis, signals: Signals, t: float) -> str | None:
    serial = int(signals["Serial_Number"])
    if serial in (0, serial_number(axis.node)) and int(signals["Node_ID"]) != axis.node:
        return "readdress"
    return None


COMMANDS: dict[Command, Handler] = {
    Command.ESTOP: _estop,
    Command.ADDRESS: _address,
    Command.SET_AXIS_STATE: _set_axis_state,
    Command.SET_CONTROLLER_MODE: _set_controller_mode,
    Command.SET_INPUT_POS: _set_input_pos,
    Command.SET_INPUT_VEL: _set_input_vel,
    Command.SET_INPUT_TORQUE: _set_input_torque,
    Command.SET_LIMITS: _setter(vel_limit="Velocity_Limit", current_limit="Current_Limit"),
    Command.SET_TRAJ_VEL_LIMIT: _setter(traj_vel_limit="Traj_Vel_Limit"),
    Command.SET_TRAJ_ACCEL_LIMITS: _setter(
        traj_accel_limit="Traj_Accel_Limit", traj_decel_limit="Traj_Decel_Limit"
    ),
    Command.SET_TRAJ_INERTIA: _setter(traj_inertia="Traj_Inertia"),
    Command.CLEAR_ERRORS: _clear_errors,
    Command.SET_ABSOLUTE_POSITION: _set_absolute_position,
    Command.SET_POS_GAIN: _setter(pos_gain="Pos_Gain"),
    Command.SET_VEL_GAINS: _setter(vel_gain="Vel_Gain", vel_integrator_gain="Vel_Integrator_Gain"),
    Command.ENTER_DFU_MODE: _ignored("dfu"),
}
"""Reboot is the node's (the axis goes off the bus for a while)."""


def reboot_action(axis: Axis, signals: Signals) -> RebootAction | str:
    """The Reboot action to carry out, or the kind of refusal (only in IDLE, as the firmware)."""
    action = int(signals["Action"])
    if action not in {int(a) for a in RebootAction}:
        return "invalid_value"
    if axis.states.armed or axis.states.procedure_ends is not None:
        return "reboot_not_idle"
    if action == RebootAction.ENTER_DFU_MODE:
        return "dfu"
    if action == RebootAction.SAVE_CONFIGURATION:
        axis.saved = axis.control.settings.copy()  # 0.6 reboots after saving
    elif action == RebootAction.ERASE_CONFIGURATION and axis.params.drive is not None:
        axis.saved = Settings.of(axis.params.drive)
    return RebootAction(action)


def _version(axis: Axis, t: float) -> dict[str, float]:
    major, minor, revision, unreleased = FIRMWARE_VERSION
    hw_major, hw_minor, hw_variant = HARDWARE_VERSION
    return {
        "Protocol_Version": PROTOCOL_VERSION,
        "Hw_Version_Major": hw_major,
        "Hw_Version_Minor": hw_minor,
        "Hw_Version_Variant": hw_variant,
        "Fw_Version_Major": major,
        "Fw_Version_Minor": minor,
        "Fw_Version_Revision": revision,
        "Fw_Version_Unreleased": unreleased,
    }


def heartbeat(axis: Axis, t: float) -> dict[str, float]:
    return {
        "Axis_Error": axis.errors,
        "Axis_State": int(axis.state),
        "Procedure_Result": int(axis.states.result),
        "Trajectory_Done_Flag": int(axis.control.trajectory_done),
    }


def _error(axis: Axis, t: float) -> dict[str, float]:
    states = axis.states
    return {"Active_Errors": int(states.active_errors), "Disarm_Reason": int(states.disarm_reason)}


def _address_reply(axis: Axis, t: float) -> dict[str, float]:
    return {"Node_ID": axis.node, "Serial_Number": serial_number(axis.node)}


def encoder(axis: Axis, t: float) -> dict[str, float]:
    position, velocity = axis.encoder_estimate()
    return {"Pos_Estimate": position, "Vel_Estimate": velocity}


def _iq(axis: Axis, t: float) -> dict[str, float]:
    kt = axis.motor.torque_constant
    return {"Iq_Setpoint": axis.torque_target() / kt, "Iq_Measured": axis.torque / kt}


def _temperature(axis: Axis, t: float) -> dict[str, float]:
    fet, motor = axis.temperatures(t)
    return {"FET_Temperature": fet, "Motor_Temperature": motor}


def _bus(axis: Axis, t: float) -> dict[str, float]:
    reading = axis.readings()
    return {"Bus_Voltage": reading.bus_voltage, "Bus_Current": reading.bus_current}


def _torques(axis: Axis, t: float) -> dict[str, float]:
    return {"Torque_Target": axis.torque_target(), "Torque_Estimate": axis.torque}


def _powers(axis: Axis, t: float) -> dict[str, float]:
    electrical, mechanical = axis.powers  # filtered, as the firmware reports them
    return {"Electrical_Power": electrical, "Mechanical_Power": mechanical}


REPLIES: dict[Command, Callable[[Axis, float], dict[str, float]]] = {
    Command.GET_VERSION: _version,
    Command.HEARTBEAT: heartbeat,
    Command.GET_ERROR: _error,
    Command.ADDRESS: _address_reply,
    Command.GET_ENCODER_ESTIMATES: encoder,
    Command.GET_IQ: _iq,
    Command.GET_TEMPERATURE: _temperature,
    Command.GET_BUS_VOLTAGE_CURRENT: _bus,
    Command.GET_TORQUES: _torques,
    Command.GET_POWERS: _powers,
}
