"""The controller against what real 0.6 drives send: every axis state, other tools' traffic,
slow encoder rates, and the electrical energy the drives report."""

import json
import subprocess
import sys

import can
import pytest
import yaml

from mecanum_hil.controller.node import NodeState
from mecanum_hil.deploy.bus.buses import open_bus, unique_channel
from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import StartupError
from tests.conftest import reference_database, scenario_data

VERSION = {
    "Protocol_Version": 2, "Hw_Version_Major": 4, "Hw_Version_Minor": 4,
    "Hw_Version_Variant": 58, "Fw_Version_Major": 0, "Fw_Version_Minor": 6,
    "Fw_Version_Revision": 10, "Fw_Version_Unreleased": 0,
}  # fmt: skip
ANTICOGGING = {
    "Axis_Error": 0, "Axis_State": 14, "Procedure_Result": 1, "Trajectory_Done_Flag": 1,
}  # fmt: skip


def scenario(duration=3.0, **sections):
    sigma = {"initial": 1, "switches": []}
    return config.validate(
        scenario_data(duration=duration, settle_time=1.0, sigma=sigma, **sections)
    )


def run_until(run, condition, limit=2_000):
    for _ in range(limit):
        if condition():
            return
        run.step()
    raise AssertionError("condition not reached")


def frame(node, name, **signals):
    spec = reference_database().get_message_by_name(f"Axis{node}_{name}")
    return can.Message(
        arbitration_id=spec.frame_id, data=spec.encode(signals, strict=True), is_extended_id=False
    )


def test_start_up_refuses_drives_whose_encoder_period_is_too_slow_for_stale_periods():
    run = InProcessRun(scenario(drive={"encoder_period": 0.1}), None, noise=False, operator=False)
    try:
        message = (
            r"node 0 \(fl\) sends Get_Encoder_Estimates every 100 ms; controller.stale_periods "
            r"= 8 allows 80 ms: set encoder_msg_rate_ms = 40 on the drive, or "
            r"controller.encoder_polling: true"
        )
        with pytest.raises(StartupError, match=message):
            run_until(run, lambda: False)
        assert run.controller.state is NodeState.STARTING  # no drive was armed
    finally:
        run.close()


def test_start_up_names_drives_that_send_no_encoder_estimates():
    run = InProcessRun(scenario(drive={"encoder_period": 0.0}), None, noise=False, operator=False)
    try:
        with pytest.raises(StartupError, match=r"no cyclic Get_Encoder_Estimates from node ID"):
            run_until(run, lambda: False)
    finally:
        run.close()


def test_with_rtr_polling_the_run_completes_against_slow_drives(tmp_path):
    data = scenario(
        duration=2.0, drive={"encoder_period": 0.1, "powers_period": 0.02},
        controller={"rate_hz": 100, "encoder_polling": True},
    )  # fmt: skip
    out = RunDirectory(tmp_path)
    out.begin()
    summary = InProcessRun(data, out, noise=False, operator=False).run()
    assert summary["stop_reason"] is None and summary["duration"] >= 1.99
    requests = [
        m
        for m in can.LogReader(tmp_path / "can.log")
        if m.is_remote_frame and m.arbitration_id == 0x009
    ]
    assert len(requests) >= 200  # one a period to node 0
    assert summary["energy_measured"] > 0 and summary["bad_frames"] == {}


def test_every_axis_state_is_understood_and_other_tools_traffic_is_foreign():
    # the torque check's own Get_Iq polls off: the tool's frame is the drive's last
    run = InProcessRun(
        scenario(controller={"torque_check": "off"}), None, noise=False, operator=False
    )
    tool = open_bus("virtual", run.channel)
    try:
        run_until(run, lambda: run.controller.state is NodeState.RUNNING)
        for message in (
            frame(1, "Get_Iq", Iq_Setpoint=1.0, Iq_Measured=0.9),
            frame(1, "Get_Temperature", FET_Temperature=30.0, Motor_Temperature=35.0),
            frame(2, "Get_Version", **VERSION),
            frame(2, "Get_Torques", Torque_Target=0.1, Torque_Estimate=0.1),
            can.Message(arbitration_id=0x075, is_remote_frame=True, dlc=8, is_extended_id=False),
        ):
            tool.send(message)
        run.step()
        run.step()
        counters = run.controller.counters
        assert counters.bad_frames == {}
        assert counters.foreign_frames == {
            "get_version": 1,
            "get_torques": 1,
            "get_temperature_request": 1,
        }  # Get_Iq and Get_Temperature are the drives' state (--ros publishes it): kept
        drive = run.controller.drives[1]
        assert (drive.iq, drive.fet_temperature, drive.motor_temperature) == pytest.approx(
            (0.9, 30.0, 35.0)
        )
        # A drive calibrating anticogging (state 14) is a drive that left closed loop, not noise.
        for _ in range(3):
            tool.send(frame(3, "Heartbeat", **ANTICOGGING))
            run.step()
        assert counters.bad_frames == {}
        assert run.controller.state is NodeState.STOPPING
        assert "ANTICOGGING_CALIBRATION" in run.controller.stop_reason
    finally:
        tool.shutdown()
        run.close()


def test_another_host_commanding_the_drives_keeps_the_controller_from_starting():
    run = InProcessRun(scenario(), None, noise=False, operator=False)
    other_host = open_bus("virtual", run.channel)
    try:
        other_host.send(frame(2, "Set_Input_Vel", Input_Vel=1.5, Input_Torque_FF=0.0))
        message = (
            r"another host commands the drives on .* \(SET_INPUT_VEL to 2 \(rr\)\): stop it "
            r"before starting this controller"
        )
        with pytest.raises(StartupError, match=message):
            run_until(run, lambda: False)
        # The refusal's stop sends nothing: this controller armed nothing, the other host's
        # drives are left as they are.
        run.controller.safe_stop("refused", run.controller.tau)
        assert run.controller.counters.frames_tx == 0
        assert run.controller.state is NodeState.STOPPED
    finally:
        other_host.shutdown()
        run.close()


def test_a_controller_that_finds_no_drives_says_so_once(tmp_path):
    data = scenario(controller={"rate_hz": 100, "startup_timeout": 0.3})
    path = tmp_path / "alone.yaml"
    path.write_text(yaml.safe_dump(data.model_dump(mode="json")))
    done = subprocess.run(
        [sys.executable, "-m", "mecanum_hil", "controller", str(path), "--interface", "virtual",
         "--channel", unique_channel(), "--out", str(tmp_path / "run"), "--operator-port", "0"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if not line.startswith("operator channel")]
    assert lines == [
        "mecanum-hil: error: no heartbeat from node ID(s) 0 (fl), 1 (fr), 2 (rr), 3 (rl) "
        "within 0.3 s"
    ]
    assert done.stdout == ""
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["ended_by"].startswith(
        "error: no heartbeat"
    )
