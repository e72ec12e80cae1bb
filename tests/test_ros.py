"""--ros over a real DDS: a user's rclpy program (tests/ros_client.py, a process of its own) reads
and drives a run while it goes.

Each test has a ROS_DOMAIN_ID of its own and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: DDS talks
to 127.0.0.1 only. The tests skip, with the reason, only where ROS 2's wheels cannot be imported
(``pip install 'mecanum-hil[ros]'``); under ``MECANUM_HIL_REQUIRE_ROS=1`` (.ci/run) they fail.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from mecanum_hil.deploy import cli
from mecanum_hil.mecanum.kinematics import forward

ROOT = Path(__file__).resolve().parent.parent
CLIENT = Path(__file__).with_name("ros_client.py")


def _wheels_missing() -> str | None:
    try:
        import diagnostic_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
        import rosgraph_msgs.msg  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import std_srvs.srv  # noqa: F401
    except Exception as exc:  # an absent wheel, or one whose libraries do not load
        return f"{type(exc).__name__}: {exc}"
    return None


MISSING = _wheels_missing()
needs_ros = pytest.mark.skipif(
    MISSING is not None and os.environ.get("MECANUM_HIL_REQUIRE_ROS") != "1",
    reason=f"ROS 2's wheels cannot be imported ({MISSING}): pip install 'mecanum-hil[ros]'",
)
_domains = itertools.count()
PERIODS = 0.025
"""[s] Between the controller's process answering a request (the node time of its last
command then) and its effect in the trace, at most: in lockstep the answer runs beside the
steps, the effect in the period under way or the next (100 Hz)."""


def ros_environment() -> dict[str, str]:
    """A domain of this test's own, discovery on localhost only."""
    if MISSING is not None:
        pytest.fail(f"MECANUM_HIL_REQUIRE_ROS=1 and ROS 2's wheels cannot be imported: {MISSING}")
    domain = 10 + (os.getpid() * 3 + next(_domains)) % 90
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
    }


def scenario_file(
    tmp_path: Path,
    drive: dict[str, Any] | None = None,
    controller: dict[str, Any] | None = None,
    **ros: Any,
) -> Path:
    data = yaml.safe_load((ROOT / "config" / "circle.yaml").read_text())
    data["ros"] = ros
    data["drive"].update(drive or {})
    data["controller"].update(controller or {})
    path = tmp_path / "circle-ros.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_with_client(
    tmp_path: Path, config: Path, client_args: list[str], run_args: list[str], namespace: str = ""
) -> tuple[dict[str, Any], dict[str, Any], list[str], np.ndarray]:
    """The client first (it prints ready), then the run; what each saw."""
    env = ros_environment()
    received = tmp_path / "client.json"
    client = subprocess.Popen(
        [sys.executable, str(CLIENT), "--out", str(received), "--namespace", namespace,
         "--timeout", "150", *client_args],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert client.stdout is not None
        assert client.stdout.readline().strip() == "ready", client.stderr.read()  # type: ignore[union-attr]
        out = tmp_path / "run"
        run = subprocess.run(
            [sys.executable, "-m", "mecanum_hil", "run", str(config), "--out", str(out), "--ros",
             "--operator-port", "0", *run_args],
            env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        client.wait(timeout=30)
    finally:
        if client.poll() is None:
            client.kill()
            client.wait()
    assert client.returncode == 0, client.stderr.read()  # type: ignore[union-attr]
    summary = json.loads((out / "summary.json").read_text())
    with (out / "trace.csv").open() as handle:
        rows = list(csv.reader(handle))
    return json.loads(received.read_text()), summary, rows[0], np.array(rows[1:], dtype=float)


def test_without_the_wheels_ros_says_what_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "rclpy" else real(name, *a)
    )
    out = tmp_path / "run"
    assert cli.main(["run", "circle", "--out", str(out), "--ros"]) == 2
    assert cli.main(["controller", "circle", "--out", str(out), "--ros"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert (
        lines
        == [
            "mecanum-hil: error: --ros needs ROS 2's Python wheels (rclpy not found): "
            "pip install 'mecanum-hil[ros]'"
        ]
        * 2
    )
    assert not out.exists()  # refused before the run made anything


@needs_ros
def test_a_user_reads_the_run_on_ros2_as_trace_csv_holds_it(tmp_path: Path) -> None:
    config = scenario_file(tmp_path, {"bus_voltage_period": 0.5}, wait_for_subscriber=20.0)
    got, summary, columns, trace = run_with_client(tmp_path, config, [], ["--duration", "3"])
    col = {name: i for i, name in enumerate(columns)}
    ros = summary["ros"]
    assert ros["dropped"] == 0 and ros["died"] is None
    odom = got["got"]["odom"]
    # What was published from the first message received on: at least 98 % arrived.
    first = odom[0]["ns"]
    rows = {round(t * 1e9): row for t, row in zip(trace[:, col["t_odometry"]], trace, strict=True)}
    published = [ns for ns in rows if ns >= first]
    received = {m["ns"] for m in odom}
    assert len(received & set(published)) >= 0.98 * len(published) > 250
    assert ros["published"]["odom"] - len(odom) <= 0.02 * ros["published"]["odom"] + 5
    # Rates from the header stamps: one message a control period (100 Hz).
    stamps = np.array(sorted(received & set(published))) * 1e-9
    assert np.median(np.diff(stamps)) == pytest.approx(0.01, abs=1e-6)
    # REP 105 frames; the odometry equal to the trace's, to 1e-9.
    assert {(m["frame"], m["child"]) for m in odom} == {("odom", "base_link")}
    geometry_r, geometry_k = 0.05, 0.35
    from mecanum_hil.mecanum.kinematics import Geometry

    geometry = Geometry(geometry_r, geometry_k)
    compared = 0
    for message in odom:
        row = rows.get(message["ns"])
        if row is None:
            continue  # the stop's periods: odometry with no trace row
        wheels = [row[col[f"wheel_meas_{w}"]] for w in ("fl", "fr", "rr", "rl")]
        _, _, wz = forward(geometry, *wheels)
        expected = (row[col["x"]], row[col["y"]], row[col["theta"]], row[col["v1_meas"]],
                    row[col["v2_meas"]], wz)  # fmt: skip
        actual = (message["x"], message["y"], message["theta"], message["vx"], message["vy"],
                  message["wz"])  # fmt: skip
        assert math.remainder(actual[2] - expected[2], 2 * math.pi) == pytest.approx(0, abs=1e-9)
        assert actual[:2] + actual[3:] == pytest.approx(expected[:2] + expected[3:], abs=1e-9)
        compared += 1
    assert compared >= 0.98 * len(published)
    cov = odom[0]["pose_cov"]
    assert [cov[7 * i] for i in range(6)] == [0.001, 0.001, 1e6, 1e6, 1e6, 0.01]
    # The simulator's true pose on a topic of its own, the trace's x_true at the same instant.
    truth = {m["ns"]: m for m in got["got"]["true_pose"]}
    by_time = {round(t * 1e9): row for t, row in zip(trace[:, col["t_node"]], trace, strict=True)}
    matched = [(truth[ns], row) for ns, row in by_time.items() if ns in truth]
    assert len(matched) > 250
    for message, row in matched:
        assert (message["x"], message["y"]) == pytest.approx(
            (row[col["x_true"]], row[col["y_true"]]), abs=1e-9
        )
        assert message["frame"] == "odom"
    # Joints: four wheels with their effort (--ros turns the drives' Get_Iq on).
    joints = got["got"]["joint_states"]
    assert len(joints) >= 0.98 * len(odom)
    assert joints[0]["name"] == ["wheel_fl_joint", "wheel_fr_joint", "wheel_rr_joint",
                                 "wheel_rl_joint"]  # fmt: skip
    assert all(len(j["effort"]) == 4 for j in joints)
    assert max(abs(e) for j in joints for e in j["effort"]) > 0.05
    # One status per drive and one for the controller; /clock in simulated time.
    diagnostics = got["got"]["diagnostics"]
    assert len(diagnostics) >= 3
    names = [s["name"] for s in diagnostics[-1]["status"]]
    assert names == [f"mecanum_hil: drive {w}" for w in ("fl", "fr", "rr", "rl")] + [
        "mecanum_hil: controller"
    ]
    drive = diagnostics[1]["status"][0]
    assert drive["values"]["bus_voltage_V"] == "24.00" and drive["level"] == 0
    assert drive["values"]["fet_temperature_degC"] != "not reported"
    clock = got["got"]["clock"]
    assert clock == sorted(clock) and len(clock) >= 0.98 * ros["published"]["/clock"]
    assert set(got["got"]["mode"]) <= {"energy-saving", "dexterous"}


@needs_ros
def test_sigma_stop_and_resume_from_ros2_take_effect_on_the_wire(tmp_path: Path) -> None:
    config = scenario_file(
        tmp_path, namespace="/robot1", diagnostics_rate_hz=10.0, wait_for_subscriber=20.0
    )
    calls = ["--call", "set_dexterous=true@1.0", "--call", "stop@1.6", "--call", "resume@2.4"]
    got, summary, columns, trace = run_with_client(
        tmp_path, config, [*calls, "--publish-sigma", "0@3.0", "--publish-sigma", "7@3.2"],
        ["--duration", "4"], namespace="/robot1",
    )  # fmt: skip
    col = {name: i for i, name in enumerate(columns)}
    answers = {
        c["name"] + ("" if c["kind"] == "call" else f"={c['value']}"): c for c in got["calls"]
    }
    assert answers["set_dexterous"]["success"] is True
    assert answers["set_dexterous"]["message"] == "mode DEXTEROUS requested"
    assert (answers["stop"]["success"], answers["stop"]["message"]) == (True, "stopping")
    assert (answers["resume"]["success"], answers["resume"]["message"]) == (True, "resuming")
    # The sigma switch: requested in the trace from the call on (what the client had seen of
    # the run when it called) and from the period after the controller's process answered it
    # (summary.json's ros.answers: the node time of its last period then), active on the wire.
    executed = {a["request"]: a["t_node"] for a in summary["ros"]["answers"]}
    t_node, requested = trace[:, col["t_node"]], trace[:, col["sigma_requested"]]
    call = answers["set_dexterous"]
    switched = t_node[np.argmax((requested == 1) & (t_node > 0.5))]
    assert call["called_at"] <= switched
    assert abs(switched - executed["MODE DEXTEROUS"]) <= PERIODS
    assert (requested[(t_node >= switched) & (t_node < 3.0)] == 1).all()
    assert (requested[t_node < 1.0] == 0).all()
    # On the wire: the controller's diagnostics carry the request, sigma the active mode (the
    # supervisor's: dexterous while energy-saving would be singular, at rest).
    asked = [
        (d["ns"] * 1e-9, s["values"]["sigma_requested"])
        for d in got["got"]["diagnostics"]
        for s in d["status"]
        if s["name"] == "mecanum_hil: controller"
    ]
    assert {v for at, v in asked if 0.3 < at < call["called_at"]} == {"0"}
    assert {v for at, v in asked if switched + 0.1 < at < 3.0} == {"1"}
    assert set(got["got"]["sigma"]) <= {0, 1} and 1 in got["got"]["sigma"]
    # Back to energy-saving by the topic at 3.0 s (a topic has no answer: its way to the
    # controller is not bounded here, on a loaded machine), for good; sigma_request 7 refused.
    back = t_node[np.argmax((requested == 0) & (t_node > 3.0))]
    assert back > 3.0 and (requested[t_node >= back] == 0).all()
    assert summary["ros"]["refused"] == 1 and summary["ros"]["requests"]["sigma_request"] == 2
    # STOP: no trace row while paused (the one gap in t_node), the reference time frozen, the
    # wheels to rest on the wire, the controller's diagnostics say paused; RESUME: it goes on.
    gaps = np.diff(t_node)
    gap = int(np.argmax(gaps))
    paused_at, resumed_at = t_node[gap], t_node[gap + 1]
    assert gaps[gap] > 0.3 and np.sort(gaps)[-2] < 0.015
    stop, resume = answers["stop"], answers["resume"]
    assert stop["called_at"] <= paused_at and resume["called_at"] <= resumed_at
    assert abs(paused_at - executed["STOP"]) <= PERIODS
    assert abs(resumed_at - executed["RESUME"]) <= PERIODS
    tau = trace[:, col["t"]]
    assert tau[gap + 1] == pytest.approx(tau[gap] + 0.01, abs=1e-9)
    odom = got["got"]["odom"]
    still = [m for m in odom if paused_at + 0.5 < m["ns"] * 1e-9 < resumed_at]
    assert still and max(math.hypot(m["vx"], m["vy"]) for m in still) < 0.02
    states = [
        s["values"]["state"]
        for d in got["got"]["diagnostics"]
        for s in d["status"]
        if s["name"] == "mecanum_hil: controller" and paused_at + 0.05 < d["ns"] * 1e-9 < resumed_at
    ]
    assert states and set(states) == {"paused"}
    assert max(t_node) > resumed_at + 1.0 and summary["stop_reason"] is None


@needs_ros
def test_a_planner_drives_the_run_by_a_path_and_a_teleop_by_a_twist(tmp_path: Path) -> None:
    from mecanum_hil.controller.replacement import TimedPath

    config = scenario_file(tmp_path, wait_for_subscriber=20.0)
    steps = "0,0,0,0;1.5,0.3,0.2,0.3;3.0,0.5,0.2,0.3"
    client = [
        "--twist", "0.2,0,0@1.0-1.5",  # teleop: 0.2 m/s ahead for half a second
        "--path", f"2.2:map:{steps}",  # refused: not in odom
        "--path", "2.3:odom:0,0,0,0;1,0.1,0,0;0.5,0.2,0,0",  # refused: stamps not increasing
        "--path", f"2.5:odom:{steps}",
    ]  # fmt: skip
    got, summary, columns, trace = run_with_client(tmp_path, config, client, ["--duration", "14"])
    col = {name: i for i, name in enumerate(columns)}
    assert got["got"]["reference_status"][:2] == [
        "path refused: its frame is 'map', not 'odom'",
        "path refused: the stamps must increase (by 1 ms at least): pose 2 is -0.500000 s after "
        "pose 1",
    ]
    taken_line = got["got"]["reference_status"][2]
    assert taken_line.startswith("path taken: a path of 3 poses over 3.00 s, from the next period")
    references = summary["ros"]["references"]
    twists = [r for r in references["first"] if r["reference"].startswith("a twist")]
    paths = [r for r in references["first"] if r["reference"].startswith("a path")]
    assert twists[0]["reference"] == "a twist (0.2 m/s, 0 m/s, 0 rad/s) in the body frame"
    assert len(paths) == 1 and summary["ros"]["refused"] == 2
    # The twist taken from its first message on (a topic: its way is not bounded here, on a
    # loaded machine), before the path.
    sent = got["twists"][0]["sent_at"]
    assert sent[0] <= twists[0]["t_node"] < paths[0]["t_node"]
    # The path from the period it was taken at: the trace's reference is its spline.
    poses = [c for c in got["calls"] if c["kind"] == "path"][-1]["poses"]
    path = TimedPath([p[0] for p in poses], [p[1:] for p in poses]).at(paths[0]["t"])
    tau = trace[:, col["t"]]
    after = trace[(tau >= paths[0]["t"] - 1e-9) & (tau < tau[-1] - 1e-9)]
    assert len(after) > 100  # taken 0.1-2.4 s after it was sent, as loaded as the machine is
    for row in after:
        sample = path(row[col["t"]])
        assert (row[col["x_d"]], row[col["y_d"]], row[col["theta_d"]]) == pytest.approx(
            (sample.x[0], sample.y[0], sample.theta[0]), abs=1e-9
        )
    # The odometry on the wire is the trace's, and ends near the path's last pose once the path
    # had 2.5 s to settle (a client that reads the run seconds behind, on a loaded machine,
    # publishes it that much later: 4.1 s at load 21, the run of 14 s leaves 5.5 s for that).
    end = trace[-1]
    (last,) = [m for m in got["got"]["odom"] if m["ns"] == round(end[col["t_odometry"]] * 1e9)]
    assert (last["x"], last["y"]) == pytest.approx((end[col["x"]], end[col["y"]]), abs=1e-9)
    assert path.end + 2.5 <= tau[-1] + 1e-9, f"the path was taken at t={paths[0]['t']:.2f} s"
    assert math.hypot(last["x"] - poses[-1][1], last["y"] - poses[-1][2]) < 0.05
    assert summary["stop_reason"] is None


@needs_ros
def test_the_simulators_process_publishes_the_true_pose_in_real_time(tmp_path: Path) -> None:
    # A real-time run on a loaded machine: the drives' frames may come late (stale_periods 8 is
    # 80 ms); this test is about where the true pose comes from, not about the loop.
    config = scenario_file(tmp_path, controller={"stale_periods": 100}, wait_for_subscriber=20.0)
    got, summary, _, _ = run_with_client(tmp_path, config, [], ["--realtime", "--duration", "3"])
    firmware = json.loads((tmp_path / "run" / "firmware.json").read_text())
    truth, odom = got["got"]["true_pose"], got["got"]["odom"]
    # Not the controller's: its bridge publishes no true pose in real time.
    assert "sim/true_pose" not in summary["ros"]["published"]
    published = firmware["ros"]["published"]["sim/true_pose"]
    # One a period (the drives' tick just after each period's start: they fall behind the wall
    # clock on a loaded machine); a reader that does not keep up with the real-time run loses
    # the oldest of a topic's 100 (86 % received at load 19, 43 % at load 26 beside the other
    # tests: the share is the machine's, not asserted; odom's 98 % is the lockstep test's).
    assert firmware["ros"]["dropped"] == 0 and published > 250 and len(truth) > 100
    assert {m["frame"] for m in truth} == {"odom"}
    stamps = np.array([m["ns"] for m in truth])
    assert (np.diff(stamps) > 0).all()
    # The same clock as odom's (the runners' shared start): the true pose beside the odometry.
    near = []
    for message in odom:
        i = int(np.argmin(np.abs(stamps - message["ns"])))
        if abs(stamps[i] - message["ns"]) < 5e6:
            near.append(math.hypot(truth[i]["x"] - message["x"], truth[i]["y"] - message["y"]))
    assert len(near) > 50 and max(near) < 0.1


def test_a_period_record_is_the_row_in_its_fixed_type() -> None:
    from mecanum_hil.deploy.ros.records import RECORD_DTYPE, RecordMaker
    from mecanum_hil.deploy.runs.lockstep import InProcessRun
    from mecanum_hil.mecanum import config
    from tests.conftest import scenario_data

    sigma = {"initial": 1, "switches": []}
    data = scenario_data(
        duration=3.0,
        settle_time=1.0,
        sigma=sigma,
        drive={"iq_period": 0.01, "temperature_period": 0.1},
    )
    run = InProcessRun(config.validate(data), None, operator=False)
    try:
        maker = RecordMaker(run.controller)
        records = []
        for _ in range(300):
            t = run.steps * run.scenario.period
            count = len(run.rows)
            run.step()
            row = run.rows[-1] if len(run.rows) > count else None
            records.append((maker.make(t, row), row))
        typed = np.array([r for r, _ in records], dtype=RECORD_DTYPE)
    finally:
        run.close()
    running = [(r, row) for r, row in zip(typed, [row for _, row in records], strict=True) if row]
    assert len(running) > 100 and typed["row"][0] == 0  # start-up: a record, no odometry
    from mecanum_hil.deploy.record.columns import HIL_COLUMNS

    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    for record, row in running:
        assert record["row"] == 1 and record["stamp"] == row[col["t_odometry"]]
        assert list(record["pose"]) == [row[col["x"]], row[col["y"]], row[col["theta"]]]
        assert record["twist"][0] == pytest.approx(row[col["v1_meas"]], abs=1e-12)
    last = running[-1][0]
    assert np.isfinite(last["effort"]).all() and (last["axis_state"] == 8).all()
    assert np.isfinite(last["fet_temperature"]).all() and np.isnan(last["bus_voltage"]).all()


def test_ros_requests_are_answered_by_the_operator_channels_rules() -> None:
    import multiprocessing

    from mecanum_hil.deploy.ros.bridge import RosChannel

    class Target:
        def __init__(self) -> None:
            self.calls: list[Any] = []

        def request_mode(self, sigma: int) -> None:
            self.calls.append(("mode", sigma))

        def pause(self) -> None:
            self.calls.append("pause")

        def resume(self) -> None:
            self.calls.append("resume")

        def status(self) -> dict[str, Any]:
            return {}

    target = Target()
    ours, theirs = multiprocessing.Pipe()
    channel = RosChannel(target, ours)
    for line in ("MODE ENERGY_SAVING", "STOP", "RESUME", "MODE FAST", "FLY"):
        theirs.send(line)
    channel.serve_until(0.0, budget=3)  # a real-time loop's idle wait: a few a period
    channel.serve_until(0.0)
    replies = [theirs.recv() for _ in range(5)]
    assert replies == [
        "OK mode ENERGY_SAVING requested", "OK stopping", "OK resuming",
        "ERR usage: MODE DEXTEROUS|ENERGY_SAVING", "ERR unknown command FLY",
    ]  # fmt: skip
    assert target.calls == [("mode", 0), "pause", "resume"]
    assert (channel.answered, channel.refusals) == (5, 2)
    channel.close()
