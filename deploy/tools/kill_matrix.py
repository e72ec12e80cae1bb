"""``mecanum-hil bench --kill-matrix``: kill each process of each real-time runner at seeded
random instants, and read what the run left: its exit status, the drives' end on the wire
(can.log), summary.json, whole files, processes left.

Each case is a run of its own in a session of its own (as a terminal's job is), its processes
found in /proc; the victim gets SIGKILL, the run's main process is then waited for.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import can
import numpy as np
import yaml

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ProtocolError
from mecanum_hil.mecanum.protocol import AxisState, Codec, Command

RUNNERS: dict[str, tuple[str, ...]] = {
    "realtime": ("main", "drives", "recorder"),
    "processes": ("main", "controller", "drives", "recorder"),
    "slcan": ("main", "drives", "recorder"),
}
"""The processes of each real-time runner: ``main`` is the one the command started."""
STARTUP = (0.3, 3.0)
"""Seconds after the launch a start-up instant is drawn from (imports, the drives' process,
the bus, arming: on a slow computer all of them)."""
RUNNING = (0.0, 5.0)
"""Seconds after the trace's first rows a running instant is drawn from (the run lasts
DURATION)."""
Moment = tuple[str, float]
DURATION = 8.0
GRACE = 5.0
"""Seconds the children get to end after the main process has [s]."""


@dataclass
class Outcome:
    runner: str
    killed: str
    moment: str
    """When the victim was killed: seconds after the launch (start-up) or after the trace's
    first rows (running)."""
    exit_status: int | None
    drives: str
    """On the wire: 'stopped' (zero, IDLE, confirmed), 'watchdog' (IDLE without a stop),
    'not armed' (no velocity command sent), 'no log', or the nodes no heartbeat reported IDLE
    after their last command (their process died, or nobody was left to log it)."""
    summary: bool
    files_whole: bool
    left: int
    """Processes of the run still running GRACE seconds after its main process ended."""


def _victim(name: str, main: int, processes: dict[int, tuple[int, str]]) -> int | None:
    if name == "main":
        return main
    for pid, (parent, command) in processes.items():
        if name == "drives" and "firmware-sim" in command:
            return pid
        if name == "controller" and " controller " in command:
            return pid
        if name == "recorder" and "spawn_main" in command and parent != 1:
            return pid
    return None


def process_table() -> Iterator[tuple[int, int, int, str]]:
    """(pid, parent pid, session, command line) of every process the kernel lists."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            command = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue  # ended while listed
        yield int(entry), int(stat[1]), int(stat[3]), command.decode(errors="replace")


def _session(leader: int) -> dict[int, tuple[int, str]]:
    """The processes of a session: pid -> (parent pid, command line)."""
    return {
        pid: (parent, command)
        for pid, parent, session, command in process_table()
        if session == leader
    }


def drives_end(log: Path) -> str:
    """What can.log says of the drives' end (see :attr:`Outcome.drives`)."""
    if not log.is_file() or not log.stat().st_size:
        return "no log"
    codec = Codec()
    last_velocity: dict[int, float] = {}
    idle_requested: dict[int, bool] = {}
    idle_reported: dict[int, bool] = {}
    try:
        messages = list(can.LogReader(log))
    except (ValueError, IndexError) as exc:
        return f"unreadable log ({exc})"
    for message in messages:
        try:
            frame = codec.decode(message)
        except ProtocolError:  # a frame the codec does not know, or a request: not a drive's
            continue
        node = frame.node
        # Only the host sends commands (a third client's log marks every frame received).
        if frame.command is Command.SET_INPUT_VEL:
            if idle_requested.get(node) and frame.signals["Input_Vel"] == 0.0:
                continue  # the stop sent again
            last_velocity[node] = frame.signals["Input_Vel"]
            idle_requested[node] = idle_reported[node] = False
        elif frame.command is Command.SET_AXIS_STATE:
            idle_requested[node] = frame.signals["Axis_Requested_State"] == AxisState.IDLE
        elif frame.command is Command.HEARTBEAT and node in last_velocity:
            idle_reported[node] = frame.signals["Axis_State"] == AxisState.IDLE
    if not last_velocity:
        return "not armed"
    running = [node for node in last_velocity if not idle_reported.get(node)]
    if running:  # the drives' process may have died with them: nobody said IDLE
        return "no IDLE after the last command: nodes " + ",".join(map(str, sorted(running)))
    stopped = all(v == 0.0 and idle_requested.get(n) for n, v in last_velocity.items())
    return "stopped" if stopped else "watchdog"


def _files_whole(out: Path) -> bool:
    from mecanum_hil.deploy.record.outputs import read_trace

    for name in ("trace.csv", "can.log"):
        path = out / name
        if path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            return False
    trace = out / "trace.csv"
    if trace.is_file() and trace.stat().st_size:
        try:
            read_trace(trace)
        except ValueError:
            return False
    summary = out / "summary.json"
    if summary.is_file():
        try:
            json.loads(summary.read_text())
        except ValueError:
            return False
    return True


def one_case(scenario_path: Path, out: Path, runner: str, killed: str, moment: Moment) -> Outcome:
    """One run of ``runner``, its process ``killed`` with SIGKILL at ``moment`` (or as soon as
    the process exists, if later)."""
    command = [sys.executable, "-m", "mecanum_hil", "run", str(scenario_path), "--out", str(out)]
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    launched = time.monotonic()
    # Our own interpreter and module, arguments built here: no shell, no outside input.
    main = subprocess.Popen(  # noqa: S603
        [*command, f"--{runner}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True, env=env,
    )  # fmt: skip
    seen: dict[int, tuple[int, str]] = {}
    victim = None
    phase, offset = moment
    since = launched if phase == "start-up" else None
    trace = out / "controller.csv"
    while main.poll() is None:
        seen.update(_session(main.pid))
        if since is None and trace.is_file() and trace.stat().st_size > 0:
            since = time.monotonic()  # the recorder's first rows: the drives armed, running
        if since is not None and time.monotonic() - since >= offset:
            victim = _victim(killed, main.pid, _session(main.pid))
            if victim is not None:
                break
        time.sleep(0.02)
    at = time.monotonic() - (since if since is not None else launched)
    if victim is not None:
        os.kill(victim, signal.SIGKILL)
    try:
        code = main.wait(timeout=120)
    except subprocess.TimeoutExpired:
        main.kill()
        code = main.wait()
    seen.update(_session(main.pid))
    deadline = time.monotonic() + GRACE
    left = [pid for pid in seen if Path(f"/proc/{pid}").exists()]
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = [pid for pid in seen if Path(f"/proc/{pid}").exists()]
    for pid in left:  # the matrix must not leave them to the next case
        os.kill(pid, signal.SIGKILL)
    return Outcome(
        runner=runner,
        killed=killed if victim is not None else f"{killed} (ended before)",
        moment=f"{phase} +{at:.1f} s",
        exit_status=code,
        drives=drives_end(out / "can.log"),
        summary=(out / "summary.json").is_file(),
        files_whole=_files_whole(out),
        left=len(left),
    )


def kill_matrix(
    scenario: config.Scenario,
    seed: int = 1,
    moments: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[Outcome]:
    """Every process of every runner killed at one instant of its start-up (STARTUP) and
    ``moments`` while it runs (RUNNING)."""
    rng = np.random.default_rng(seed)
    short = config.shortened(scenario, DURATION, longer=True)
    data = config.override(short, {"operator.port": 0}, "kill matrix").model_dump(mode="json")
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="kill-matrix-") as temporary:
        path = Path(temporary) / "scenario.yaml"
        path.write_text(yaml.safe_dump(data))
        for runner, names in RUNNERS.items():
            for killed in names:
                drawn = [("start-up", float(rng.uniform(*STARTUP)))]
                drawn += [("running", float(at)) for at in rng.uniform(*RUNNING, size=moments)]
                for moment in drawn:
                    out = Path(temporary) / "run"
                    # One directory for every case, as a bench reuses it, emptied: a run that
                    # ended before its first frame must not be read from the previous one's log.
                    shutil.rmtree(out, ignore_errors=True)
                    outcome = one_case(path, out, runner, killed, moment)
                    if progress is not None:
                        progress(f"{runner} {killed} at {outcome.moment}: {outcome.drives}")
                    outcomes.append(outcome)
    return outcomes


def format_matrix(outcomes: list[Outcome]) -> str:
    header = "| runner | killed | when | exit | drives on the wire | summary | files whole | left |"
    lines = [header, "|---|---|---|---|---|---|---|---|"]
    for o in outcomes:
        lines.append(
            f"| {o.runner} | {o.killed} | {o.moment} | {o.exit_status} | {o.drives} | "
            f"{'yes' if o.summary else 'no'} | {'yes' if o.files_whole else 'no'} | {o.left} |"
        )
    return "\n".join(lines)


def as_json(outcomes: list[Outcome]) -> list[dict[str, object]]:
    return [asdict(o) for o in outcomes]
