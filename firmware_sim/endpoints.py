"""The simulated drive's endpoints over CAN (RxSdo / TxSdo), as the firmware serves them.

The drive serves the entries of :data:`mecanum.endpoints.FIRMWARE_0_6_10` (the build it
reports in Get_Version): a read (Opcode 0) is answered with TxSdo carrying the value, a write
(Opcode 1) sets it, unanswered, with what the matching CAN command would do. An endpoint ID the
drive does not serve, a write to a read-only one or a value outside its table is not acted on
(counted, as the firmware's failed requests are invisible on the bus).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from mecanum_hil.firmware_sim.axis import Axis
from mecanum_hil.mecanum import endpoints
from mecanum_hil.mecanum.endpoints import FIRMWARE_0_6_10, OPCODE_READ, OPCODE_WRITE, Endpoint
from mecanum_hil.mecanum.protocol import ControlMode, InputMode

Getter = Callable[[Axis], float]
Setter = Callable[[Axis, float], str | None]


def _setting(name: str) -> tuple[Getter, Setter]:
    """A controller setting, read and written as Set_Limits / Set_Vel_Gains / ... do."""

    def get(axis: Axis) -> float:
        return float(getattr(axis.control.settings, name))

    def set_(axis: Axis, value: float) -> str | None:
        setattr(axis.control.settings, name, abs(value))
        axis.update_mode()
        return None

    return get, set_


def _mode(control: bool) -> tuple[Getter, Setter]:
    def get(axis: Axis) -> float:
        c = axis.control
        return float(c.control_mode if control else c.input_mode)

    def set_(axis: Axis, value: float) -> str | None:
        c = axis.control
        try:
            modes = (ControlMode(int(value)), c.input_mode) if control else (
                c.control_mode, InputMode(int(value))
            )  # fmt: skip
        except ValueError:
            return "invalid_value"
        apply_controller_mode(axis, *modes)
        return None

    return get, set_


def _read_only(get: Getter) -> tuple[Getter, Setter]:
    return get, lambda axis, value: "sdo_read_only"


def _watchdog_timeout(axis: Axis, value: float) -> str | None:
    axis.watchdog_timeout = value
    return None


def _enable_watchdog(axis: Axis, value: float) -> str | None:
    axis.watchdog_enabled = bool(value)
    return None


def _input_vel(axis: Axis, value: float) -> str | None:
    axis.set_input_vel(value, axis.control.input_torque)
    return None


SERVED: Mapping[str, tuple[Getter, Setter]] = {
    "vbus_voltage": _read_only(lambda a: a.motor.bus_voltage),
    "axis0.active_errors": _read_only(lambda a: float(a.states.active_errors)),
    "axis0.disarm_reason": _read_only(lambda a: float(a.states.disarm_reason)),
    "axis0.current_state": _read_only(lambda a: float(a.state)),
    "axis0.pos_estimate": _read_only(lambda a: a.encoder_estimate()[0]),
    "axis0.vel_estimate": _read_only(lambda a: a.velocity),
    "axis0.config.watchdog_timeout": (lambda a: a.watchdog_timeout or 0.0, _watchdog_timeout),
    "axis0.config.enable_watchdog": (lambda a: float(a.watchdog_enabled), _enable_watchdog),
    "axis0.config.motor.torque_constant": _read_only(lambda a: a.motor.torque_constant),
    endpoints.CURRENT_LIMIT: _setting("current_limit"),
    "axis0.controller.input_vel": (lambda a: a.control.input_vel, _input_vel),
    endpoints.CONTROL_MODE: _mode(control=True),
    endpoints.INPUT_MODE: _mode(control=False),
    "axis0.controller.config.pos_gain": _setting("pos_gain"),
    "axis0.controller.config.vel_gain": _setting("vel_gain"),
    "axis0.controller.config.vel_integrator_gain": _setting("vel_integrator_gain"),
    endpoints.VEL_LIMIT: _setting("vel_limit"),
    "axis0.controller.config.vel_ramp_rate": _setting("vel_ramp_rate"),
    "axis0.controller.config.torque_ramp_rate": _setting("torque_ramp_rate"),
    "axis0.controller.config.inertia": _setting("traj_inertia"),
    "axis0.controller.config.input_filter_bandwidth": _setting("input_filter_bandwidth"),
}
_BY_ID: dict[int, tuple[Endpoint, Getter, Setter]] = {
    FIRMWARE_0_6_10[path].id: (FIRMWARE_0_6_10[path], get, set_)
    for path, (get, set_) in SERVED.items()
}


def apply_controller_mode(axis: Axis, control_mode: ControlMode, input_mode: InputMode) -> None:
    """Set_Controller_Mode, as the firmware applies it: position control holds where the wheel
    is, and the setpoints start from the present motion (no jump to an old setpoint)."""
    control = axis.control
    control.control_mode, control.input_mode = control_mode, input_mode
    holding = control_mode is ControlMode.POSITION_CONTROL
    if holding:
        control.input_pos = control.pos_setpoint = axis.position
        control.move = None
    control.vel_setpoint = axis.velocity if axis.states.armed and not holding else 0.0
    axis.update_mode()


def serve(axis: Axis, opcode: int, endpoint_id: int, raw: int) -> tuple[int, int] | str | None:
    """An RxSdo to ``axis``: (Endpoint_ID, Value) to answer with TxSdo, None when the request
    was carried out unanswered (a write), or the kind of refusal."""
    entry = _BY_ID.get(endpoint_id)
    if entry is None:
        return "sdo_unknown_endpoint"
    endpoint, get, set_ = entry
    if opcode == OPCODE_READ:
        return endpoint_id, endpoints.encode(endpoint, get(axis))
    if opcode == OPCODE_WRITE:
        return set_(axis, endpoints.decode(endpoint, raw))
    return "sdo_opcode"
