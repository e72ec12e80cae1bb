"""Shared helpers: scenarios built in code, seeded and small."""

from __future__ import annotations

import copy
import functools
import logging
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cantools
import pytest

os.environ.setdefault("RERUN_ANALYTICS", "false")
os.environ.setdefault("MPLBACKEND", "Agg")

collect_ignore = [] if os.environ.get("MECANUM_HIL_GUEST") else ["guest"]
"""tests/guest/ runs in a Linux guest with the kernel's CAN stack (make guest), not here."""

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"
REFERENCE_DBC = Path(
    os.environ.get("MECANUM_HIL_REFERENCE_DBC")
    or ROOT.parent / "shared" / "reference-data" / "odrive-cansimple-0.6.10.dbc"
)
"""ODrive's published 0.6.10 DBC, the reference for the drives: ``MECANUM_HIL_REFERENCE_DBC``, or
beside the repository (shared/reference-data/), where CI has it. A clone alone does not."""
NO_REFERENCE = f"no ODrive 0.6.10 DBC at {REFERENCE_DBC} (set MECANUM_HIL_REFERENCE_DBC)"


def reference_database() -> cantools.database.Database:
    """ODrive's 0.6.10 DBC. A test that asks for it is skipped without it, naming the path; it
    fails instead under ``MECANUM_HIL_REQUIRE_REFERENCE=1`` (.ci/run: CI has the file)."""
    if not REFERENCE_DBC.is_file():
        if os.environ.get("MECANUM_HIL_REQUIRE_REFERENCE") == "1":
            pytest.fail(NO_REFERENCE)
        pytest.skip(NO_REFERENCE)
    return _load_reference()


@functools.cache
def _load_reference() -> cantools.database.Database:
    database = cantools.database.load_file(str(REFERENCE_DBC), strict=True)
    assert isinstance(database, cantools.database.Database)
    return database


BASE: dict[str, Any] = {
    "duration": 40.0,
    "settle_time": 10.0,
    "robot": {
        "wheel_radius": 0.05,
        "half_length": 0.2,
        "half_width": 0.15,
        "max_wheel_speed": 50.0,
    },
    "initial_state": {"x": 1.0, "y": -6.5, "theta": 0.0, "v1": 0.5, "v2": 0.0},
    "trajectory": {
        "position": {"type": "circle", "center": [0.0, 0.0], "radius": 8.0, "omega": 0.15},
        "orientation": {"type": "linear", "offset": 1.5707963267948966, "rate": 0.15},
    },
    "gains": {
        "position_p": [1.0, 1.0],
        "position_d": [1.0, 1.0],
        "orientation": 0.75,
        "transversal": 0.65,
    },
    "sigma": {"initial": 0, "switches": [[8.0, 1], [14.0, 0], [24.0, 1], [30.0, 0]]},
    "controller": {"rate_hz": 100, "drive_lag": 0.0103, "ramp_rate": 500.0},
    "drive": {"vel_ramp_rate": 500.0},
    "plant": {"model": "kinematic"},
}
"""The paper's circle on the kinematic plant: the exact model the controller compensates
(``drive_lag``: its lag, J / vel_gain; a VEL_RAMP the law's transitions never reach), for the
tests that check the stack against it."""


LOADED_MACHINE: dict[str, Any] = {
    "controller": {
        "rate_hz": 100,
        "stale_periods": 100,
        "watch_periods": 200,
        "heartbeat_timeout": 2.0,
    },
    "drive": {"watchdog_timeout": 2.0},
}
"""Safety bounds a loaded test machine cannot trip, for real-time runs that test behaviour (the
end of a run, signals, the operator channel), not timing: the bounds themselves are tested in
lockstep (a stalled drives' process lags its model as a held wheel would: the wheel watch)."""


MERGED_SECTIONS = ("controller", "drive", "plant")
"""Sections of independent settings: an override sets its keys and keeps BASE's others (the
kinematic plant and its lag); any other section is replaced whole."""


def scenario_data(**overrides: Any) -> dict[str, Any]:
    """A deep copy of BASE with top-level sections set (MERGED_SECTIONS key by key)."""
    data = copy.deepcopy(BASE)
    for key, value in copy.deepcopy(overrides).items():
        if key in MERGED_SECTIONS and isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    return data


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    """Every skip for the missing reference at one place, so that the summary folds them."""
    report = yield
    longrepr = report.longrepr
    if report.skipped and isinstance(longrepr, tuple) and NO_REFERENCE in str(longrepr[2]):
        report.longrepr = (__file__, reference_database.__code__.co_firstlineno, longrepr[2])
    return report


@pytest.fixture
def debug_logging() -> Iterator[None]:
    """For a test that runs ``main(["--debug", ...])`` in the suite's process: the stack's loggers
    as they were after it (the handler --debug adds writes to this test's captured stderr, which
    is closed in a later test: a 'Logging error' traceback there)."""
    loggers = [logging.getLogger(name) for name in ("mecanum_hil",)]
    saved = [(logger, logger.level, list(logger.handlers)) for logger in loggers]
    yield
    for logger, level, handlers in saved:
        logger.setLevel(level)
        logger.handlers[:] = handlers


@pytest.fixture
def base_data() -> dict[str, Any]:
    return scenario_data()


def as_a_terminal_job() -> None:
    """A ``preexec_fn``: the child starts with SIGINT and SIGTERM at their defaults and
    unblocked, as a terminal's foreground job does, whatever this process has of them (a shell
    ignores SIGINT for every job it starts in the background, and an ignored signal stays
    ignored through exec: a run started so completes through a Ctrl-C)."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))


@pytest.fixture(autouse=True)
def _signals_as_they_were():
    """What a test leaves of this worker's SIGINT and SIGTERM (a child's code run in-process
    ignores them; a stop blocks them for a while) is put back after it."""
    group = (signal.SIGINT, signal.SIGTERM)
    handlers = {signum: signal.getsignal(signum) for signum in group}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    yield
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    for signum, handler in handlers.items():
        if handler is not None and signal.getsignal(signum) is not handler:
            signal.signal(signum, handler)
