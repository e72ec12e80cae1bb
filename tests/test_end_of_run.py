"""Every end of a run leaves the drives at zero velocity and IDLE: read on the wire (can.log)."""

import json
import os

import numpy as np
import pytest
import yaml

from mecanum_hil.controller.node import NodeState
from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.record.outputs import RunDirectory, read_trace
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import StartupError
from tests.conftest import LOADED_MACHINE, scenario_data
from tests.wire import assert_stopped_on_the_wire, drive_ends

WHEEL_COLUMNS = [f"wheel_{key}" for key in ("fl", "fr", "rr", "rl")]


def short_file(tmp_path, **sections):
    data = scenario_data(
        duration=3.0,
        settle_time=1.0,
        sigma={"initial": 0, "switches": [[1.5, 1]]},
        operator={"port": 0},
        **sections,
    )
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def check_normal_end(out, duration=3.0):
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] is None and summary["ended_by"] == "completed"
    assert summary["all_idle"] is True
    assert set(summary["idle_confirmed"]) == {"fl", "fr", "rr", "rl"}
    # The drives report IDLE with their next heartbeat (every 100 ms), or one after it.
    assert 0 < summary["idle_latency"] <= 0.35
    columns, rows = read_trace(out / "trace.csv")
    assert rows[-1, columns.index("t")] == pytest.approx(duration)
    assert np.all(rows[-1, [columns.index(c) for c in WHEEL_COLUMNS]] == 0.0)
    assert np.any(rows[-2, [columns.index(c) for c in WHEEL_COLUMNS]] != 0.0)
    ends = assert_stopped_on_the_wire(out / "can.log")
    # The summary's confirmations are the heartbeats in the log (to the period of the log).
    for node, key in enumerate(("fl", "fr", "rr", "rl")):
        logged = ends[node].idle_reported_at
        assert summary["idle_confirmed"][key] == pytest.approx(logged, abs=0.011)
    return summary


@pytest.mark.parametrize("runner", ["lockstep", "--realtime"])
def test_a_run_that_reaches_its_end_stops_and_idles_every_drive(tmp_path, runner):
    path = short_file(tmp_path, **LOADED_MACHINE)
    out = tmp_path / "out"
    extra = [] if runner == "lockstep" else [runner]
    assert main(["run", str(path), "--out", str(out), "--no-noise", *extra]) == 0
    summary = check_normal_end(out)
    assert summary["mode"] == runner.removeprefix("--")
    if runner == "--realtime":
        # As on a robot, the drives are not in the controller's process.
        assert summary["pids"]["controller"] == os.getpid() != summary["pids"]["firmware"]
        assert summary["recording_lost"] == {"rows": 0, "frames": 0}


def test_a_start_up_that_fails_after_some_drives_armed_idles_them(tmp_path):
    scenario = config.validate(
        scenario_data(duration=5.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
    )
    out = RunDirectory(tmp_path / "out")
    out.begin()
    run = InProcessRun(scenario, out, noise=False, operator=False)
    while run.controller.state is not NodeState.ARMING:
        run.step()
    run.firmware.silence(3)  # node 3 (rl) loses power while the others arm
    with pytest.raises(StartupError, match=r"3 \(rl\) .*did not enter CLOSED_LOOP_CONTROL"):
        run.run()
    assert all(run.firmware.axes[n].state == 1 for n in (0, 1, 2))
    summary = json.loads((out.path / "summary.json").read_text())
    assert summary["stop_reason"].startswith("error: node ID(s) not ready within 2.0 s")
    assert summary["all_idle"] is False and summary["idle_confirmed"]["rl"] is None
    assert all(summary["idle_confirmed"][k] is not None for k in ("fl", "fr", "rr"))
    ends = assert_stopped_on_the_wire(out.path / "can.log", nodes=(0, 1, 2))
    assert ends[3].idle_requested_at is not None and ends[3].idle_reported_at is None


def test_bus_errors_that_stop_the_run_still_leave_the_drives_idle(tmp_path):
    path = short_file(tmp_path, faults={"seed": 5, "send_error_rate": 0.2})
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-noise"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"].startswith("bus send failed 3 times")
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(out / "can.log")


def test_a_stop_with_no_drive_answering_ends_after_the_stop_timeout(tmp_path):
    scenario = config.validate(
        scenario_data(
            duration=5.0,
            settle_time=1.0,
            sigma={"initial": 0, "switches": []},
            controller={"stop_timeout": 0.4, "brake_timeout": 0.3},
        )
    )
    run = InProcessRun(scenario, None, noise=False, operator=False)
    try:
        while run.controller.tau < 1.0:
            run.step()
        run.firmware.silence()
        stopped_at = None
        for _ in range(200):
            run.step()
            if stopped_at is None and run.controller.state is NodeState.STOPPING:
                stopped_at = run.clock
            if run.controller.ended:
                break
        assert stopped_at is not None and run.controller.ended
        # no encoder says the wheels rest: zero velocity for brake_timeout, then IDLE and its
        # wait for stop_timeout
        assert run.clock - stopped_at == pytest.approx(0.7, abs=scenario.period + 1e-9)
        figures = run.controller.shutdown_figures()
        assert figures["all_idle"] is False and figures["idle_latency"] is None
        assert set(figures["idle_confirmed"].values()) == {None}
    finally:
        run.close()


def test_drive_ends_reads_a_log_that_did_not_stop(tmp_path):
    """The wire check itself: a log whose last command is a speed is caught."""
    log = tmp_path / "can.log"
    log.write_text(
        "(0.010000) can0 00D#0000803F00000000 T\n(0.020000) can0 001#0000000008000000 R\n"
    )
    ends = drive_ends(log)
    assert ends[0].last_velocity == 1.0 and ends[0].idle_requested_at is None
    with pytest.raises(AssertionError, match=r"node 0: last Input_Vel 1\.0"):
        assert_stopped_on_the_wire(log, nodes=(0,))
