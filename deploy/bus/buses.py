"""Bus plumbing: opening interfaces, and a tap that sees every frame a node sends."""

from __future__ import annotations

import errno
import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from mecanum_hil.deploy.bus.datagram import HOST_CHANNEL
from mecanum_hil.mecanum.errors import BusError, ConfigError

SLCAN = "mecanum-slcan"
DATAGRAM = "mecanum-datagram"
"""The project's python-can interfaces, as registered (pyproject.toml's can.interface entry
points): python-can's own names (slcan, udp_multicast) stay python-can's."""


def open_bus(interface: str, channel: str, bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """Open a python-can bus, turning its errors into a one-line ConfigError.

    ``bitrate`` [bit/s] is set by interfaces that set it themselves (slcan); a SocketCAN
    device's bitrate is set by ``ip link`` (deploy/can-up.sh).
    """
    try:
        if interface == "slcan":  # the project's slcan host, over python-can's own
            return can.Bus(interface=SLCAN, channel=channel, bitrate=bitrate, ignore_config=True)
        if interface in ("datagram", "datagram-host"):  # --realtime's two-node bus
            if interface == "datagram-host":
                channel = HOST_CHANNEL
            return can.Bus(interface=DATAGRAM, channel=channel, ignore_config=True)
        if interface == "virtual":
            return FilteredVirtualBus(channel, **kwargs)
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
        if interface == "remote":
            return RemoteLinkBus(bus)
        return QueueWaitingBus(bus) if interface == "socketcan" else bus
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(
            f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}"
        ) from None


def unique_channel(prefix: str = "mecanum-hil") -> str:
    """A virtual-bus channel name no other run uses."""
    return f"{prefix}-{uuid.uuid4().hex[:12]}"


Tap = Callable[[can.Message], None]


class FilteredVirtualBus(VirtualBus):  # type: ignore[misc]
    """python-can's virtual bus, whose receive without waiting looks past the frames its filters
    reject.

    python-can applies a virtual bus's filters in ``BusABC.recv``: with ``timeout=0`` it takes
    one frame from the queue and, when the filters reject it, returns None at once, although
    frames they pass may wait behind it. A reader that takes None for an empty queue (every
    node's drain) then falls a frame behind for each frame of another device on the bus. Here
    a zero timeout looks at every frame waiting when it was called, at most: frames that keep
    arriving cannot hold the caller (they are the next call's).
    """

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout is None or timeout > 0:
            return super().recv(timeout)  # python-can goes on past a rejected frame until then
        for _ in range(max(1, self.queue.qsize())):  # one frame taken from the queue each
            message = super().recv(0.0)
            if message is not None:
                return message
        return None


class ForwardingBus(can.BusABC):  # type: ignore[misc]
    """A bus in front of ``inner`` (a tap, faults): filters set on it are set on ``inner``.

    On SocketCAN that puts them in the kernel (CAN_RAW_FILTER): a frame they reject never
    reaches the process, however many arrive; elsewhere python-can applies them in ``inner``.
    """

    inner: can.BusABC

    def _bind(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.channel_info = getattr(inner, "channel_info", "unknown")

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        self.inner.set_filters(filters)

    @property
    def filters(self) -> can.typechecking.CanFilters | None:
        return self.inner.filters

    @filters.setter
    def filters(self, filters: can.typechecking.CanFilters | None) -> None:
        self.set_filters(filters)

    def set_filters(self, filters: can.typechecking.CanFilters | None = None) -> None:
        self._filters = None  # nothing filtered twice: ``inner`` applies them
        self._apply_filters(filters)


LOST_INTERFACE = frozenset((errno.ENETDOWN, errno.ENODEV, errno.ENXIO))
"""What a send on an interface that went down (or vanished) fails with."""


class QueueWaitingBus(ForwardingBus):
    """SocketCAN: a full transmit queue is waited out within the send's ``timeout``; a lost
    interface is a BusError.

    The kernel refuses a frame with ENOBUFS while the interface's queue is full (a burst on a
    slow link, an slcan device's queue of 10); python-can raises at once. With a timeout, the
    send tries again until the queue has drained enough or the timeout has passed. A send on an
    interface that is down fails with ENETDOWN, and the first one takes the error the kernel
    had for the socket's next receive: without a BusError here, a node that counts failed sends
    and goes on (the simulated drives) would never learn that its interface is gone.
    """

    RETRY_WAIT = 0.0002
    """[s] Between two attempts: about two frames' time at 1 Mbit/s."""

    def __init__(self, inner: can.BusABC) -> None:
        self._bind(inner)
        super().__init__(channel=self.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self.inner.send(msg, timeout)
                return
            except can.CanOperationError as exc:
                if exc.error_code in LOST_INTERFACE:
                    raise BusError(f"{self.channel_info}: {exc}") from exc
                full = exc.error_code == errno.ENOBUFS
                if not full or deadline is None or time.monotonic() >= deadline:
                    raise
            time.sleep(self.RETRY_WAIT)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)  # ``inner`` applies the filters: no second pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), True

    def fileno(self) -> int:
        return int(self.inner.fileno())

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class RemoteLinkBus(ForwardingBus):
    """python-can-remote: a bus server that is gone (its process died) is a bus error.

    The client raises the socket's own errors (``ConnectionResetError``, ``BrokenPipeError``)
    or its websocket's ``WebsocketClosed``, none of them a ``can.CanError``: a refused send is
    a ``CanOperationError`` here, which the drive layer retries and then stops on; a receive
    on a closed link is a BusError naming the server (nothing more can come).
    """

    def __init__(self, inner: can.BusABC) -> None:
        self._bind(inner)
        super().__init__(channel=self.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self.inner.send(msg, timeout)
        except OSError as exc:
            raise can.CanOperationError(f"the bus server is gone: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        from can_remote.websocket import WebsocketClosed

        try:
            return self.inner.recv(timeout), True
        except (OSError, WebsocketClosed) as exc:
            raise BusError(f"{self.channel_info}: the bus server is gone ({exc})") from exc

    def fileno(self) -> int:
        return int(self.inner.fileno())

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class TappedBus(ForwardingBus):
    """Forwards to ``inner``; hands every frame sent (and, optionally, received) to a tap."""

    def __init__(self, inner: can.BusABC, on_send: Tap, on_recv: Tap | None = None) -> None:
        self._bind(inner)
        self.on_send = on_send
        self.on_recv = on_recv
        super().__init__(channel=self.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.on_send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # Not BusABC.recv's loop around _recv_internal: ``inner`` filtered the frame, and a
        # second pass of that loop (a clock read, a log call) on every frame costs the period.
        message = self.inner.recv(timeout)
        if message is not None and self.on_recv is not None:
            self.on_recv(message)
        return message

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class LoopbackServer:
    """python-can-remote's server on 127.0.0.1, an ephemeral port, a private virtual channel."""

    def __init__(self) -> None:
        from can_remote.server import RemoteServer

        logging.getLogger("can_remote").setLevel(logging.WARNING)
        _tolerate_vanished_clients()
        self.channel = unique_channel()
        """The virtual channel behind the server: a bus of this process can join it."""
        self.server = RemoteServer(
            host="127.0.0.1", port=0, interface="virtual", channel=self.channel
        )
        self.url = f"ws://127.0.0.1:{self.server.server_port}/"
        self.thread = threading.Thread(
            target=self.server.serve_forever, name="can-remote", daemon=True
        )
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def _tolerate_vanished_clients() -> None:
    """A client of the server that dies (SIGKILL) resets its socket: python-can-remote's thread
    that forwards frames to it then dies with a traceback and leaves its bus open. Here that
    thread ends quietly, closing its bus, as when the client says goodbye."""
    from can_remote import server

    protocol = server.RemoteServerProtocol
    if getattr(protocol, "_tolerates_vanished_clients", False):
        return
    forward = protocol._send_to_client

    def send_to_client(self: Any) -> None:
        try:
            forward(self)
        except OSError as exc:
            logging.getLogger(__name__).info("bus server: a client vanished (%s)", exc)
            self.running = False
            self.bus.shutdown()

    protocol._send_to_client = send_to_client
    protocol._tolerates_vanished_clients = True
