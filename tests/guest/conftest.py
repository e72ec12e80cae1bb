"""The guest suite's helpers: SocketCAN interfaces, the stack's commands as processes, the wire.

These tests run inside the Linux guest that tests/guest/run.sh boots (the host's kernel has no
CAN). What they assert is read off the wire: ``candump -L`` on the interface, decoded through
the project's DBC with cantools (tests/wire.py), never the stack's own can.log.

The guest is an emulated computer, many times slower than the host: every wait below is a
guard against a hang (HANG_GUARD), never an assertion on speed.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
import yaml

from tests.conftest import CONFIG, ROOT

HIL = ROOT / ".venv" / "bin" / "mecanum-hil"
OUT = Path(os.environ.get("MECANUM_HIL_GUEST_OUT", ROOT / "runs" / "guest"))
HANG_GUARD = 600.0
"""[s] Longest any step may take before the test calls it hung (start-ups take tens of seconds
here, identify's fit minutes)."""

SCENARIO: dict[str, Any] = {
    "duration": 6.0,
    "robot": {
        "wheel_radius": 0.05,
        "half_length": 0.2,
        "half_width": 0.15,
        "max_wheel_speed": 30.0,
    },
    "initial_state": {"x": 0.0, "y": 0.0, "theta": 0.0, "v1": 0.3, "v2": 0.0},
    "trajectory": {
        "position": {"type": "line", "start": [0.0, 0.0], "velocity": [0.3, 0.0]},
        "orientation": {"type": "constant", "value": 0.0},
    },
    "gains": {
        "position_p": [1.0, 1.0],
        "position_d": [1.0, 1.0],
        "orientation": 0.75,
        "transversal": 0.65,
    },
    "sigma": {"initial": 1},
    "supervisor": {"min_sagittal_speed": 0.1, "fallback_sagittal_speed": 0.05},
    # An emulated machine: a slow loop and bounds it cannot trip (the bounds are tested in
    # lockstep on the host: four real-time processes here once stalled a loop for 3 s); the
    # drives' watchdog still acts within seconds.
    "controller": {
        "rate_hz": 20,
        "stale_periods": 200,
        "watch_periods": 200,
        "heartbeat_timeout": 10.0,
        "startup_timeout": 30.0,
        "stop_timeout": 5.0,
        # the round trip start-up measures is the emulated machine's, hundreds of ms
        "delay_tolerance": None,
        # its simulated drives fall seconds behind and repeat their frames (tested on the host)
        "encoder_check": "off",
        # nor the torques' Get_Iq polls, 8 frames more a period (tested on the host)
        "torque_check": "off",
    },
    # Nor can its loop track: a run's end is judged on the wire here, the tracking on the host
    "limits": {"max_rms_error": None, "max_limited_share": 1.0},
    "drive": {"physics_step": 0.01, "encoder_period": 0.05, "watchdog_timeout": 10.0},
    # The kinematic plant: half the dynamic one's CPU a step, for an emulated CPU that the
    # simulated drives' physics otherwise falls behind the wall clock on (the plant's physics
    # is tested on the host; these tests are about the kernel's CAN stack).
    "plant": {"model": "kinematic"},
    "bus": {"interface": "socketcan", "channel": "vcan0"},
    "operator": {"port": 0},
}


def write_scenario(path: Path, **sections: Any) -> Path:
    """SCENARIO with top-level sections replaced, as a YAML file."""
    data = {**json.loads(json.dumps(SCENARIO)), **sections}
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True)


@pytest.fixture
def vcan0() -> Iterator[str]:
    """A fresh vcan0, removed after the test."""
    subprocess.run(["ip", "link", "del", "vcan0"], stderr=subprocess.DEVNULL, check=False)
    ip("link", "add", "dev", "vcan0", "type", "vcan")
    ip("link", "set", "vcan0", "up")
    yield "vcan0"
    subprocess.run(["ip", "link", "del", "vcan0"], stderr=subprocess.DEVNULL, check=False)


class Process:
    """A command of the test, its output in files, in a process group of its own."""

    def __init__(self, name: str, args: list[str], where: Path, suffix: str = ".out") -> None:
        self.name = name
        self.stdout = where / f"{name}{suffix}"
        self.stderr = where / f"{name}.err"
        with self.stdout.open("wb") as out, self.stderr.open("wb") as err:
            # faulthandler: a hung process dumps its threads' stacks on SIGABRT (see kill).
            env = {**os.environ, "PYTHONFAULTHANDLER": "1"}
            self.popen = subprocess.Popen(
                args,
                stdout=out,
                stderr=err,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )

    def text(self) -> str:
        return self.stdout.read_text(errors="replace") + self.stderr.read_text(errors="replace")

    def wait_for(self, pattern: str, guard: float = HANG_GUARD) -> re.Match[str]:
        """The first match of ``pattern`` in the output, waiting while the process lives."""
        end = time.monotonic() + guard
        while True:
            found = re.search(pattern, self.text())
            if found:
                return found
            if self.popen.poll() is not None:
                raise AssertionError(f"{self.name} ended ({self.popen.returncode}):\n{self.text()}")
            if time.monotonic() > end:
                raise AssertionError(f"{self.name}: no {pattern!r} in {guard} s:\n{self.text()}")
            time.sleep(0.2)

    def wait(self, guard: float = HANG_GUARD) -> int:
        try:
            return self.popen.wait(guard)
        except subprocess.TimeoutExpired:
            self.dump_stacks()
            self.kill()
            raise AssertionError(f"{self.name} hung:\n{self.text()}") from None

    def dump_stacks(self) -> None:
        """Where a hung Python process is: its threads' stacks on its stderr (faulthandler)."""
        if self.popen.poll() is None:
            os.kill(self.popen.pid, signal.SIGABRT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(30.0)

    def terminate(self, guard: float = HANG_GUARD) -> int:
        """SIGTERM, then the exit status (a process that ignores it is killed and fails)."""
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGTERM)
        return self.wait(guard)

    def kill(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait()


Start = Callable[..., Process]


class Processes:
    """Starts processes with their output in ``where`` (under OUT: the host reads it while the
    guest runs); ``close`` kills what is left."""

    def __init__(self, where: Path) -> None:
        self.where = where
        self.started: list[Process] = []

    def __call__(self, name: str, *args: str | Path, suffix: str = ".out") -> Process:
        process = Process(name, [str(a) for a in args], self.where, suffix)
        self.started.append(process)
        return process

    def close(self) -> None:
        for process in self.started:
            process.kill()


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Start]:
    """Starts the test's processes; kills what is left at its end."""
    started = Processes(tmp_path)
    yield started
    started.close()


CANDUMP_BUFFER = 16 << 20
"""candump's socket receive buffer [bytes] (SO_RCVBUFFORCE, as root in the guest): the default
(about a thousand frames) overflowed on an emulated CPU beside a CPU-bound host process, and
candump lost a drive's Set_Axis_State IDLE that the controller's own can.log shows it sent."""


def candump(start: Start, channel: str, name: str = "candump") -> Process:
    """``candump -L`` of the interface into NAME.log (python-can reads it by that suffix)."""
    return start(name, "candump", "-r", str(CANDUMP_BUFFER), "-L", channel, suffix=".log")


def wait_for_heartbeats(dump: Process, nodes: tuple[int, ...] = (0, 1, 2, 3)) -> None:
    """Until every node's heartbeat (ID node << 5 | 0x01) has crossed the wire."""
    for node in nodes:
        dump.wait_for(rf" {(node << 5) | 1:03X}#")


def operator_line(url: str, line: str) -> str:
    """One line to the operator channel at tcp://HOST:PORT, its answer."""
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=HANG_GUARD) as connection:
        connection.sendall(line.encode() + b"\n")
        answer = connection.makefile("r").readline()
    return answer.strip()


def wait_until_running(url: str) -> dict[str, Any]:
    """The controller's STATUS once its state is running (an error once it stopped instead).

    One connection asked again and again: a connection a poll, on a loop this slow to serve
    the channel, fills ``operator.max_connections`` with ones it has not yet seen closed."""
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    end = time.monotonic() + HANG_GUARD
    with socket.create_connection((host, int(port)), timeout=HANG_GUARD) as connection:
        answers = connection.makefile("r")
        while time.monotonic() < end:
            connection.sendall(b"STATUS\n")
            status = json.loads(answers.readline().strip().removeprefix("OK "))
            if status["state"] == "running":
                return dict(status)
            if status["state"] in ("stopping", "stopped"):
                raise AssertionError(f"the controller stopped before running: {status}")
            time.sleep(0.2)
    raise AssertionError("the controller never reached running")


def interface_counters(channel: str) -> dict[str, int]:
    """The interface's statistics (ip -s -j link): rx/tx packets and drops."""
    shown = subprocess.run(
        ["ip", "-s", "-j", "link", "show", channel], capture_output=True, text=True, check=True
    )
    stats = json.loads(shown.stdout)[0]["stats64"]
    return {
        "rx_packets": stats["rx"]["packets"],
        "rx_dropped": stats["rx"]["dropped"],
        "tx_packets": stats["tx"]["packets"],
        "tx_dropped": stats["tx"]["dropped"],
    }


DBC = cantools.database.load_file(str(CONFIG / "odrive_cansimple.dbc"), frame_id_mask=0x1F)


def wire(path: Path) -> list[tuple[float, int, str, dict[str, float]]]:
    """(time [s], node, message, signals) of every data frame in a ``candump -L`` file whose ID
    the DBC knows, decoded by it (frames of other IDs are (time, node, "", {}))."""
    frames: list[tuple[float, int, str, dict[str, float]]] = []
    for message in can.LogReader(path):
        if message.is_remote_frame:
            continue
        node = message.arbitration_id >> 5
        try:
            decoded = DBC.get_message_by_frame_id(message.arbitration_id)  # type: ignore[union-attr]
        except KeyError:
            frames.append((message.timestamp, node, "", {}))
            continue
        signals = decoded.decode(bytes(message.data), decode_choices=False)
        frames.append((message.timestamp, node, decoded.name, dict(signals)))  # type: ignore[arg-type]
    return frames


def record_figure(name: str, value: object) -> None:
    """A figure the guest measured (not asserted: its speed is the emulator's), in
    OUT/figures.json for the README."""
    path = OUT / "figures.json"
    figures = json.loads(path.read_text()) if path.exists() else {}
    figures[name] = value
    path.write_text(json.dumps(figures, indent=2) + "\n")
