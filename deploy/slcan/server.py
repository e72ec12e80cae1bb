"""A serial port served over TCP on loopback (pyserial's ``socket://HOST:PORT``), one host at once.

Bytes from the host go to ``on_bytes``; :meth:`write` sends bytes back. A second host is refused
while one is connected, as a serial port has one owner. Knows nothing of what the bytes mean.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import selectors
import socket
import threading
from collections.abc import Callable

from mecanum_hil.mecanum.errors import ConfigError

log = logging.getLogger(__name__)

WRITE_TIMEOUT = 0.5
"""A host that has not taken our bytes for this long [s], its TCP buffer full, is dropped."""


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); only loopback hosts are served."""
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--slcan-server {text!r}: PORT must be a number") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"--slcan-server {text!r}: port {port} not in 0..65535")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ConfigError(f"--slcan-server {text!r}: the simulated adapter serves loopback only")
    return host, port


class SerialLineServer:
    """Listens on ``host:port`` (0: a free port) in a thread of its own."""

    def __init__(
        self,
        host: str,
        port: int,
        on_bytes: Callable[[bytes], None],
        on_connect: Callable[[], None] | None = None,
    ) -> None:
        self.on_bytes = on_bytes
        self.on_connect = on_connect
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError as exc:
            self._listener.close()
            raise ConfigError(f"--slcan-server: cannot listen on {host}:{port}: {exc}") from None
        self._listener.listen(2)
        self.host, self.port = host, self._listener.getsockname()[1]
        self._client: socket.socket | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self.connections = 0
        self.refused = 0
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._serve, name="slcan-server", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"socket://{host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._client is not None

    def write(self, data: bytes) -> None:
        """Send bytes to the host, if one is connected; a host that does not read is dropped."""
        client = self._client
        if client is None or not data:
            return
        with self._write_lock:
            try:
                client.sendall(data)
            except OSError as exc:
                log.info("slcan host dropped: %s", exc)
                self.drop_client()

    def drop_client(self) -> None:
        """Cut the host's connection (a pulled cable); a new host may connect."""
        client, self._client = self._client, None
        if client is None:
            return
        with contextlib.suppress(KeyError, ValueError):
            self._selector.unregister(client)
        with contextlib.suppress(OSError):
            client.shutdown(socket.SHUT_RDWR)
        client.close()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                events = self._selector.select(timeout=0.05)
            except (OSError, ValueError):
                return  # closed under us
            for key, _ in events:
                if key.fileobj is self._listener:
                    self._accept()
                else:
                    self._receive(key.fileobj)  # type: ignore[arg-type]

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except OSError:
            return
        if self._client is not None:
            self.refused += 1
            client.close()
            return
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client.settimeout(WRITE_TIMEOUT)
        self.connections += 1
        if self.on_connect is not None:
            self.on_connect()
        self._client = client
        self._selector.register(client, selectors.EVENT_READ)

    def _receive(self, client: socket.socket) -> None:
        try:
            data = client.recv(4096)
        except OSError:
            data = b""
        if not data:
            if client is self._client:
                self.drop_client()
            return
        try:
            self.on_bytes(data)
        except Exception:  # a bug behind the line must not take the port down
            log.exception("slcan line handler failed")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.drop_client()
        self._selector.close()
        self._listener.close()
