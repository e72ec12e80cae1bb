"""The project's python-can interfaces, registered as entry points: ``can.Bus`` opens them by
name, python-can's own names stay python-can's."""

import can
import pytest

from mecanum_hil.deploy.bus.datagram import DatagramBus
from mecanum_hil.deploy.slcan.host import SerialLineBus
from mecanum_hil.mecanum.protocol import Codec, Command


def _command() -> can.Message:
    return Codec().encode(Command.SET_INPUT_VEL, 3, {"Input_Vel": -2.25, "Input_Torque_FF": 0.0})


def test_mecanum_datagram_opens_both_ends_by_name():
    host = can.Bus(interface="mecanum-datagram", channel="host", ignore_config=True)
    controller = can.Bus(interface="mecanum-datagram", channel=host.url, ignore_config=True)
    try:
        assert isinstance(host, DatagramBus) and isinstance(controller, DatagramBus)
        controller.send(_command())
        received = host.recv(2.0)
        assert received is not None and received.arbitration_id == 3 << 5 | 0x0D
        assert Codec().decode(received).signals["Input_Vel"] == -2.25
    finally:
        controller.shutdown()
        host.shutdown()


def test_mecanum_datagram_refuses_an_address_off_loopback():
    with pytest.raises(ValueError, match=r"127\.0\.0\.1 only"):
        can.Bus(interface="mecanum-datagram", channel="udp://10.0.0.1:4000", ignore_config=True)


def test_mecanum_slcan_reads_its_own_line_back_over_a_loop():
    # pyserial's loop:// returns what is written: the frame's line comes back as a frame, the
    # adapter commands python-can sends on opening come back as answers, not frames.
    bus = can.Bus(interface="mecanum-slcan", channel="loop://", bitrate=500_000, ignore_config=True)
    try:
        assert isinstance(bus, SerialLineBus)
        bus.send(_command())
        received = bus.recv(2.0)
        assert received is not None and received.arbitration_id == 3 << 5 | 0x0D
        assert bytes(received.data) == bytes(_command().data)
        assert bus.recv(0.0) is None
    finally:
        bus.shutdown()


def test_python_can_s_own_slcan_is_python_can_s():
    bus = can.Bus(interface="slcan", channel="loop://", bitrate=500_000, ignore_config=True)
    try:
        assert not isinstance(bus, SerialLineBus)
    finally:
        bus.shutdown()
