"""The controller and the firmware simulator back to back on python-can's virtual bus."""

import json
import os
import subprocess
import sys

import can
import numpy as np
import pytest
import yaml

from mecanum_hil.controller.node import NodeState
from mecanum_hil.deploy.bus.buses import open_bus
from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.operator import send_command
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.record.metrics import RUN_SUMMARY_KEYS
from mecanum_hil.deploy.record.outputs import RunDirectory, read_trace
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import StartupError
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.protocol import AxisError, AxisState, Codec, Command, WheelScaling, make_id
from tests.conftest import CONFIG, LOADED_MACHINE, ROOT, scenario_data
from tests.wire import assert_stopped_on_the_wire

DBC_NAME = "odrive_cansimple.dbc"
COL = {name: i for i, name in enumerate(HIL_COLUMNS)}


def short_scenario(**overrides):
    data = scenario_data(
        duration=12.0, settle_time=6.0, sigma={"initial": 0, "switches": [[4.0, 1], [8.0, 0]]}
    )
    data.update(overrides)
    return config.validate(data)


@pytest.fixture
def short_run():
    """A 12 s lockstep run of the short scenario, no noise, no operator channel; closed after."""
    run = InProcessRun(short_scenario(), None, noise=False, operator=False)
    yield run
    run.close()


def run_until(run, condition, limit=10_000):
    for _ in range(limit):
        if condition():
            return
        run.step()
    raise AssertionError("condition not reached")


@pytest.fixture(scope="module")
def circle_hil(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil")
    code = main(
        [
            "run",
            str(CONFIG / "circle.yaml"),
            "--out",
            str(out),
            "--no-noise",
            "--operator-port",
            "0",
        ]
    )
    assert code == 0
    return out


def test_lockstep_circle_tracks_with_the_true_pose(circle_hil):
    summary = json.loads((circle_hil / "summary.json").read_text())
    assert summary["stop_reason"] is None and summary["mode"] == "lockstep"
    # the dynamic plant, with the delay and lag compensation of what identify measured on it
    assert summary["rms_position_error"] < 0.002
    assert summary["max_position_error"] < 0.006
    assert summary["clipped_commands"] <= 60 and summary["bad_frames"] == {}
    assert 0.05 < summary["bus_load"] < 0.2
    for key in ("frames_tx", "frames_rx", "deadline_misses", "wall_time", "realtime_factor"):
        assert key in summary
    columns, rows = read_trace(circle_hil / "trace.csv")
    assert columns == HIL_COLUMNS
    # The last row is the stop at the scenario's end: every wheel commanded to zero.
    assert rows[-1, COL["t"]] == pytest.approx(60.0)
    assert [rows[-1, COL[f"wheel_{w.key}"]] for w in WHEELS] == [0.0] * 4
    assert summary["ended_by"] == "completed" and summary["all_idle"]
    assert_stopped_on_the_wire(circle_hil / "can.log")


def test_v2_decays_in_energy_saving_mode_over_the_bus(circle_hil):
    _, rows = read_trace(circle_hil / "trace.csv")
    sigma, v2, t = rows[:, COL["sigma"]], rows[:, COL["v2"]], rows[:, COL["t"]]
    start = int(np.flatnonzero((np.diff(sigma) < 0) & (t[1:] > 15))[0]) + 1
    segment = slice(start, start + 300)  # 3 s of energy-saving mode
    assert np.all(sigma[segment] == 0)
    expected = v2[start] * np.exp(-0.65 * (t[segment] - t[start]))
    assert abs(v2[start]) > 0.5
    assert np.max(np.abs(v2[segment] - expected)) < 0.01 * abs(v2[start])


def test_every_set_input_vel_in_the_log_is_the_traced_command(circle_hil):
    scenario = config.load(CONFIG / "circle.yaml")
    codec, scaling = Codec(), WheelScaling.of(scenario.robot)
    wheel_of = {scenario.robot.node_id(w): w for w in WHEELS}
    _, rows = read_trace(circle_hil / "trace.csv")
    expected = {}
    for row in rows:
        key = round(row[COL["t_node"]], 6)
        expected[key] = {w: scaling.to_motor(w, row[COL[f"wheel_{w.key}"]]) for w in WHEELS}
    checked = 0
    for message in can.LogReader(circle_hil / "can.log"):
        frame = codec.decode(message)
        if frame.command is not Command.SET_INPUT_VEL:
            continue
        commands = expected.get(round(message.timestamp, 6))
        if commands is None:
            continue  # start-up and arming frames (zero velocity)
        wheel = wheel_of[frame.node]
        assert frame.signals["Input_Vel"] == pytest.approx(commands[wheel], rel=1e-6, abs=1e-6)
        checked += 1
    assert checked == 4 * len(rows)


def test_cantools_decodes_the_bus_log(circle_hil):
    head = "".join((circle_hil / "can.log").open().readlines()[:200])
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "-m", "0x1F", str(ROOT / "config" / DBC_NAME)],
        input=head, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "Unknown frame" not in result.stdout
    assert "Set_Input_Vel(" in result.stdout and "Heartbeat(" in result.stdout


def test_operator_commands_over_tcp_change_the_mode():
    scenario = short_scenario(duration=30.0, sigma={"initial": 0, "switches": []})
    run = InProcessRun(scenario, None, noise=False, operator_port=0)
    try:
        url = run.operator_url
        assert url is not None and url.startswith("tcp://127.0.0.1:")
        run_until(run, lambda: run.controller.tau >= 3.0)
        assert run.controller.supervisor.active == 0
        assert send_command(url, "MODE DEXTEROUS").startswith("OK")
        run.step()
        status = json.loads(send_command(url, "STATUS")[3:])
        assert status["requested"] == "dexterous" and status["active"] == "dexterous"
        for bad in ("MODE FAST", "JUMP", "MODE", "STATUS now"):
            assert send_command(url, bad).startswith("ERR")
        run_until(run, lambda: run.controller.tau >= 8.0)
        assert run.controller.supervisor.active == 1
        assert send_command(url, "MODE ENERGY_SAVING").startswith("OK")
        run.step()
        status = json.loads(send_command(url, "STATUS")[3:])
        assert status["requested"] == "energy-saving" and status["pending"] is not None
        run_until(run, lambda: run.controller.supervisor.active == 0, limit=500)
        assert send_command(url, "STOP") == "OK stopping"
        run.step()
        run.step()
        assert run.controller.state is NodeState.PAUSED
        tau = run.controller.tau
        run_until(run, lambda: max(abs(w) for w in run.firmware.wheel_speeds()) < 0.05, limit=300)
        assert run.controller.tau == tau
        assert send_command(url, "RESUME") == "OK resuming"
        run.step()
        assert run.controller.state is NodeState.RUNNING and run.controller.stop_reason is None
    finally:
        run.close()


def test_startup_names_the_missing_node(short_run):
    run = short_run
    run.firmware.silence(3)
    with pytest.raises(StartupError, match=r"no heartbeat from node ID\(s\) 3 \(rl\)"):
        for _ in range(1000):
            run.step()


def test_silent_drive_stops_the_robot_within_the_staleness_bound(short_run):
    run = short_run
    scenario = run.scenario
    run_until(run, lambda: run.controller.tau >= 5.0)
    silenced_at = run.clock
    run.firmware.silence()
    run_until(run, lambda: run.controller.state is NodeState.STOPPING, limit=100)
    bound = scenario.controller.stale_periods * scenario.period
    assert run.controller.stop_time - silenced_at <= bound + scenario.period + 1e-9
    assert "stale encoder data" in run.controller.stop_reason


def test_safety_stop_zeroes_the_wheels_and_idles_the_drives(short_run):
    run = short_run
    run_until(run, lambda: run.controller.tau >= 5.0)
    run.controller.safe_stop("test stop", run.clock)
    run.step()
    assert all(axis.input_vel == 0.0 for axis in run.firmware.axes.values())
    run_until(run, lambda: run.controller.ended, limit=200)
    assert all(
        axis.state is AxisState.IDLE and axis.input_vel == 0.0
        for axis in run.firmware.axes.values()
    )
    assert run.controller.stop_reason == "test stop"


def test_silent_controller_lets_the_watchdogs_stop_every_wheel(short_run):
    run = short_run
    scenario = run.scenario
    run_until(run, lambda: run.controller.tau >= 5.0)
    assert max(abs(w) for w in run.firmware.wheel_speeds()) > 5.0
    last_command = run.clock
    timeout = scenario.drive.watchdog_timeout
    t = last_command
    while t < last_command + timeout + 0.2:
        t += 0.001
        run.firmware.step(t)
        if t > last_command + timeout + 1e-3:
            assert all(a.state is AxisState.IDLE for a in run.firmware.axes.values())
    assert all(a.errors & AxisError.WATCHDOG_TIMER_EXPIRED for a in run.firmware.axes.values())
    assert max(abs(w) for w in run.firmware.wheel_speeds()) < 0.01


def test_bad_frames_on_the_bus_are_counted_and_ignored(short_run):
    run = short_run
    intruder = open_bus("virtual", run.channel)
    try:
        run_until(run, lambda: run.controller.tau >= 2.0)
        intruder.send(can.Message(arbitration_id=0x029, data=bytes(3), is_extended_id=False))
        intruder.send(
            can.Message(
                arbitration_id=0x029, data=b"\x00\x00\xc0\x7f\x00\x00\x00\x00", is_extended_id=False
            )
        )
        intruder.send(can.Message(arbitration_id=0x028, data=bytes(8), is_extended_id=False))
        intruder.send(can.Message(arbitration_id=0x12345, data=bytes(8), is_extended_id=True))
        run.step()
        # The 29-bit frame never reaches the controller: its filters pass its drives' IDs only.
        counts = run.controller.counters.bad_frames
        assert counts == {"wrong_length": 1, "non_finite": 1, "unknown_id": 1}
        assert sum(run.firmware.bad_frames.values()) == 4
        run_until(run, lambda: run.controller.tau >= 3.0)
        assert run.controller.state is NodeState.RUNNING
    finally:
        intruder.shutdown()


def test_commands_beyond_max_wheel_speed_are_clipped_and_counted(tmp_path):
    data = scenario_data(duration=6.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
    data["robot"]["max_wheel_speed"] = 20.0
    scenario = config.validate(data)
    out = RunDirectory(tmp_path)
    out.begin()
    summary = InProcessRun(scenario, out, noise=False, operator=False).run()
    assert summary["clipped_commands"] > 0
    limit = WheelScaling.of(scenario.robot).to_motor(WHEELS[0], 20.0)
    codec = Codec()
    peak = max(
        abs(codec.decode(m).signals["Input_Vel"])
        for m in can.LogReader(tmp_path / "can.log")
        if codec.decode(m).command is Command.SET_INPUT_VEL
    )
    assert 0.9 * limit < peak <= limit * (1 + 1e-6)


def test_lockstep_is_deterministic_for_a_seed(tmp_path):
    data = scenario_data(
        duration=3.0, settle_time=1.0, noise={"q": 0.05, "k": 0.5, "seed": 3}, operator={"port": 0},
        sigma={"initial": 0, "switches": [[1.5, 1]]},
    )  # fmt: skip
    traces = []
    for run_index in range(2):
        path = tmp_path / f"s{run_index}.yaml"
        path.write_text(yaml.safe_dump(data))
        assert main(["run", str(path), "--out", str(tmp_path / f"o{run_index}")]) == 0
        traces.append((tmp_path / f"o{run_index}" / "trace.csv").read_bytes())
    assert traces[0] == traces[1]


def test_a_processes_run_whose_controller_fails_to_start_says_so_once(tmp_path):
    data = scenario_data(
        duration=2.0,
        settle_time=1.0,
        sigma={"initial": 0, "switches": []},
        operator={"port": 0, "serial_url": str(tmp_path / "no-such-tty")},
        **LOADED_MACHINE,
    )
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "mecanum_hil",
        "run",
        str(path),
        "--out",
        str(out),
        "--processes",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 2
    # The controller's own line, not the launcher's second one about its exit status.
    [line] = done.stderr.splitlines()
    assert line.startswith(f"mecanum-hil: error: operator.serial_url: cannot open '{tmp_path}")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "error: the controller process exited with code 2"


def test_processes_run_over_loopback(tmp_path):
    data = scenario_data(
        duration=6.0,
        settle_time=2.0,
        sigma={"initial": 0, "switches": [[2.0, 1], [4.0, 0]]},
        operator={"port": 0},
        **LOADED_MACHINE,
    )
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--processes"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    pids = summary["pids"]
    assert pids["controller"] != pids["firmware"] and os.getpid() not in pids.values()
    assert summary["mode"] == "processes" and summary["stop_reason"] is None
    columns, rows = read_trace(tmp_path / "out" / "trace.csv")
    requested = rows[:, columns.index("sigma_requested")]
    t = rows[:, columns.index("t")]
    assert np.all(requested[(t > 2.05) & (t < 3.95)] == 1)
    assert np.all(requested[t > 4.05] == 0) and np.all(requested[t < 1.95] == 0)
    assert len(rows) > 500 and np.all(np.isfinite(rows[:, columns.index("x_true")]))
    # The controller process ends the run itself: zero, IDLE, confirmed by the drives' process.
    assert summary["ended_by"] == "completed" and summary["all_idle"]
    assert rows[-1, columns.index("t")] == pytest.approx(6.0)
    assert_stopped_on_the_wire(tmp_path / "out" / "can.log")


def test_a_controller_alone_writes_the_runs_summary_and_stops_on_the_wire(tmp_path):
    # As on a robot: the drives are elsewhere (here firmware-sim serving its own bus) and the
    # controller is the whole run; summary.json has the one schema, from its odometry.
    data = scenario_data(
        duration=2.0, settle_time=1.0, sigma={"initial": 0, "switches": []}, **LOADED_MACHINE
    )
    data["operator"] = {"enabled": False}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    drives = subprocess.Popen(
        [sys.executable, "-m", "mecanum_hil", "firmware-sim", str(path), "--serve"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert drives.stdout is not None
        line = drives.stdout.readline()
        assert line.startswith("bus server on "), line
        url = line.split()[-1]
        out = tmp_path / "out"
        code = main(["controller", str(path), "--interface", "remote", "--channel", url,
                     "--out", str(out)])  # fmt: skip
    finally:
        drives.terminate()
        drives.wait(timeout=10)
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary)[: len(RUN_SUMMARY_KEYS)] == list(RUN_SUMMARY_KEYS)
    assert summary["mode"] == "controller" and summary["stop_reason"] is None
    assert summary["all_idle"] and summary["frames_rx"] > 0
    # its odometry's error is the same run's as lockstep reports it (true pose), near enough
    lockstep = InProcessRun(config.validate(data), None, noise=False, operator=False).run()
    assert summary["rms_position_error"] == pytest.approx(lockstep["rms_position_error"], abs=0.02)
    assert (out / "figure.png").stat().st_size > 0
    assert_stopped_on_the_wire(out / "can.log")


class ForeignDevice:
    """Another device on the run's virtual bus: a heartbeat of node 10 (no drive of the robot's)
    every 1/``rate`` s of the run's clock, each sent before the drives step past its time."""

    def __init__(self, run: InProcessRun, rate: float = 200.0) -> None:
        self.bus = open_bus("virtual", run.channel)
        self.message = can.Message(
            arbitration_id=make_id(10, 1), data=bytes(8), is_extended_id=False
        )
        self.interval = 1.0 / rate
        self.due = 0.5 * self.interval  # between the controller's periods, never on one
        self.sent = 0
        step_firmware = run._step_firmware

        def step(t: float) -> None:
            while self.due <= t:
                self.bus.send(self.message)
                self.sent += 1
                self.due += self.interval
            step_firmware(t)

        run._step_firmware = step


def test_a_foreign_device_on_the_bus_changes_nothing_the_controller_reads(tmp_path):
    # The controller's filters reject the device's frames; python-can's virtual bus returned
    # None at each of them, which ended the drain: the run stopped 0.3 s into the line, the
    # wheel watch naming node 0.
    data = config.load(CONFIG / "line.yaml").model_dump(mode="json")
    data.update(duration=6.0, settle_time=2.0)
    data["sigma"]["switches"] = []
    scenario = config.validate(data)
    outputs = {}
    for foreign in (False, True):
        out = RunDirectory(tmp_path / f"foreign-{foreign}")
        out.begin()
        run = InProcessRun(scenario, out, noise=False, operator=False)
        device = ForeignDevice(run) if foreign else None
        try:
            summary = run.run()
        finally:
            if device is not None:
                device.bus.shutdown()
        assert summary["stop_reason"] is None, summary["stop_reason"]
        outputs[foreign] = [(out.path / name).read_bytes() for name in ("trace.csv", "can.log")]
    assert device is not None and device.sent >= 200 * 6
    assert outputs[True] == outputs[False]  # byte for byte
