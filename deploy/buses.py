"""Bus plumbing: opening interfaces, and a tap that sees every frame a node sends."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

import can

from mecanum.errors import ConfigError


def open_bus(interface: str, channel: str, bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """Open a python-can bus, turning its errors into a one-line ConfigError.

    ``bitrate`` [bit/s] is set by interfaces that set it themselves (slcan); a SocketCAN
    device's bitrate is set by ``ip link`` (deploy/can-up.sh).
    """
    try:
        if interface == "slcan":
            from deploy.slcan_host import open_slcan

            return open_slcan(channel, bitrate)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(
            f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}"
        ) from None


def unique_channel(prefix: str = "mecanum-hil") -> str:
    """A virtual-bus channel name no other run uses."""
    return f"{prefix}-{uuid.uuid4().hex[:12]}"


Tap = Callable[[can.Message], None]


class TappedBus(can.BusABC):  # type: ignore[misc]
    """Forwards to ``inner``; hands every frame sent (and, optionally, received) to a tap."""

    def __init__(self, inner: can.BusABC, on_send: Tap, on_recv: Tap | None = None) -> None:
        self.inner = inner
        self.on_send = on_send
        self.on_recv = on_recv
        super().__init__(channel=getattr(inner, "channel_info", "tap"))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.on_send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # Straight to the inner bus: one layer of python-can's recv machinery, not two.
        message = self.inner.recv(timeout)
        if message is not None and self.on_recv is not None:
            self.on_recv(message)
        return message

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()
