"""The two-node datagram bus of --realtime: frames both ways, filters, the join, a gone peer."""

import socket

import can
import pytest

from mecanum_hil.deploy.bus.buses import open_bus
from mecanum_hil.deploy.bus.datagram import DatagramHost
from mecanum_hil.mecanum.protocol import Codec, Command


@pytest.fixture
def ends():
    host = DatagramHost()
    controller = open_bus("datagram", host.url)
    yield host, controller
    controller.shutdown()
    host.shutdown()


def test_frames_cross_both_ways_as_sent(ends):
    host, controller = ends
    codec = Codec()
    assert host.recv(0.0) is None  # the hello joined the controller: not a frame
    command = codec.encode(Command.SET_INPUT_VEL, 2, {"Input_Vel": 1.5, "Input_Torque_FF": 0.0})
    controller.send(command)
    received = host.recv(1.0)
    assert received.arbitration_id == command.arbitration_id
    assert codec.decode(received).signals["Input_Vel"] == 1.5
    remote = can.Message(arbitration_id=0x029, is_extended_id=False, is_remote_frame=True, dlc=8)
    extended = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02")
    for message in (remote, extended):
        host.send(message)
        got = controller.recv(1.0)
        assert got.arbitration_id == message.arbitration_id
        assert got.is_remote_frame == message.is_remote_frame
        assert got.is_extended_id == message.is_extended_id
        assert got.dlc == message.dlc and bytes(got.data) == bytes(message.data)
    assert controller.recv(0.0) is None and controller.recv(0.01) is None


def test_filters_apply_and_strangers_are_not_heard(ends):
    host, controller = ends
    host.recv(0.0)
    controller.set_filters([{"can_id": 0x029, "can_mask": 0x7FF}])
    host.send(can.Message(arbitration_id=0x049, is_extended_id=False, data=b"\x00"))
    host.send(can.Message(arbitration_id=0x029, is_extended_id=False, data=b"\x07"))
    assert controller.recv(1.0).arbitration_id == 0x029
    # A datagram from another socket reaches neither the controller (connected to the drives)
    # nor the drives as a frame (not a frame's size).
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.sendto(b"\x00" * 5, ("127.0.0.1", int(host.url.rsplit(":", 1)[1])))
    stranger.close()
    assert host.recv(0.05) is None


def test_frames_before_the_join_reach_no_one_and_a_gone_peer_is_an_error():
    host = DatagramHost()
    host.send(can.Message(arbitration_id=0x001, is_extended_id=False, data=b"\x00"))
    controller = open_bus("datagram", host.url)
    assert controller.recv(0.05) is None  # the heartbeat before the join reached no one
    host.shutdown()
    controller.send(can.Message(arbitration_id=0x00C, is_extended_id=False, data=b"\x00"))
    with pytest.raises(can.CanOperationError):
        controller.recv(0.1)  # the kernel's refusal: the drives' port is closed
    controller.shutdown()


def test_a_bad_address_is_one_line():
    from mecanum_hil.mecanum.errors import ConfigError

    with pytest.raises(ConfigError, match=r"127\.0\.0\.1 only"):
        open_bus("datagram", "udp://10.0.0.1:5000")
