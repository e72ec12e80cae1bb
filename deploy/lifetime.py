"""A run's processes live and die together, and the run's own process alone decides its end.

Crash-only: any process of a run may die at any instant. A child the run starts (the simulated
drives' process, the recorder) is tied to it:

- it is started outside the terminal's process group, or with Ctrl-C and SIGTERM blocked until
  it has made them harmless, so that a Ctrl-C (SIGINT to the whole foreground group) or a
  ``kill -- -PGID`` reaches the run's process only: the run stops the drives over the bus,
  which the drives' process must still be serving, then ends its children itself;
- it asks the kernel for a signal when its parent dies (``PR_SET_PDEATHSIG``), so that a run
  killed with SIGKILL leaves no process and no port behind.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

log = logging.getLogger(__name__)

PARENT = "MECANUM_HIL_PARENT"
"""Environment variable naming the run's process id in a child it started."""
PR_SET_PDEATHSIG = 1
GROUP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def parent_death_signal(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent thread dies; whether it
    could (off Linux it cannot)."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signum, 0, 0, 0) != 0:
        log.info("no parent-death signal: %s", os.strerror(ctypes.get_errno()))
        return False
    return True


adopted = False
"""Whether this process took the role of a run's child (:func:`adopt_child_role`): its end
while it still loads is the run's to say (``PARENT`` is gone from its environment by then)."""


def adopt_child_role(signum: int = signal.SIGTERM) -> bool:
    """In a process a run started (``PARENT`` set): die with the parent.

    ``signum`` arrives when the parent dies: SIGTERM, the end the parent itself would send, so
    that the child still closes its files and its port. The terminal's signals do not reach the
    child (:func:`start_child` put it in a group of its own): the run's process alone forwards
    what it wants the child to do. Returns whether this process is such a child.
    """
    global adopted
    parent = os.environ.pop(PARENT, None)
    if parent is None:
        return False
    adopted = True
    parent_death_signal(signum)
    if parent.isdigit() and os.getppid() != int(parent):
        # The parent died before the request took effect: no signal will come.
        os.kill(os.getpid(), signum)
    return True


def child_environment(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a child process of this run (it knows its parent)."""
    return {**os.environ, **(extra or {}), PARENT: str(os.getpid())}


def start_child(command: Sequence[str], **options: Any) -> subprocess.Popen[Any]:
    """Start ``command`` as a child of this run: in a process group of its own (the terminal's
    signals do not reach it), dying with this process."""
    env = child_environment(options.pop("env", None))
    # Our own interpreter and module with arguments we built: no shell, no outside input.
    return subprocess.Popen(  # noqa: S603
        list(command), env=env, process_group=0, **options
    )


@contextmanager
def group_signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread while a child is forked: the child starts
    with them blocked (it must set them aside before it unblocks them, see
    :func:`unblock_group_signals`); here they are delivered once the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, GROUP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def ignore_group_signals() -> None:
    """In a child started under :func:`group_signals_blocked`: ignore SIGINT and SIGTERM, then
    unblock them (the run's process decides the end), and die with the parent."""
    for signum in GROUP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, GROUP_SIGNALS)


_pending: list[int] = []
"""Signals that arrived while the run was ending (see :func:`uninterrupted`)."""


@contextmanager
def uninterrupted() -> Iterator[None]:
    """SIGINT and SIGTERM do not cut the block short: they are kept for the end.

    Once a run has decided to end (completed, stopped, interrupted), what remains is the stop
    on the wire and the outputs: a second Ctrl-C, or systemd's SIGTERM after the terminal's
    SIGINT, must not leave the drives armed or summary.json unwritten. The command exits as
    interrupted all the same (:func:`pending_signal`).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def keep(signum: int, frame: object) -> None:
        _pending.append(signum)

    previous = {signum: signal.signal(signum, keep) for signum in GROUP_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


class HeldSignals:
    """SIGINT and SIGTERM kept from its making until :meth:`release`, which puts the handlers
    back and delivers the first one kept: for what a run acquires before its cleanup covers it
    (a bus half-opened when a signal came would belong to no one, and python-can would warn,
    a second line on stderr, that it was not shut down)."""

    def __init__(self) -> None:
        self.kept: list[int] = []
        self._previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {signum: signal.signal(signum, self._keep) for signum in GROUP_SIGNALS}

    def _keep(self, signum: int, frame: object) -> None:
        self.kept.append(signum)

    def release(self) -> None:
        """The handlers back; a signal kept acts now, as it would have when it came."""
        previous, self._previous = self._previous, {}
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if previous and self.kept:
            signal.raise_signal(self.kept[0])


@contextmanager
def signals_after() -> Iterator[None]:
    """SIGINT and SIGTERM wait for the block's end, then act (:class:`HeldSignals`)."""
    held = HeldSignals()
    try:
        yield
    finally:
        held.release()


def pending_signal() -> int | None:
    """The first signal :func:`uninterrupted` kept, if any."""
    return _pending[0] if _pending else None
