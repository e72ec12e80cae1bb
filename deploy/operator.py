"""The operator command channel: one line protocol over TCP, a serial link, or a schedule.

    MODE DEXTEROUS | MODE ENERGY_SAVING | STATUS | STOP | RESUME | AUTH <token>

Every line is answered ``OK ...`` or ``ERR <reason>``; STATUS answers ``OK {json}`` with the
requested and active mode, the supervisor's pending transition and the robot's state. Lines are
ASCII, at most 256 bytes. A channel bound off loopback requires ``AUTH <token>`` first.
"""

from __future__ import annotations

import hmac
import json
import logging
import socket
import socketserver
import threading
from collections.abc import Callable
from typing import Any, Protocol
from urllib.parse import urlparse

from mecanum import config
from mecanum.errors import ConfigError, MecanumHilError

log = logging.getLogger(__name__)

MAX_LINE = 256
DEFAULT_URL = "tcp://127.0.0.1:7700"
MODES = {"DEXTEROUS": 1, "ENERGY_SAVING": 0}


class Controllable(Protocol):
    """What the channel drives: the controller node's operator interface."""

    def request_mode(self, sigma: int) -> None: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def status(self) -> dict[str, Any]: ...


class Session:
    """One client's state: authenticated or not."""

    def __init__(self, token: str | None) -> None:
        self.token = token
        self.authenticated = token is None


def handle_line(target: Controllable, session: Session, raw: bytes) -> str:
    """Parse and execute one line; never raises."""
    if len(raw) > MAX_LINE:
        return f"ERR line longer than {MAX_LINE} bytes"
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        return "ERR not an ASCII line"
    if not text.isprintable():
        return "ERR control characters in line"
    words = text.split()
    if not words:
        return "ERR empty line"
    verb, args = words[0].upper(), words[1:]
    if verb == "AUTH":
        if session.token is None:
            return "OK no token required"
        if len(args) == 1 and hmac.compare_digest(args[0].encode(), session.token.encode()):
            session.authenticated = True
            return "OK authenticated"
        return "ERR bad token"
    if not session.authenticated:
        return "ERR AUTH <token> required first"
    if verb == "MODE":
        if len(args) != 1 or args[0].upper() not in MODES:
            return "ERR usage: MODE DEXTEROUS|ENERGY_SAVING"
        target.request_mode(MODES[args[0].upper()])
        return f"OK mode {args[0].upper()} requested"
    if args:
        return f"ERR {verb} takes no arguments"
    if verb == "STATUS":
        return "OK " + json.dumps(target.status(), separators=(",", ":"))
    if verb == "STOP":
        target.pause()
        return "OK stopping"
    if verb == "RESUME":
        target.resume()
        return "OK resuming"
    return f"ERR unknown command {verb}"


class _Handler(socketserver.StreamRequestHandler):
    server: OperatorServer
    timeout = 30.0

    def handle(self) -> None:
        server = self.server
        if not server.admit():
            self.wfile.write(b"ERR too many connections\n")
            return
        try:
            session = Session(server.token)
            while True:
                raw = self.rfile.readline(MAX_LINE + 2)
                if not raw:
                    return
                if not raw.endswith(b"\n"):
                    self.wfile.write(f"ERR line longer than {MAX_LINE} bytes\n".encode())
                    return  # the rest of an over-long line cannot be trusted: drop the client
                self.wfile.write(
                    (handle_line(server.target, session, raw.rstrip(b"\r\n")) + "\n").encode()
                )
        except (OSError, TimeoutError):
            return
        finally:
            server.release()


class OperatorServer(socketserver.ThreadingTCPServer):
    """The TCP transport, served from a daemon thread."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(
        self, target: Controllable, settings: config.Operator, port: int | None = None
    ) -> None:
        self.target = target
        self.token = settings.token
        self.max_connections = settings.max_connections
        self._active = 0
        self._count_lock = threading.Lock()
        family = socket.AF_INET6 if ":" in settings.host else socket.AF_INET
        self.address_family = family
        try:
            super().__init__((settings.host, settings.port if port is None else port), _Handler)
        except OSError as exc:
            raise ConfigError(
                f"operator.port: cannot listen on {settings.host}:{settings.port}: {exc.strerror}"
            ) from None
        self._thread = threading.Thread(target=self.serve_forever, name="operator-tcp", daemon=True)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"tcp://{host!s}:{port}"

    def admit(self) -> bool:
        with self._count_lock:
            if self._active >= self.max_connections:
                return False
            self._active += 1
            return True

    def release(self) -> None:
        with self._count_lock:
            self._active -= 1

    def start(self) -> OperatorServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self.shutdown()
        self.server_close()


class SerialChannel:
    """The same protocol over a pyserial URL (a radio modem, or loop:// in tests)."""

    def __init__(self, target: Controllable, url: str, token: str | None) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(url, timeout=0.1)
        except (serial.SerialException, ValueError) as exc:
            raise ConfigError(f"operator.serial_url: cannot open {url!r}: {exc}") from None
        self.target = target
        self.session = Session(token)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="operator-serial", daemon=True)

    def start(self) -> SerialChannel:
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            raw = self.port.readline(MAX_LINE + 2)
            if not raw:
                continue
            reply = handle_line(self.target, self.session, raw.rstrip(b"\r\n"))
            self.port.write((reply + "\n").encode())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.port.close()


def send_command(url: str, line: str, timeout: float = 2.0, token: str | None = None) -> str:
    """Send one line (after AUTH when a token is given) and return the reply."""
    lines = ([f"AUTH {token}"] if token else []) + [line]
    parsed = urlparse(url)
    if parsed.scheme == "tcp":
        if parsed.hostname is None or parsed.port is None:
            raise ConfigError(f"--connect {url}: expected tcp://HOST:PORT")
        try:
            with socket.create_connection((parsed.hostname, parsed.port), timeout=timeout) as sock:
                stream = sock.makefile("rwb")
                reply = ""
                for text in lines:
                    stream.write(text.encode("ascii") + b"\n")
                    stream.flush()
                    reply = stream.readline().decode("ascii", "replace").strip()
                return reply
        except OSError as exc:
            raise MecanumHilError(
                f"cannot reach the operator channel at {url}: {exc.strerror or exc}"
            ) from None
    import serial

    try:
        with serial.serial_for_url(url, timeout=timeout) as port:
            reply = ""
            for text in lines:
                port.write(text.encode("ascii") + b"\n")
                reply = port.readline().decode("ascii", "replace").strip()
            return reply
    except (serial.SerialException, ValueError) as exc:
        raise MecanumHilError(f"cannot open the operator link {url}: {exc}") from None


def start_channels(
    target: Controllable, settings: config.Operator, port: int | None = None
) -> list[Any]:
    """Start the configured transports; returns objects with close()."""
    channels: list[Any] = []
    if settings.enabled:
        channels.append(OperatorServer(target, settings, port).start())
    if settings.serial_url:
        channels.append(SerialChannel(target, settings.serial_url, settings.token).start())
    return channels


def close_channels(
    channels: list[Any], on_error: Callable[[Exception], None] | None = None
) -> None:
    for channel in channels:
        try:
            channel.close()
        except Exception as exc:  # closing must not mask the run's outcome
            if on_error:
                on_error(exc)
