"""The CAN Simple codec: golden vectors, strictness, round trips through the DBC."""

import copy
import math
import re
import struct

import can
import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_hil.mecanum import protocol
from mecanum_hil.mecanum.errors import ProtocolError
from mecanum_hil.mecanum.kinematics import Wheel
from mecanum_hil.mecanum.protocol import Codec, Command, WheelScaling, frame_bits, make_id, split_id
from tests.conftest import reference_database

CODEC = Codec()


def test_golden_set_input_vel():
    message = CODEC.encode(Command.SET_INPUT_VEL, 1, {"Input_Vel": -2.5, "Input_Torque_FF": 0.25})
    assert message.arbitration_id == 0x02D and not message.is_extended_id
    assert bytes(message.data) == bytes.fromhex("00 00 20 c0 00 00 80 3e")


def test_heartbeat_layout_of_firmware_0_6():
    signals = {
        "Axis_Error": 0x01000000,
        "Axis_State": 8,
        "Procedure_Result": 3,
        "Trajectory_Done_Flag": 1,
    }
    message = CODEC.encode(Command.HEARTBEAT, 3, signals)
    assert message.arbitration_id == 0x061
    assert bytes(message.data) == struct.pack("<IBBBx", 0x01000000, 8, 3, 1)


def test_encoder_estimates_are_little_endian_floats():
    message = CODEC.encode(
        Command.GET_ENCODER_ESTIMATES, 2, {"Pos_Estimate": 1.5, "Vel_Estimate": -0.75}
    )
    assert message.arbitration_id == 0x049
    assert bytes(message.data) == struct.pack("<ff", 1.5, -0.75)


def test_ids_split_and_join():
    assert make_id(0x3F, 0x1F) == 0x7FF
    assert split_id(0x02D) == (1, 0x0D)
    with pytest.raises(ProtocolError):
        make_id(64, 1)


@pytest.mark.parametrize(
    ("message", "kind", "text"),
    [
        (
            can.Message(arbitration_id=0x02D, data=bytes(5), is_extended_id=False),
            "wrong_length",
            "frame 0x02D (Set_Input_Vel): length 5, expected 8",
        ),
        (
            can.Message(arbitration_id=0x028, data=bytes(8), is_extended_id=False),
            "unknown_id",
            "unknown command 0x08",
        ),
        (
            can.Message(
                arbitration_id=0x029, data=struct.pack("<ff", math.nan, 0), is_extended_id=False
            ),
            "non_finite",
            "Pos_Estimate = nan",
        ),
        (
            can.Message(
                arbitration_id=0x029, data=struct.pack("<ff", 0, math.inf), is_extended_id=False
            ),
            "non_finite",
            "Vel_Estimate = inf",
        ),
        (
            can.Message(arbitration_id=0x0000002D, data=bytes(8), is_extended_id=True),
            "extended_id",
            "29-bit",
        ),
        (can.Message(arbitration_id=0x001, is_error_frame=True), "error_frame", "error frame"),
    ],
)
def test_malformed_frames_are_refused_with_their_kind(message, kind, text):
    with pytest.raises(ProtocolError, match=re.escape(text)) as raised:
        CODEC.decode(message)
    assert raised.value.kind == kind


def test_encode_refuses_non_finite_and_missing_signals():
    with pytest.raises(ProtocolError):
        CODEC.encode(Command.SET_INPUT_VEL, 1, {"Input_Vel": math.nan, "Input_Torque_FF": 0.0})
    with pytest.raises(ProtocolError):
        CODEC.encode(Command.SET_INPUT_VEL, 1, {"Input_Vel": 1.0})
    with pytest.raises(ProtocolError):
        CODEC.encode(Command.SET_AXIS_STATE, 1, {"Axis_Requested_State": -1})


def test_rtr_request_decodes_as_remote():
    frame = CODEC.decode(CODEC.request(Command.GET_ENCODER_ESTIMATES, 4))
    assert frame.remote and frame.node == 4 and frame.command is Command.GET_ENCODER_ESTIMATES


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def _signal_strategy(signal):
    """Values a signal can carry, read from its DBC entry (scaled integers as raw * scale)."""
    if signal.is_float:
        return finite32
    low = -(2 ** (signal.length - 1)) if signal.is_signed else 0
    high = 2 ** (signal.length - 1) - 1 if signal.is_signed else 2**signal.length - 1
    raw = st.integers(low, high)
    if signal.scale == 1 and signal.offset == 0:
        return raw
    return raw.map(lambda r: r * signal.scale + signal.offset)


SIGNAL_VALUES = {
    command: st.fixed_dictionaries(
        {s.name: _signal_strategy(s) for s in CODEC.message(command).signals}
    )
    for command in Command
}


def test_every_message_of_the_dbc_is_a_command():
    database = cantools.database.load_file(str(protocol.DBC_PATH), strict=True)
    assert {m.frame_id for m in database.messages} == {int(c) for c in Command}
    assert len(Command) == 28  # 0x00..0x1F without 0x08, 0x0A, 0x10, 0x1E


@given(
    st.sampled_from(list(Command)).flatmap(lambda c: st.tuples(st.just(c), SIGNAL_VALUES[c])),
    st.integers(0, 63),
)
def test_round_trip_every_message(command_and_signals, node):
    command, signals = command_and_signals
    frame = CODEC.decode(CODEC.encode(command, node, signals))
    assert frame.node == node and frame.command is command
    assert dict(frame.signals) == signals


@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_any_payload_on_any_id_decodes_or_is_refused(can_id, data):
    message = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
    try:
        frame = CODEC.decode(message)
    except ProtocolError as exc:
        assert exc.kind in {"unknown_id", "wrong_length", "non_finite"}
    else:
        assert all(math.isfinite(v) for v in frame.signals.values())


@given(
    st.floats(-200, 200, allow_nan=False), st.sampled_from(list(Wheel)), st.sampled_from([1.0, 7.5])
)
def test_wheel_scaling_round_trip(rad_s, wheel, gear):
    scaling = WheelScaling(gear, (1, -1, -1, 1))
    rev = scaling.to_motor(wheel, rad_s)
    assert math.isclose(abs(rev), abs(rad_s) * gear / (2 * math.pi), rel_tol=1e-12, abs_tol=1e-12)
    assert math.isclose(scaling.to_wheel(wheel, rev), rad_s, rel_tol=1e-12, abs_tol=1e-9)


def test_frame_bits_match_the_bus_budget():
    assert frame_bits(8) == 135
    assert frame_bits(0) == 55


@given(st.sampled_from(list(Command)).flatmap(lambda c: st.tuples(st.just(c), SIGNAL_VALUES[c])))
def test_struct_layouts_pack_exactly_what_cantools_packs(command_and_signals):
    command, signals = command_and_signals
    spec = CODEC.message(command)
    ours = bytes(CODEC.encode(command, 0, signals).data)
    assert ours == spec.encode(signals, strict=True)
    assert dict(CODEC.decode(CODEC.encode(command, 0, signals)).signals) == spec.decode(
        ours, decode_choices=False
    )


def test_layouts_cover_the_hot_messages():
    for command in (Command.SET_INPUT_VEL, Command.GET_ENCODER_ESTIMATES, Command.SET_AXIS_STATE):
        assert CODEC.uses_layout(command)
    assert CODEC.uses_layout(Command.HEARTBEAT)  # its 1-bit flag is a masked byte


def test_flag_bit_ignores_the_unused_bits_of_its_byte_like_cantools():
    data = bytes.fromhex("0000000108007f00")  # flag byte 0x7f: bit 48 set, bits 49-54 noise
    message = can.Message(arbitration_id=0x001, data=data, is_extended_id=False)
    decoded = dict(CODEC.decode(message).signals)
    assert decoded == CODEC.message(Command.HEARTBEAT).decode(data, decode_choices=False)
    assert decoded["Trajectory_Done_Flag"] == 1


def test_layout_refuses_out_of_range_integers():
    with pytest.raises(ProtocolError, match=r"outside 0\.\.4294967295"):
        CODEC.encode(Command.SET_AXIS_STATE, 1, {"Axis_Requested_State": 2**32})
    with pytest.raises(ProtocolError):
        CODEC.encode(Command.SET_AXIS_STATE, 1, {"Axis_Requested_State": 1.5})
    with pytest.raises(ProtocolError):
        CODEC.encode(Command.SET_INPUT_VEL, 1, {"Input_Vel": 1e39, "Input_Torque_FF": 0.0})


def test_encode_refuses_what_is_not_a_signal_value():
    with pytest.raises(ProtocolError, match="unknown signals") as raised:
        CODEC.encode(Command.SET_AXIS_STATE, 1, {"Axis_Requested_State": 8, "Extra": 1})
    assert raised.value.kind == "out_of_range"
    with pytest.raises(ProtocolError, match="Input_Vel") as raised:
        CODEC.encode(Command.SET_INPUT_VEL, 1, {"Input_Vel": "fast", "Input_Torque_FF": 0.0})
    with pytest.raises(ProtocolError, match="not in the DBC") as raised:
        CODEC.encode(0x08, 1, {})  # type: ignore[arg-type]
    assert raised.value.kind == "unknown_id"
    with pytest.raises(ProtocolError, match="Velocity_Limit = inf") as raised:
        CODEC.encode(Command.SET_LIMITS, 1, {"Velocity_Limit": math.inf, "Current_Limit": 1.0})
    assert raised.value.kind == "non_finite"


@pytest.mark.parametrize("fill_slots", [True, False], ids=["slots", "constructor"])
def test_frames_are_python_can_messages_whose_copies_are_independent(fill_slots, monkeypatch):
    monkeypatch.setattr(protocol, "_FILL_SLOTS", fill_slots and protocol._FILL_SLOTS)
    signals = {"Input_Vel": 1.0, "Input_Torque_FF": 0.0}
    message = CODEC.encode(Command.SET_INPUT_VEL, 2, signals, 4.5)
    reference = can.Message(
        timestamp=4.5, arbitration_id=0x04D, is_extended_id=False, data=bytes(message.data)
    )
    assert message.equals(reference, timestamp_delta=0.0)
    assert isinstance(message.data, bytearray) and message.dlc == 8 and message.is_rx
    duplicate = copy.deepcopy(message)
    assert duplicate.equals(message, timestamp_delta=0.0) and duplicate is not message
    duplicate.data[0] ^= 0xFF
    assert bytes(message.data) == bytes(reference.data)
    for slot in can.Message.__slots__:  # a python-can slot we do not fill would raise here
        if slot != "__weakref__":
            assert getattr(duplicate, slot) == getattr(message, slot) or slot == "data"


def _layout(message, prefix=""):
    signals = sorted(
        (
            s.name,
            s.start,
            s.length,
            s.byte_order,
            s.is_signed,
            s.is_float,
            s.scale,
            s.offset,
            s.is_multiplexer,
            tuple(sorted((int(k), str(v)) for k, v in (s.choices or {}).items())),
        )
        for s in message.signals
    )
    return message.frame_id, message.name.removeprefix(prefix), message.length, signals


def test_every_layout_equals_the_reference_dbc_of_firmware_0_6_10():
    reference = reference_database()
    theirs = {
        m.frame_id: _layout(m, "Axis0_") for m in reference.messages if m.name.startswith("Axis0_")
    }
    ours = {
        m.frame_id: _layout(m) for m in cantools.database.load_file(str(protocol.DBC_PATH)).messages
    }
    assert len(theirs) == 28
    assert ours == theirs


def _data(can_id, data):
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_lengths_the_firmware_accepts_decode():
    # Set_Axis_State with 4 bytes (ODrive's ROS 2 driver), node 2: CLOSED_LOOP_CONTROL.
    frame = CODEC.decode(_data(0x047, struct.pack("<I", 8)))
    assert frame.command is Command.SET_AXIS_STATE and frame.signals == {"Axis_Requested_State": 8}
    frame = CODEC.decode(_data(0x038, b""))  # Clear_Errors without Identify, node 1
    assert frame.command is Command.CLEAR_ERRORS and frame.signals == {"Identify": 0}
    for can_id in (0x034, 0x020, 0x03D, 0x026):  # Get_Iq, Get_Version, Get_Powers, Address
        frame = CODEC.decode(_data(can_id, b""))
        assert frame.remote and frame.node == 1 and frame.command == can_id & 0x1F
    for dlc in (0, 3, 8):
        message = can.Message(
            arbitration_id=0x037, is_remote_frame=True, dlc=dlc, is_extended_id=False
        )
        assert CODEC.decode(message).remote


@pytest.mark.parametrize(
    ("can_id", "data"),
    [
        (0x047, bytes(5)),  # Set_Axis_State: 4 or 8 bytes, nothing else
        (0x047, b""),
        (0x038, bytes(2)),  # Clear_Errors: 0 or 1
        (0x02D, bytes(4)),  # Set_Input_Vel keeps its 8
        (0x021, b""),  # a heartbeat is not a request
        (0x02C, b""),  # nor is Set_Input_Pos
    ],
)
def test_other_lengths_stay_refused(can_id, data):
    with pytest.raises(ProtocolError) as raised:
        CODEC.decode(_data(can_id, data))
    assert raised.value.kind == "wrong_length"
