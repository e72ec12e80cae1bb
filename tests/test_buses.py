"""The SocketCAN send path's handling of a full transmit queue (ENOBUFS), which python-can's
virtual bus never produces: an interface that refuses a few frames stands in for the kernel;
the virtual bus's receive past the frames its filters reject."""

from __future__ import annotations

import errno
import queue

import can
import pytest

from mecanum_hil.deploy.bus.buses import (
    FilteredVirtualBus,
    QueueWaitingBus,
    open_bus,
    unique_channel,
)
from mecanum_hil.mecanum.errors import BusError


class FullQueue(can.BusABC):  # type: ignore[misc]
    """Refuses the first ``refusals`` sends as the kernel does with a full queue, then sends
    on a virtual bus."""

    def __init__(self, channel: str, refusals: int) -> None:
        self.inner = open_bus("virtual", channel)
        self.refusals = refusals
        self.attempts = 0
        self.channel_info = f"socketcan channel '{channel}'"  # as python-can's names it
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.attempts += 1
        if self.attempts <= self.refusals:
            raise can.CanOperationError(
                "Failed to transmit: No buffer space available", errno.ENOBUFS
            )
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def frame() -> can.Message:
    return can.Message(arbitration_id=0x00D, data=bytes(8), is_extended_id=False)


def test_a_full_queue_is_waited_out_within_the_sends_timeout() -> None:
    channel = unique_channel()
    receiver = open_bus("virtual", channel)
    bus = QueueWaitingBus(FullQueue(channel, refusals=3))
    try:
        bus.send(frame(), timeout=0.5)
        assert bus.inner.attempts == 4
        received = receiver.recv(1.0)
        assert received is not None and received.arbitration_id == 0x00D
    finally:
        bus.shutdown()
        receiver.shutdown()


def test_without_a_timeout_or_past_it_the_full_queue_is_the_senders_error() -> None:
    channel = unique_channel()
    bus = QueueWaitingBus(FullQueue(channel, refusals=10**6))
    try:
        with pytest.raises(can.CanOperationError, match="No buffer space"):
            bus.send(frame())
        assert bus.inner.attempts == 1
        with pytest.raises(can.CanOperationError, match="No buffer space"):
            bus.send(frame(), timeout=0.01)
        assert bus.inner.attempts > 2  # it tried again until the timeout had passed
    finally:
        bus.shutdown()


def test_a_send_on_a_lost_interface_is_a_bus_error_naming_it() -> None:
    class Down(FullQueue):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            self.attempts += 1
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)

    channel = unique_channel()
    bus = QueueWaitingBus(Down(channel, refusals=0))
    try:
        # Not a CanError: a node that counts failed sends and goes on does not swallow it.
        named = rf"socketcan channel '{channel}': Failed to transmit: Network is down"
        with pytest.raises(BusError, match=named):
            bus.send(frame(), timeout=1.0)
        assert bus.inner.attempts == 1
    finally:
        bus.shutdown()


def foreign(can_id: int = 0x141) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes(8), is_extended_id=False)


def test_a_receive_without_waiting_looks_past_the_frames_the_filters_reject() -> None:
    channel = unique_channel()
    sender, reader = open_bus("virtual", channel), open_bus("virtual", channel)
    try:
        assert isinstance(reader, FilteredVirtualBus)
        reader.set_filters([{"can_id": 0x00D, "can_mask": 0x7FF, "extended": False}])
        for message in (foreign(), foreign(0x12345), frame(), foreign(), frame(), foreign()):
            sender.send(message)
        received = [reader.recv(0.0), reader.recv(0.0), reader.recv(0.0)]
        assert [m.arbitration_id if m else None for m in received] == [0x00D, 0x00D, None]
        assert reader.queue.empty()  # the rejected ones taken too, the last by the None
        sender.send(foreign())
        assert reader.recv(0.05) is None  # a wait goes on past them as python-can's does
    finally:
        sender.shutdown()
        reader.shutdown()


class Endless(queue.Queue[can.Message]):
    """A queue whose frames come back as soon as they are taken: a device sending faster than
    the reader reads."""

    def get(self, block: bool = True, timeout: float | None = None) -> can.Message:
        message = super().get(block, timeout)
        self.put(message)
        return message


def test_frames_that_keep_arriving_do_not_hold_a_receive_without_waiting() -> None:
    reader = open_bus("virtual", unique_channel())
    try:
        assert isinstance(reader, FilteredVirtualBus)
        reader.set_filters([{"can_id": 0x00D, "can_mask": 0x7FF, "extended": False}])
        endless: Endless = Endless()
        reader.channel[reader.channel.index(reader.queue)] = endless
        reader.queue = endless
        for _ in range(3):
            reader.queue.put(foreign())
        assert reader.recv(0.0) is None  # the three waiting looked at, then the next call's
        reader.queue.put(frame())
        received = [reader.recv(0.0) for _ in range(2)]
        assert [m.arbitration_id if m else None for m in received] == [0x00D, 0x00D]
    finally:
        reader.shutdown()
