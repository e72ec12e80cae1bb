"""The operator command channel: one line protocol over TCP, a serial link, or a schedule.

    MODE DEXTEROUS | MODE ENERGY_SAVING | STATUS | STOP | RESUME | AUTH <token>

Every line is answered ``OK ...`` or ``ERR <reason>``; STATUS answers ``OK {json}`` with the
requested and active mode, the supervisor's pending transition and the robot's state. Lines are
ASCII, at most 256 bytes. A channel bound off loopback requires ``AUTH <token>`` first.

Over TCP, STOP gets through clients that hold the channel without using it: clients not yet
authenticated have slots of their own, apart from the operator's; a client that sends no line for
``operator.idle_timeout`` (or has not authenticated by then) is closed; and a client that
connects when its slots are taken may still send one command: a STOP is executed and
answered, anything else gets ``ERR too many connections``, and the connection is closed.
"""

from __future__ import annotations

import hmac
import json
import logging
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol
from urllib.parse import urlparse

from mecanum_hil.mecanum.errors import ConfigError, MecanumHilError
from mecanum_hil.mecanum.modes import MODE_NAMES

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config

log = logging.getLogger(__name__)

MAX_LINE = 256
LINES_PER_PERIOD = 10
"""Lines a real-time loop answers in one idle wait; a flood waits for the next periods."""
SERVE_GUARD = 0.0008
"""The last part of an idle wait in which no client is served [s]: a batch of answers (a few
tens of us each) must not make the next period start late."""
RATE_LIMIT = 50.0
"""Lines per second one client may send (burst: twice that); a flood is disconnected."""
DEFAULT_URL = "tcp://127.0.0.1:7700"
MODES = {name.upper().replace("-", "_"): sigma for sigma, name in MODE_NAMES.items()}
"""The operator's words for the modes: DEXTEROUS, ENERGY_SAVING."""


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


TOO_MANY = "ERR too many connections"


class _Client:
    """One TCP client: its socket, unread bytes, session, line allowance and deadline."""

    def __init__(
        self, sock: socket.socket, token: str | None, deadline: float, at_limit: bool
    ) -> None:
        self.sock = sock
        self.buffer = b""
        self.session = Session(token)
        self.allowance = 2 * RATE_LIMIT
        self.last = time.monotonic()
        self.deadline = deadline
        """Monotonic time [s] by which a line (an authenticated one, with a token) must come."""
        self.at_limit = at_limit
        """Accepted with its slots taken: one command (after AUTH), then closed."""

    @property
    def seated(self) -> bool:
        """Whether it holds one of the operator's slots."""
        return self.session.authenticated and not self.at_limit

    def take(self) -> bool:
        """Spend one line of the allowance (refilled at RATE_LIMIT per second)."""
        now = time.monotonic()
        self.allowance = min(2 * RATE_LIMIT, self.allowance + (now - self.last) * RATE_LIMIT) - 1
        self.last = now
        return self.allowance >= 0


UNBOUNDED = 1 << 62
"""The line budget of the server's own thread: every line, as it arrives."""


class OperatorServer:
    """The TCP transport: one thread multiplexes every client with a selector.

    No thread per client, so a flood of connections costs the control loop little. Three kinds
    of client, each at most ``max_connections``: the operator's (authenticated, or any on a
    channel without a token), those not yet authenticated, and those that connected when their
    kind was full, which may send one command (after AUTH) and are then closed; beyond those,
    the oldest of them that has sent no line is closed to make room (a new client is refused
    only when each has a line to answer). Clients are kept in the order of their deadlines,
    so that finding the idle ones looks at those alone.
    """

    def __init__(
        self, target: Controllable, settings: config.Operator, port: int | None = None
    ) -> None:
        self.target = target
        self.token = settings.token
        self.max_connections = settings.max_connections
        self.idle_timeout = settings.idle_timeout
        self.refused = 0
        """Clients turned away: too many connections, idle, over-long lines, floods."""
        self.listener = _listen(settings, port)
        self.listener.setblocking(False)
        self.server_address = self.listener.getsockname()
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.listener, selectors.EVENT_READ)
        self.clients: dict[socket.socket, _Client] = {}
        self._backlog: set[_Client] = set()
        """Clients with answered-later lines in their buffers (see serve_until)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="operator-tcp", daemon=True)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"tcp://{host!s}:{port}"

    def start(self) -> OperatorServer:
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            self._close_idle()
            # A client an accept closed to make room may still be among the events: skipped.
            self._serve_events(list(self.selector.select(timeout=0.1)), UNBOUNDED)

    def serve_until(self, deadline: float, budget: int = LINES_PER_PERIOD) -> None:
        """Serve clients from the caller's thread until monotonic ``deadline``: a real-time
        loop's idle wait. At most ``budget`` lines are answered; the rest wait in their
        buffers for the next period, so a flood costs a period no more than its budget.

        A loop with no time to spare (late, or with less than SERVE_GUARD left) still looks
        once, without waiting, and answers at most one line: on a host too slow for the loop
        the operator is served a line a period, never shut out."""
        self._close_idle()
        left = budget
        looked = False
        while True:
            remaining = deadline - time.monotonic()
            if left <= 0 or remaining <= SERVE_GUARD:
                if not looked:
                    self._serve_events(self._events(0.0), 1)
                remaining = deadline - time.monotonic()
                if remaining > 0:
                    # A line answered now could end after the deadline: the loop's time first.
                    time.sleep(remaining)
                return
            # epoll counts whole milliseconds and rounds a timeout up: wait whole milliseconds
            # only, and let a sleep (to the microsecond) end the wait.
            whole_ms = math.floor((remaining - SERVE_GUARD) * 1000.0) / 1000.0
            if whole_ms <= 0 and not self._backlog:
                left = 0  # no whole millisecond left: the look above, then the sleep
                continue
            looked = True
            left -= self._serve_events(self._events(whole_ms), left)

    def _events(self, timeout: float) -> list[tuple[Any, int]]:
        """The clients to read: those with lines left from the last budget, else what the
        selector reports within ``timeout`` [s]."""
        if self._backlog:
            events = [(self.selector.get_key(c.sock), 0) for c in list(self._backlog)]
            self._backlog.clear()
            return events
        return list(self.selector.select(timeout=timeout))

    def _serve_events(self, events: list[tuple[Any, int]], budget: int) -> int:
        """Accept and read what ``events`` name, answering at most ``budget`` lines."""
        answered = 0
        for key, _ in events:
            if key.fileobj is self.listener:
                self._accept()
            elif key.fileobj in self.clients:
                answered += self._read(self.clients[key.fileobj], budget - answered)  # type: ignore[index]
        return answered

    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return
        seated = self.token is None  # without a token, every client is the operator's
        if self._count(seated) >= self.max_connections:
            self._drop_closed()
        at_limit = self._count(seated) >= self.max_connections
        if at_limit and not self._room_at_limit():
            self.refused += 1
            self._say(sock, TOO_MANY)
            sock.close()
            return
        sock.setblocking(False)
        deadline = time.monotonic() + self.idle_timeout
        self.clients[sock] = _Client(sock, self.token, deadline, at_limit)
        self.selector.register(sock, selectors.EVENT_READ)

    def _room_at_limit(self) -> bool:
        """Whether a client may join those accepted at the limit: when they are
        max_connections, the oldest that has sent no line is closed to make room (a new
        client has its chance); if each has a line to answer, there is none."""
        waiting = [c for c in self.clients.values() if c.at_limit]
        if len(waiting) < self.max_connections:
            return True
        for client in waiting:
            if b"\n" not in client.buffer:
                self._drop(client, TOO_MANY)
                return True
        return False

    def _count(self, seated: bool) -> int:
        """Clients holding the operator's slots (``seated``), or not yet authenticated."""
        return sum(
            1 for c in self.clients.values() if not c.at_limit and c.session.authenticated == seated
        )

    def _close_idle(self) -> None:
        """Close the clients whose deadlines have passed (those with lines still to answer
        are not idle)."""
        now = time.monotonic()
        idle = []
        for client in self.clients.values():
            if client.deadline > now:
                break
            if b"\n" not in client.buffer:
                idle.append(client)
        for client in idle:
            self._drop(client, self._idle_reply(client))

    def _idle_reply(self, client: _Client) -> str:
        if client.at_limit:
            return TOO_MANY
        if not client.session.authenticated:
            return f"ERR not authenticated within {self.idle_timeout:g} s"
        return f"ERR idle for {self.idle_timeout:g} s"

    def _answer(self, client: _Client, raw: bytes) -> tuple[str, bool]:
        """The reply to one of the client's lines, and whether the client is then closed."""
        if client.at_limit:
            return self._answer_at_limit(client, raw)
        authenticated = client.session.authenticated
        reply = handle_line(self.target, client.session, raw)
        if client.session.authenticated and not authenticated:
            self._seat(client)
        elif client.seated:
            self._renew(client)
        return reply, False

    def _answer_at_limit(self, client: _Client, raw: bytes) -> tuple[str, bool]:
        """A line of a client that connected with its slots taken: AUTH as ever (a free slot
        of the operator's then seats it), then one command: STOP, or the refusal."""
        words = raw.decode("ascii", "replace").split()
        verb = words[0].upper() if words else ""
        if verb == "AUTH":
            authenticated = client.session.authenticated
            reply = handle_line(self.target, client.session, raw)
            if client.session.authenticated and not authenticated:
                self._seat(client)
            return reply, reply.startswith("ERR")
        if verb == "STOP" and client.session.authenticated:
            return handle_line(self.target, client.session, raw), True
        self.refused += 1
        return TOO_MANY, True

    def _seat(self, client: _Client) -> None:
        """A client that has just authenticated: a slot of the operator's if one is free,
        else one command."""
        client.at_limit = True  # not counted while the slots are
        client.at_limit = self._count(seated=True) >= self.max_connections
        if client.seated:
            self._renew(client)

    def _renew(self, client: _Client) -> None:
        """A line of the operator's: the client's deadline is idle_timeout from now (and it
        moves to the end of the deadline order)."""
        client.deadline = time.monotonic() + self.idle_timeout
        self.clients[client.sock] = self.clients.pop(client.sock)

    def _read(self, client: _Client, budget: int | None = None) -> int:
        """Take what the client sent and answer its lines (at most ``budget``); returns how
        many were answered. Lines beyond the budget stay buffered (the client is then in
        ``_backlog``)."""
        if b"\n" not in client.buffer:
            try:
                data = client.sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return 0
            except OSError:
                data = b""
            if not data:
                self._drop(client)
                return 0
            client.buffer += data
        answered = 0
        while b"\n" in client.buffer:
            if budget is not None and answered >= budget:
                self._backlog.add(client)
                return answered
            raw, client.buffer = client.buffer.split(b"\n", 1)
            if len(raw) > MAX_LINE:
                self._drop(client, f"ERR line longer than {MAX_LINE} bytes")
                return answered
            if not client.take():
                self._drop(client, "ERR rate limit exceeded")
                return answered
            answered += 1
            reply, last = self._answer(client, raw.rstrip(b"\r"))
            if not self._say(client.sock, reply) or last:
                self._drop(client)
                return answered
        if len(client.buffer) > MAX_LINE:
            # The rest of an over-long line cannot be trusted: answer and drop the client.
            self._drop(client, f"ERR line longer than {MAX_LINE} bytes")
        return answered

    @staticmethod
    def _say(sock: socket.socket, reply: str) -> bool:
        try:
            sock.sendall((reply + "\n").encode("ascii", "replace"))
            return True
        except OSError:
            return False

    def _drop_closed(self) -> None:
        """Drop the clients whose peers have closed: a client that closes and connects again at
        once must not find its old connection still counted (the loop may not have read the
        close yet)."""
        for client in list(self.clients.values()):
            if b"\n" in client.buffer:
                continue  # lines still to answer: _read drops it after them
            try:
                closed = client.sock.recv(1, socket.MSG_PEEK) == b""
            except (BlockingIOError, InterruptedError):
                closed = False
            except OSError:
                closed = True
            if closed:
                self._drop(client)

    def _drop(self, client: _Client, reply: str | None = None) -> None:
        if reply is not None:
            self.refused += 1
            self._say(client.sock, reply)
        self.selector.unregister(client.sock)
        del self.clients[client.sock]
        self._backlog.discard(client)
        client.sock.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for client in list(self.clients.values()):
            self._drop(client)
        self.selector.close()
        self.listener.close()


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
        self._buffer = b""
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

    def serve_until(self, deadline: float, budget: int = LINES_PER_PERIOD) -> None:
        """Answer the lines waiting on the link (at most ``budget``), without blocking: from a
        real-time loop's idle wait. Time left is not waited here (the TCP channel or the
        loop does that)."""
        waiting = self.port.in_waiting
        if waiting:
            self._buffer += self.port.read(waiting)
        for _ in range(budget):
            if b"\n" not in self._buffer:
                break
            raw, self._buffer = self._buffer.split(b"\n", 1)
            if len(raw) > MAX_LINE:
                reply = f"ERR line longer than {MAX_LINE} bytes"
            else:
                reply = handle_line(self.target, self.session, raw.rstrip(b"\r"))
            self.port.write((reply + "\n").encode())
        if len(self._buffer) > MAX_LINE and b"\n" not in self._buffer:
            self._buffer = b""  # an over-long line: what follows is not trusted either

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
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


def _listen(settings: config.Operator, port: int | None) -> socket.socket:
    """A TCP socket listening on the operator's host and ``port`` (None: operator.port), or a
    ConfigError naming the address and the system's reason (another program has the port)."""
    family = socket.AF_INET6 if ":" in settings.host else socket.AF_INET
    listener = socket.socket(family, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    port = settings.port if port is None else port
    try:
        listener.bind((settings.host, port))
        listener.listen(64)
    except OSError as exc:
        listener.close()
        raise ConfigError(
            f"operator.port: cannot listen on {settings.host}:{port}: {exc.strerror}"
        ) from None
    return listener


def check_port(settings: config.Operator, port: int | None = None) -> None:
    """Refuse a run whose operator port another program holds before the run makes anything
    (its output directory, its processes): the ConfigError its channel would raise later. The
    port is let go at once; taken in between, the run's own start refuses it."""
    if settings.enabled and (settings.port if port is None else port) != 0:
        _listen(settings, port).close()


def start_channels(
    target: Controllable,
    settings: config.Operator,
    port: int | None = None,
    threaded: bool = True,
) -> list[Any]:
    """Open the configured transports; returns objects with close() and serve_until().

    ``threaded``: each is served by a thread of its own; otherwise the caller serves them with
    :func:`serve_channels_until` (a real-time loop, in its idle wait).
    """
    channels: list[Any] = []
    try:
        if settings.enabled:
            server = OperatorServer(target, settings, port)
            channels.append(server.start() if threaded else server)
        if settings.serial_url:
            link = SerialChannel(target, settings.serial_url, settings.token)
            channels.append(link.start() if threaded else link)
    except BaseException:
        close_channels(channels)  # a serial link that fails must not leave the TCP server up
        raise
    return channels


def serve_channels_until(channels: Sequence[Any], deadline: float) -> None:
    """Serve unthreaded channels until monotonic ``deadline``, then return (sleeping if idle)."""
    for channel in channels:
        if not isinstance(channel, OperatorServer):  # a serial link, ROS 2: without blocking
            channel.serve_until(deadline)
    servers = [c for c in channels if isinstance(c, OperatorServer)]
    if servers:
        servers[0].serve_until(deadline)  # one TCP server at most
    else:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)


def close_channels(
    channels: list[Any], on_error: Callable[[Exception], None] | None = None
) -> None:
    for channel in channels:
        try:
            channel.close()
        except Exception as exc:  # closing must not mask the run's outcome
            if on_error:
                on_error(exc)
