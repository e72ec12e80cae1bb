"""``mecanum-hil identify`` against the simulated drives as a process on a vcan interface of
their own (vcan1: the guest suite runs this module beside test_vcan_run.py)."""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.guest.conftest import (
    HIL,
    Start,
    candump,
    ip,
    record_figure,
    wait_for_heartbeats,
    wire,
    write_scenario,
)
from tests.wire import assert_stopped_on_the_wire

DRIVE_IDS = range(4)


@pytest.fixture
def vcan1() -> Iterator[str]:
    subprocess.run(["ip", "link", "del", "vcan1"], stderr=subprocess.DEVNULL, check=False)
    ip("link", "add", "dev", "vcan1", "type", "vcan")
    ip("link", "set", "vcan1", "up")
    yield "vcan1"
    subprocess.run(["ip", "link", "del", "vcan1"], stderr=subprocess.DEVNULL, check=False)


def test_identify_against_the_simulated_drives_over_vcan1(
    vcan1: str, processes: Start, tmp_path: Path
) -> None:
    bus = {"interface": "socketcan", "channel": vcan1}
    scenario = write_scenario(tmp_path / "robot.yaml", bus=bus)
    dump = candump(processes, vcan1)
    drives = processes("firmware", HIL, "firmware-sim", scenario)
    wait_for_heartbeats(dump)
    written = tmp_path / "written.yaml"
    written.write_text(scenario.read_text())
    identify = processes(
        "identify", HIL, "identify", scenario, "--write", written, "--out", tmp_path / "identify"
    )
    code = identify.wait()
    assert drives.terminate() == 143  # SIGTERM ends it as systemctl stop does
    dump.terminate()

    assert_stopped_on_the_wire(dump.stdout)
    frames = wire(dump.stdout)
    # The excitation reached every drive (steps well away from zero), as frames on vcan1.
    for node in DRIVE_IDS:
        commands = [s["Input_Vel"] for _, n, m, s in frames if n == node and m == "Set_Input_Vel"]
        assert max(abs(v) for v in commands) > 1.0, node
    assert "drives at zero velocity and IDLE (confirmed by heartbeat)" in identify.text()
    # The fit's accuracy is tested on the host: here the experiment's loop runs tens of
    # milliseconds late, which the fit takes for lag, and on an emulated CPU beside a CPU-bound
    # host process the drives' process sent a fresh speed in one period of seventeen (28
    # speeds for 474 commands). A fit that did not converge is said, exit 1, and nothing is
    # written; one that did is written under controller:.
    converged = code == 0
    record_figure("identify_converged", converged)
    if converged:
        values = re.search(r"controller: \{[^}]*\}", written.read_text())
        assert values is not None, written.read_text()
        assert "drive_lag" in values.group(0) and "ramp_rate" in values.group(0)
    elif code == 2:  # so few fresh speeds that no fit is tried: said in one line, exit 2
        assert "encoder samples, too few to fit" in identify.text(), identify.text()
        assert written.read_text() == scenario.read_text()  # nothing written
    else:
        assert code == 1, identify.text()
        assert "did not converge in 40 steps: these values are not to be used" in identify.text()
        assert written.read_text() == scenario.read_text()  # nothing written
