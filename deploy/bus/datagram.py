"""A two-node bus between two processes of one machine: one UDP datagram per frame on 127.0.0.1.

What ``--realtime`` runs on between the controller and the simulated drives. python-can-remote's
server (``firmware-sim --serve``) costs each frame a websocket frame (masked byte by byte in
Python on the client's side), three reads, a deep copy into a virtual channel and a wake-up of
one of the server's two threads per direction: measured at 500 Hz, more CPU than both nodes'
own work. Here a frame is one ``sendto`` and one non-blocking ``recv`` in the node's own thread,
and the drives' process has no thread but its loop.

The drives' end (:class:`DatagramHost`) binds a port and announces ``udp://127.0.0.1:PORT``; the
controller's end (:func:`open_datagram`) binds its own, says hello, and from then on each end's
frames reach the other (frames the drives send before the hello reach no one, as on a bus that
nobody has joined yet). Only two nodes: a third host needs ``--serve`` (python-can-remote) or
SocketCAN.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import Any

import can

from mecanum_hil.mecanum.protocol import WireMessage

SCHEME = "udp://"
_FRAME = struct.Struct("<dIBB8s")
"""time [s], arbitration ID, flags, DLC, data padded to 8 bytes."""
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4
_HELLO = b""
"""The controller's join: an empty datagram, never a frame."""
RECEIVE_BUFFER = 1 << 20
"""[bytes] Socket receive buffer: seconds of frames at 1 Mbit/s if a node stalls."""


def _pack(msg: can.Message) -> bytes:
    flags = (
        (_EXTENDED if msg.is_extended_id else 0)
        | (_REMOTE if msg.is_remote_frame else 0)
        | (_ERROR if msg.is_error_frame else 0)
    )
    data = bytes(msg.data or b"")
    return _FRAME.pack(msg.timestamp or time.time(), msg.arbitration_id, flags, msg.dlc, data)


def _unpack(datagram: bytes) -> can.Message:
    timestamp, can_id, flags, dlc, data = _FRAME.unpack(datagram)
    if flags == 0:
        message: can.Message = WireMessage.data_frame(can_id, data[:dlc], timestamp)
        return message
    remote = bool(flags & _REMOTE)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id,
        is_extended_id=bool(flags & _EXTENDED),
        is_remote_frame=remote,
        is_error_frame=bool(flags & _ERROR),
        dlc=dlc,
        data=None if remote else data[:dlc],
    )


class DatagramBus(can.BusABC):  # type: ignore[misc]
    """One end of the two-node datagram bus (see the module); ``peer``: the other end's
    address, None until it says hello (the drives' end)."""

    def __init__(self, sock: socket.socket, peer: tuple[str, int] | None, **kwargs: Any) -> None:
        self._sock = sock
        self._peer = peer
        host, port = sock.getsockname()[:2]
        self.channel_info = f"{SCHEME}{host}:{port}"
        super().__init__(channel=self.channel_info, **kwargs)

    @property
    def url(self) -> str:
        return self.channel_info

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        peer = self._peer
        if peer is None:
            return  # nobody has joined: the frame reaches no one
        try:
            self._sock.sendto(_pack(msg), peer)
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: {exc}", exc.errno) from exc

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame (that passes the filters), or None once ``timeout`` [s] has passed.

        BusABC.recv's generic loop (a clock read, a log call per frame) is left out: a node
        drains its frames each period, thousands a second, most calls with ``timeout`` 0.
        """
        deadline = None
        while True:
            try:
                datagram, sender = self._sock.recvfrom(_FRAME.size)
            except BlockingIOError:
                if timeout is not None and timeout <= 0:
                    return None
                now = time.monotonic()
                if deadline is None and timeout is not None:
                    deadline = now + timeout
                remaining = None if deadline is None else deadline - now
                if remaining is not None and remaining <= 0:
                    return None
                select.select([self._sock], [], [], remaining)
                continue
            except OSError as exc:
                # The other end's port is gone (ECONNREFUSED from the kernel): its process ended.
                raise can.CanOperationError(f"{self.channel_info}: {exc}", exc.errno) from exc
            if len(datagram) == _FRAME.size:
                message = _unpack(datagram)
                if self._filters is None or self._matches_filters(message):
                    return message
            elif datagram == _HELLO and self._peer is None:
                self._peer = sender
            # Anything else is not a frame of this bus: dropped, as noise on a wire would be.

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


def _socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


HOST_CHANNEL = "host"
"""The channel that opens the drives' end of the bus (see :class:`DatagramChannelBus`)."""


class DatagramHost(DatagramBus):
    """The drives' end: a port on 127.0.0.1 (:attr:`url`), the peer the first to say hello."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(_socket(), None, **kwargs)


def parse_url(url: str) -> tuple[str, int]:
    if not url.startswith(SCHEME):
        raise ValueError(f"not a datagram bus: {url!r} (expected {SCHEME}127.0.0.1:PORT)")
    host, _, port = url.removeprefix(SCHEME).rpartition(":")
    if host != "127.0.0.1":
        raise ValueError(f"{url!r}: the datagram bus is on 127.0.0.1 only")
    return host, int(port)


class DatagramChannelBus(DatagramBus):
    """The datagram bus as python-can opens it: ``can.Bus(interface="mecanum-datagram",
    channel=URL)`` joins the drives' end at URL (the controller's end); ``channel="host"``
    opens a drives' end on a free port of 127.0.0.1 (its :attr:`url` names it)."""

    def __init__(self, channel: str = HOST_CHANNEL, **kwargs: Any) -> None:
        if channel == HOST_CHANNEL:
            super().__init__(_socket(), None, **kwargs)
            return
        peer = parse_url(channel)
        sock = _socket()
        # Connected: the kernel drops datagrams from any other sender, and a send to a port
        # that closed fails the next call (ECONNREFUSED) instead of vanishing.
        sock.connect(peer)
        super().__init__(sock, peer, **kwargs)
        try:
            sock.send(_HELLO)
        except OSError as exc:
            self.shutdown()
            raise can.CanOperationError(f"{channel}: {exc}", exc.errno) from exc


def open_datagram(url: str, **kwargs: Any) -> DatagramBus:
    """The controller's end, joined to the drives' end at ``url``."""
    return DatagramChannelBus(url, **kwargs)
