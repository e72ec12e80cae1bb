"""An interface that goes down in the middle of a run, on either side of the bus.

Each side has an interface of its own, the two ends of a vxcan tunnel (the kernel's CAN
counterpart of a veth pair): the controller on one end, the simulated drives on the other, so
that one side's interface can go down while the other's stays up. Both cases run at once.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from mecanum_hil.mecanum.protocol import AxisError, AxisState
from tests.guest.conftest import (
    HIL,
    Start,
    candump,
    ip,
    wait_for_heartbeats,
    wait_until_running,
    wire,
    write_scenario,
)

PAIRS = (("vxa", "vxb"), ("vxc", "vxd"))
"""(the controller's end, the drives' end) of each tunnel."""


@pytest.fixture
def tunnels() -> Iterator[None]:
    for host, drives in PAIRS:
        subprocess.run(["ip", "link", "del", host], stderr=subprocess.DEVNULL, check=False)
        ip("link", "add", "dev", host, "type", "vxcan", "peer", "name", drives)
        ip("link", "set", host, "up")
        ip("link", "set", drives, "up")
    yield
    for host, _ in PAIRS:
        subprocess.run(["ip", "link", "del", host], stderr=subprocess.DEVNULL, check=False)


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if not line.startswith("operator channel on")]


def test_a_lost_interface_stops_the_side_that_lost_it_with_one_line(
    tunnels: None, processes: Start, tmp_path: Path
) -> None:
    sides = {}
    for host, drives in PAIRS:
        bus = {"interface": "socketcan", "channel": host}
        scenario = write_scenario(tmp_path / f"{host}.yaml", duration=600.0, bus=bus)
        dump = candump(processes, drives, f"candump-{drives}")
        firmware = processes(
            f"firmware-{drives}", HIL, "firmware-sim", scenario, "--channel", drives
        )
        sides[host] = (scenario, dump, firmware)
    controllers = {}
    for host, _ in PAIRS:
        scenario, dump, _ = sides[host]
        wait_for_heartbeats(dump)
        controllers[host] = processes(
            f"controller-{host}", HIL, "controller", scenario, "--out", tmp_path / host, "--lean"
        )
    for controller in controllers.values():
        wait_until_running(controller.wait_for(r"operator channel on (tcp://\S+)").group(1))
    ip("link", "set", "vxa", "down")  # the controller's interface
    ip("link", "set", "vxd", "down")  # the drives' interface

    # The controller that lost its interface stops: one line naming it, no traceback.
    lost = controllers["vxa"]
    assert lost.wait() != 0
    assert "Traceback" not in lost.text()
    (line,) = error_lines(lost.text())
    assert "socketcan channel 'vxa'" in line and "Network is down" in line, line
    # Its drives' watchdogs disarm them: every heartbeat on their side ends in IDLE with
    # WATCHDOG_TIMER_EXPIRED, the last command they had zero or not.
    drives_dump = sides["vxa"][1]
    for node in range(4):
        # Axis_Error WATCHDOG_TIMER_EXPIRED (bit 24), Axis_State IDLE
        drives_dump.wait_for(rf" {(node << 5) | 1:03X}#0000000101")
    firmware = sides["vxa"][2]
    assert firmware.terminate() == 143  # SIGTERM ends it as systemctl stop does
    drives_dump.terminate()
    last = {}
    for _, node, name, signals in wire(drives_dump.stdout):
        if name == "Heartbeat":
            last[node] = signals
    for node in range(4):
        assert last[node]["Axis_State"] == AxisState.IDLE, last
        assert int(last[node]["Axis_Error"]) & AxisError.WATCHDOG_TIMER_EXPIRED, last
    summary = json.loads((tmp_path / "vxa" / "summary.json").read_text())
    assert summary["all_idle"] is False and "vxa" in (summary["stop_reason"] or summary["ended_by"])

    # The drives that lost theirs: the simulator ends with one line naming it; its controller
    # hears no more heartbeats and stops, saying which drives never confirmed IDLE.
    gone = sides["vxc"][2]
    assert gone.wait() != 0
    assert "Traceback" not in gone.text()
    (line,) = error_lines(gone.text())
    assert "socketcan channel 'vxd'" in line and "Network is down" in line, line
    orphan = controllers["vxc"]
    assert orphan.wait() == 1
    assert "Traceback" not in orphan.text()
    (line,) = error_lines(orphan.text())
    assert line.startswith("stopped: "), line
    assert line.endswith("no IDLE heartbeat from fl, fr, rr, rl"), line
    sides["vxc"][1].terminate()
