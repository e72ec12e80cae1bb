"""ODrive's endpoints over CAN (RxSdo / TxSdo): their IDs by firmware build, their values by type.

A host reads an endpoint with RxSdo (Opcode 0, its Endpoint_ID) and the drive answers with TxSdo
(the Endpoint_ID and its Value); Opcode 1 writes it, unanswered. Value is the endpoint's value in
the frame's four bytes, little-endian: a float32's bits, or an integer. Endpoint IDs belong to
one firmware build: ODrive publishes each release's table (``flat_endpoints.json``: fw_version,
hw_version, and every endpoint's path, id and type), and its own CAN tools check a drive's
Get_Version against the table before they use it. The project carries the entries it uses from
the table of firmware 0.6.10 on hardware 6.2.0, which the simulated drives report; for another
build, ``controller.endpoints`` names that build's flat_endpoints.json.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from mecanum_hil.mecanum.errors import ConfigError

OPCODE_READ = 0
OPCODE_WRITE = 1

Version = tuple[int, int, int]


@dataclass(frozen=True)
class Endpoint:
    id: int
    type: str
    """bool, uint8, uint16, uint32, int32 or float."""


@dataclass(frozen=True)
class EndpointTable:
    """One firmware build's endpoints, by path (``axis0.controller.config.vel_gain``)."""

    fw_version: Version
    hw_version: Version
    endpoints: Mapping[str, Endpoint]

    def __getitem__(self, path: str) -> Endpoint:
        return self.endpoints[path]

    def describe(self) -> str:
        return f"firmware {_dotted(self.fw_version)} on hardware {_dotted(self.hw_version)}"


CONTROL_MODE = "axis0.controller.config.control_mode"
INPUT_MODE = "axis0.controller.config.input_mode"
VEL_LIMIT = "axis0.controller.config.vel_limit"
CURRENT_LIMIT = "axis0.config.motor.current_soft_max"
"""What Set_Limits' Current_Limit sets in 0.6."""

_E = Endpoint
FIRMWARE_0_6_10 = EndpointTable(
    (0, 6, 10),
    (6, 2, 0),
    {
        "vbus_voltage": _E(1, "float"),
        "axis0.active_errors": _E(175, "uint32"),
        "axis0.disarm_reason": _E(176, "uint32"),
        "axis0.current_state": _E(180, "uint8"),
        "axis0.pos_estimate": _E(182, "float"),
        "axis0.vel_estimate": _E(183, "float"),
        "axis0.config.watchdog_timeout": _E(200, "float"),
        "axis0.config.enable_watchdog": _E(201, "bool"),
        "axis0.config.motor.torque_constant": _E(259, "float"),
        CURRENT_LIMIT: _E(271, "float"),
        "axis0.controller.input_vel": _E(368, "float"),
        CONTROL_MODE: _E(382, "uint8"),
        INPUT_MODE: _E(383, "uint8"),
        "axis0.controller.config.pos_gain": _E(384, "float"),
        "axis0.controller.config.vel_gain": _E(385, "float"),
        "axis0.controller.config.vel_integrator_gain": _E(386, "float"),
        VEL_LIMIT: _E(388, "float"),
        "axis0.controller.config.vel_ramp_rate": _E(390, "float"),
        "axis0.controller.config.torque_ramp_rate": _E(391, "float"),
        "axis0.controller.config.inertia": _E(400, "float"),
        "axis0.controller.config.input_filter_bandwidth": _E(401, "float"),
    },
)
"""From ODrive's flat_endpoints.json of firmware 0.6.10, hardware 6.2.0: the entries the stack
uses (the controller's configuration check) and the simulated drive serves."""


def encode(endpoint: Endpoint, value: float) -> int:
    """The Value field [u32] that carries ``value`` for ``endpoint``."""
    if endpoint.type == "float":
        return int(struct.unpack("<I", struct.pack("<f", value))[0])
    number = int(value)
    if endpoint.type == "int32":
        return int(struct.unpack("<I", struct.pack("<i", number))[0])
    return number & 0xFFFFFFFF


def decode(endpoint: Endpoint, raw: int) -> float:
    """The value a Value field [u32] carries for ``endpoint``."""
    packed = struct.pack("<I", int(raw) & 0xFFFFFFFF)
    if endpoint.type == "float":
        return float(struct.unpack("<f", packed)[0])
    if endpoint.type == "int32":
        return float(struct.unpack("<i", packed)[0])
    width = {"bool": 1, "uint8": 1, "uint16": 2}.get(endpoint.type)
    value = int(raw)
    return float(value & ((1 << (8 * width)) - 1) if width else value)


def load(path: str | Path) -> EndpointTable:
    """A flat_endpoints.json as ODrive publishes it, or a one-line ConfigError."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        fw, hw = (_version(data[key]) for key in ("fw_version", "hw_version"))
        entries = {
            name: Endpoint(int(entry["id"]), str(entry["type"]))
            for name, entry in data["endpoints"].items()
            if isinstance(entry, dict) and "id" in entry and entry.get("type") != "function"
        }
    except OSError as exc:
        raise ConfigError(f"controller.endpoints: {path}: cannot read: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(
            f"controller.endpoints: {path}: not an ODrive flat_endpoints.json ({exc})"
        ) from None
    for needed in (CONTROL_MODE, INPUT_MODE, VEL_LIMIT, CURRENT_LIMIT):
        if needed not in entries:
            raise ConfigError(f"controller.endpoints: {path}: no endpoint {needed}")
    return EndpointTable(fw, hw, entries)


def _version(text: str) -> Version:
    parts = tuple(int(p) for p in str(text).split("."))
    if len(parts) != 3:
        raise ValueError(f"version {text!r}")
    return parts[0], parts[1], parts[2]


def _dotted(version: Version) -> str:
    return ".".join(map(str, version))
