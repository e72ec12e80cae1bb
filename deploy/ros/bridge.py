"""The controller's side of ``--ros``: the ring the loop puts its records in, the ROS process,
and the channel that executes what ROS 2 asks through the operator's rules.

The loop's cost is one record a period into shared memory (:class:`~deploy.record.rings.
SharedRing`): no lock, no system call, no DDS. A real-time loop whose ring is full (the ROS
process fell behind, a subscriber that stopped reading made it wait) drops the record and
counts it (``ros.dropped`` in summary.json); a lockstep run waits for room instead, as it does
for its recorder: its time is simulated, and nothing is lost.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Sequence
from typing import Any, Protocol

from mecanum_hil.controller.replacement import PathRequest, TimedPath, TwistRequest
from mecanum_hil.controller.trajectories import Replacement
from mecanum_hil.deploy.lifetime import group_signals_blocked
from mecanum_hil.deploy.operator import Controllable, Session, handle_line
from mecanum_hil.deploy.record.rings import SharedRing
from mecanum_hil.deploy.ros import require
from mecanum_hil.deploy.ros.node import BridgeSpec, serve
from mecanum_hil.deploy.ros.records import RECORD_DTYPE
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import MecanumHilError

log = logging.getLogger(__name__)

STARTUP_POLL = 0.5
CLOSE_TIMEOUT = 10.0
LINES_PER_PERIOD = 4
"""Requests from ROS 2 a real-time loop answers in one idle wait."""
WAIT_POLL = 0.0005
ANSWERS_KEPT = 100
"""The requests summary.json's ros.answers lists (all are counted)."""


class Steerable(Controllable, Protocol):
    """A controller that also takes a reference while the run goes (a path, a twist)."""

    def replace_reference(self, replacement: Replacement) -> None: ...


class RosChannel:
    """Executes the operator lines the ROS process forwards (MODE, STOP, RESUME) on the
    controller, with the operator channel's parser and rules, and answers each in one line;
    a path or a twist (:mod:`controller.replacement`, built here: off the loop) is handed to
    the controller, which takes it at its next running period.

    Served like the operator's transports: by a thread of its own (lockstep), or from a
    real-time loop's idle wait (:meth:`serve_until`, a bounded number of lines a period)."""

    def __init__(
        self, target: Controllable, conn: Any, twist_timeout: float = 0.5, duration: float = 0.0
    ) -> None:
        """``twist_timeout`` [s]: how long a twist moves the reference; ``duration`` [s]: the
        run's end in reference time (a path that ends later is cut by it)."""
        self.target = target
        self.conn = conn
        self.twist_timeout = twist_timeout
        self.duration = duration
        self.session = Session(None)
        """ROS 2 has its own boundary (the DDS domain, SROS2): no operator token."""
        self.answered = 0
        self.refusals = 0
        self.answers: list[dict[str, Any]] = []
        """The first requests answered: the request, the reply, and the node time [s] of the
        controller's last command then (its last period: the request acts at the next)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="ros-commands", daemon=True)

    def start(self) -> RosChannel:
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                if self.conn.poll(0.05):
                    self._answer()
            except (EOFError, OSError):
                return

    def _answer(self) -> None:
        message = self.conn.recv()
        if isinstance(message, tuple):
            reply = self._reference(message)
        else:
            reply = handle_line(self.target, self.session, str(message).encode("ascii", "replace"))
        self.answered += 1
        if reply.startswith("ERR"):
            self.refusals += 1
        if len(self.answers) < ANSWERS_KEPT:
            line = str(message[0]) if isinstance(message, tuple) else str(message)
            at = getattr(self.target, "last_command_at", None)
            self.answers.append({"request": line, "reply": reply, "t_node": at})
        self.conn.send(reply)

    def _reference(self, message: tuple[Any, ...]) -> str:
        """A path or a twist from ROS 2, handed to the controller; the one-line answer."""
        replace = getattr(self.target, "replace_reference", None)
        if replace is None:
            return "ERR this controller takes no reference from ROS 2"
        kind = message[0]
        try:
            if kind == "path":
                path = TimedPath(message[1], message[2])
                replace(PathRequest(path))
                tau = float(self.target.status().get("t", 0.0))
                cut = (
                    f"; the run ends {tau + path.duration - self.duration:.2f} s before its end"
                    if tau + path.duration > self.duration
                    else ""
                )
                return f"OK {path.describe()}, from the next period (t={tau:.2f} s){cut}"
            if kind == "twist":
                replace(TwistRequest(tuple(message[2]), message[1], self.twist_timeout))
                return "OK twist"
        except (MecanumHilError, ValueError) as exc:
            return f"ERR {exc}"
        return f"ERR unknown request {kind!r}"

    def serve_until(self, deadline: float, budget: int = LINES_PER_PERIOD) -> None:
        """Answer what waits, without blocking (the loop's idle wait sleeps the rest)."""
        try:
            for _ in range(budget):
                if not self.conn.poll(0):
                    return
                self._answer()
        except (EOFError, OSError):
            return

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


class RosBridge:
    """The ROS process of a run and the ring it publishes from."""

    def __init__(
        self,
        scenario: config.Scenario,
        target: Controllable,
        lockstep: bool,
        truth: bool = False,
        stamp_offset: float = 0.0,
    ) -> None:
        """``lockstep``: stamps in simulated time, /clock published, the loop waits for room;
        ``truth``: the records carry the simulator's true pose (sim/true_pose);
        ``stamp_offset``: ROS time [s] at node time 0."""
        require()
        settings = scenario.ros
        capacity = max(16, int(settings.queue_seconds * scenario.controller.rate_hz))
        self.ring = SharedRing(RECORD_DTYPE, capacity)
        self.lockstep = lockstep
        spec = BridgeSpec(
            scenario.model_dump(mode="json"), self.ring.name, capacity, lockstep, stamp_offset,
            truth,
        )  # fmt: skip
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        commands, child_commands = context.Pipe()
        wake, self._wake = context.Pipe(duplex=False)
        # A nudge a period, never waited for: a ROS process that stopped reading fills the
        # pipe, and the nudges are then dropped (it takes the ring whole when it reads again).
        os.set_blocking(self._wake.fileno(), False)
        self.process = context.Process(
            target=serve, args=(spec, child, child_commands, wake), name="ros", daemon=True
        )
        with group_signals_blocked():
            self.process.start()
        child.close()
        child_commands.close()
        wake.close()
        self.channel = RosChannel(target, commands, settings.twist_timeout, scenario.duration)
        self.figures: dict[str, Any] | None = None
        self._closed = False
        self.died: str | None = None
        try:
            failure = self._started()
        except BaseException:
            self._abandon()
            raise
        if failure is not None:
            self._abandon()
            raise MecanumHilError(f"--ros: the ROS 2 node did not start: {failure}")

    def _started(self) -> str | None:
        """None once the ROS process is ready, else why it is not."""
        while self.process.is_alive():
            try:
                if self._conn.poll(STARTUP_POLL):
                    message = self._conn.recv()
                    if message == "ready":
                        return None
                    return str(message[1]) if isinstance(message, tuple) else str(message)
            except (EOFError, OSError):
                break
        self.process.join(timeout=1)
        return f"its process ended (exit code {self.process.exitcode})"

    def put(self, record: Sequence[Any]) -> None:
        """Hand one period's record over: dropped (and counted) when the ring is full in real
        time; waited for in lockstep, as long as the ROS process lives."""
        ring = self.ring
        if ring.put(record) or not self.lockstep:
            self._nudge()
            return
        header = ring._header
        while self.process.is_alive():
            header[2] -= 1  # not lost: it goes in once there is room
            time.sleep(WAIT_POLL)
            if ring.put(record):
                self._nudge()
                return

    def _nudge(self) -> None:
        """Wake the ROS process: a record waits (one write of 4 bytes, atomic on a pipe)."""
        with contextlib.suppress(OSError):  # full (it is not reading) or closed (it died)
            self._wake.send_bytes(b"")

    def set_start(self, start: float) -> None:
        """Real time: node time 0 is monotonic ``start``; stamps are the wall clock's (ROS
        time) of the node time they carry."""
        offset = time.time() - time.monotonic() + start
        with contextlib.suppress(OSError):  # a dead ROS process is found at the close
            self._conn.send(("offset", offset))

    @property
    def dropped(self) -> int:
        return self.ring.lost

    def close(self) -> dict[str, Any]:
        """Let the ROS process publish what is left and end; returns its figures."""
        if self._closed:
            return self.figures or {}
        self._closed = True
        self.channel.close()
        figures: dict[str, Any] = {}
        if self.process.is_alive():
            try:
                self._conn.send("close")
                if self._conn.poll(CLOSE_TIMEOUT):
                    figures = dict(self._conn.recv())
            except (EOFError, OSError) as exc:
                self.died = f"the ROS process ended before the run closed it: {exc}"
            self.process.join(timeout=5)
        else:
            self.died = f"the ROS process died (exit code {self.process.exitcode})"
        taken = getattr(self.channel.target, "replacements_taken", 0)
        self.figures = {
            **figures,
            "references": {
                "taken": taken,
                "first": list(getattr(self.channel.target, "replacements", [])),
            },
            "dropped": self.dropped,
            "answered": self.channel.answered,
            "answers": list(self.channel.answers),
            "refusals": self.channel.refusals,
            "died": self.died,
        }
        self._abandon()
        return self.figures

    def _abandon(self) -> None:
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=5)
        self._conn.close()
        self._wake.close()
        self.channel.conn.close()
        self.ring.release()
