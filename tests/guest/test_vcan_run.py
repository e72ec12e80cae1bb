"""The stack on the kernel's SocketCAN: the simulated drives as a process on vcan0 (made by
deploy/can-up.sh --vcan), and what runs against them: a controller to its normal end through a
flood of other IDs, another tool and a second controller on the same bus."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from mecanum_hil.deploy.record.metrics import RUN_SUMMARY_KEYS
from tests.conftest import ROOT
from tests.guest.conftest import (
    HIL,
    Process,
    Processes,
    Start,
    candump,
    operator_line,
    record_figure,
    wait_for_heartbeats,
    wait_until_running,
    wire,
    write_scenario,
)
from tests.wire import assert_stopped_on_the_wire

CAN_UP = ROOT / "deploy" / "can-up.sh"
DRIVE_IDS = range(4)
DRIVE_SENDS = {"Heartbeat", "Get_Encoder_Estimates"}


@dataclass
class Drives:
    scenario: Path
    process: Process
    dry_run: subprocess.CompletedProcess[str]
    """``can-up.sh OTHER --vcan --dry-run`` for vcan7, run while the drives started."""


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Drives]:
    """vcan0 from the scenario by can-up.sh --vcan, and the simulated drives on it."""
    where = tmp_path_factory.mktemp("drives")
    subprocess.run(["ip", "link", "del", "vcan0"], stderr=subprocess.DEVNULL, check=False)
    scenario = write_scenario(where / "scenario.yaml")
    made = subprocess.run(["bash", str(CAN_UP), scenario, "--vcan"], capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    started = Processes(where)
    dump = candump(started, "vcan0")
    process = started("firmware", HIL, "firmware-sim", scenario, "--out", where / "drives")
    # While the drives start: a dry run for another interface (test_can_up_... reads it).
    other = write_scenario(where / "other.yaml", bus={"interface": "socketcan", "channel": "vcan7"})
    dry = subprocess.run(
        ["bash", str(CAN_UP), other, "--vcan", "--dry-run"], capture_output=True, text=True
    )
    wait_for_heartbeats(dump)
    dump.terminate()
    yield Drives(scenario, process, dry)
    assert process.terminate() == 143, process.text()  # as systemctl stop ends it
    started.close()
    subprocess.run(["ip", "link", "del", "vcan0"], check=False)


def test_can_up_made_the_scenarios_interface_and_a_dry_run_makes_none(drives: Drives) -> None:
    shown = subprocess.run(
        ["ip", "-details", "-json", "link", "show", "vcan0"], capture_output=True, text=True
    )
    link = json.loads(shown.stdout)[0]
    assert link["linkinfo"]["info_kind"] == "vcan" and "UP" in link["flags"]
    dry = drives.dry_run
    assert dry.returncode == 0, dry.stderr
    assert dry.stdout.splitlines() == ["ip link add dev vcan7 type vcan", "ip link set vcan7 up"]
    absent = subprocess.run(["ip", "link", "show", "vcan7"], capture_output=True, text=True)
    assert absent.returncode != 0  # the dry run touched nothing


def run_controller(processes: Start, drives: Drives, out: Path, *more: str) -> Process:
    return processes("controller", HIL, "controller", drives.scenario, "--out", out, *more)


def test_a_controller_process_runs_to_its_normal_end_through_a_flood_of_other_ids(
    drives: Drives, processes: Start, tmp_path: Path
) -> None:
    dump = candump(processes, "vcan0")
    out = tmp_path / "run"
    launched = time.time()
    controller = run_controller(processes, drives, out)
    url = controller.wait_for(r"operator channel on (tcp://\S+)").group(1)
    running = wait_until_running(url)
    # A third process floods the bus: node 24's Get_Version, 250 frames/s, an ID no filter of
    # the controller passes.
    flood = processes("cangen", "cangen", "vcan0", "-I", "300", "-L", "8", "-D", "i", "-g", "4")
    assert running["requested"] == "dexterous"
    assert operator_line(url, "MODE ENERGY_SAVING").startswith("OK")
    assert controller.wait() == 0, controller.text()
    flood.terminate()
    dump.terminate()

    # One line says how it ended; nothing else on either stream.
    lines = controller.text().strip().splitlines()
    assert [line for line in lines if not line.startswith("operator channel on")] == [
        f"controller: completed after 6.00 s of the scenario, 4 of 4 drives confirmed IDLE; "
        f"outputs in {out}/"
    ]
    # The wire: every drive's last Set_Input_Vel is zero, then IDLE, confirmed by a heartbeat.
    assert_stopped_on_the_wire(dump.stdout)
    frames = wire(dump.stdout)
    moving = [s["Input_Vel"] for _, _, name, s in frames if name == "Set_Input_Vel"]
    assert max(abs(v) for v in moving) > 0.5  # [rev/s]: the robot was driven, not only armed
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary)[: len(RUN_SUMMARY_KEYS)] == list(RUN_SUMMARY_KEYS)
    assert summary["ended_by"] == "completed" and summary["stop_reason"] is None
    assert summary["all_idle"] is True
    # The operator's request switched the mode during the run (dexterous -> energy-saving).
    switches = summary["switches"]
    assert [(s["from"], s["to"]) for s in switches] == [(1, 0)], switches
    assert 0.0 < switches[0]["t_requested"] < 6.0
    # The kernel filters: all the controller's Python code received came from its drives.
    flooded = sum(1 for _, node, _, _ in frames if node == 24)
    from_drives = sum(1 for _, n, name, _ in frames if n in DRIVE_IDS and name in DRIVE_SENDS)
    assert flooded > 250, flooded  # more than a second of flood during the run
    assert 0 < summary["frames_rx"] <= from_drives
    # A frame of node 24 that reached the node would be counted (unexpected_node): none did.
    assert summary["bad_frames"] == {} and summary["foreign_frames"] == {}
    # The README's start-up figure: from the command to its first frame (Clear_Errors).
    first = min(at for at, _, name, _ in frames if name == "Clear_Errors" and at > launched)
    record_figure("command_to_first_frame_s", round(first - launched, 2))


def test_other_hosts_on_the_bus_get_what_the_readme_says(
    drives: Drives, processes: Start, tmp_path: Path
) -> None:
    # The first controller runs until the test ends it: the second one's start-up takes longer
    # than a short scenario here.
    long = write_scenario(tmp_path / "long.yaml", duration=600.0)
    dump = candump(processes, "vcan0")
    out = tmp_path / "first"
    first = processes("first", HIL, "controller", long, "--out", out, "--lean")
    url = first.wait_for(r"operator channel on (tcp://\S+)").group(1)
    wait_until_running(url)
    running_since = time.time()
    # Another tool commands drive 0 (Set_Input_Vel 2.0 rev/s): the drive obeys it until the
    # controller's next command; the controller counts it, and goes on.
    tool = subprocess.run(["cansend", "vcan0", "00D#0000004000000000"], capture_output=True)
    assert tool.returncode == 0, tool.stderr
    # A second controller on the same interface sees the first one's commands and refuses to
    # start, sending nothing.
    second = processes("second", HIL, "controller", long, "--out", tmp_path / "second", "--lean")
    assert second.wait() == 2
    refused_at = time.time()
    status = json.loads(operator_line(url, "STATUS").removeprefix("OK "))
    assert status["state"] == "running"  # the first controller went on
    assert first.terminate() == 143, first.text()
    dump.terminate()

    refused = [line for line in second.text().splitlines() if "operator channel" not in line]
    assert len(refused) == 1, refused
    assert "another host commands the drives on socketcan channel 'vcan0'" in refused[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["foreign_frames"] == {"set_input_vel": 1}
    assert summary["ended_by"] == "interrupted by SIGTERM" and summary["all_idle"] is True
    # Between the first controller's start and the second one's refusal, no start-up frame
    # crossed the wire: the second sent nothing.
    during = [
        name
        for at, _, name, _ in wire(dump.stdout)
        if running_since <= at <= refused_at and name != "Set_Input_Vel" and name not in DRIVE_SENDS
    ]
    assert during == [], during
    assert_stopped_on_the_wire(dump.stdout)
