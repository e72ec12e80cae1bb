"""python-can's own slcan driver against the simulated adapter over TCP on loopback."""

import json
import socket
import threading
import time
from contextlib import contextmanager

import can
import pytest
import yaml

from mecanum_hil.deploy.bus.buses import open_bus
from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.pacing import paced_loop
from mecanum_hil.deploy.record.outputs import RunDirectory, read_trace
from mecanum_hil.deploy.runs.nodes import (
    CONTROLLER_SUMMARY,
    CONTROLLER_TRACE,
    ControllerOptions,
    RealtimeController,
)
from mecanum_hil.deploy.slcan.bridge import SlcanAdapterServer
from mecanum_hil.firmware_sim.node import FirmwareNode
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import StartupError
from mecanum_hil.mecanum.protocol import AxisState, Codec, Command, ControlMode, InputMode
from tests.conftest import scenario_data
from tests.wire import assert_stopped_on_the_wire

CODEC = Codec()


def short(duration, **overrides):
    data = scenario_data(
        duration=duration, settle_time=duration / 2, sigma={"initial": 1}, **overrides
    )
    data["operator"] = {"enabled": False}
    # Real time on a shared 2-core machine: a process can stall for tens of milliseconds, so
    # the safety bounds are wide enough that only the faults a test injects stop the robot.
    data["controller"].update(
        {
            "rate_hz": 100,
            "stale_periods": 50,
            "watch_periods": 200,
            "heartbeat_timeout": 1.5,
            "startup_timeout": 5.0,
        }
    )
    data["drive"].update({"watchdog_timeout": 1.0})
    return data


@pytest.fixture
def adapter():
    server = SlcanAdapterServer("127.0.0.1", 0, 1_000_000)
    yield server
    server.close()


@contextmanager
def drives_behind(adapter, scenario):
    """The four simulated drives on the adapter's bus in real time, as RealtimeDrives runs them."""
    bus = open_bus("virtual", adapter.channel)
    node = FirmwareNode(scenario, bus, noise=False)
    stop = threading.Event()

    def step(t):
        node.step(t)
        return not stop.is_set()

    tick = max(scenario.physics_step, 0.001)
    thread = threading.Thread(target=paced_loop, args=(tick, time.monotonic(), step), daemon=True)
    thread.start()
    try:
        yield node
    finally:
        stop.set()
        thread.join(timeout=2.0)
        bus.shutdown()


@pytest.fixture
def drives(adapter):
    """The drives of a robot on blocks: one wheel commanded alone turns alone."""
    with drives_behind(adapter, config.validate(short(10.0, plant={"on_blocks": True}))):
        yield adapter


def exchange(sock, line):
    sock.sendall(line)
    reply = b""
    while not reply.endswith((b"\r", b"\x07")):
        reply += sock.recv(1)
    return reply


def released(adapter, connections=None):
    """Wait until the server has seen its host leave (a serial port has one owner); with
    ``connections``, until it has also taken that many connections in all (a host that
    connected and left at once may not have been accepted yet)."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and (
        adapter.server.connected
        or (connections is not None and adapter.server.connections < connections)
    ):
        time.sleep(0.01)
    assert not adapter.server.connected


def test_the_adapter_answers_malformed_lines_with_errors_and_keeps_serving(adapter):
    with socket.create_connection(("127.0.0.1", adapter.server.port), timeout=2.0) as sock:
        assert exchange(sock, b"t0010\r") == b"\x07"  # refused while closed
        assert exchange(sock, b"O\r") == b"\r"
        assert exchange(sock, b"\xff\x00\x13garbage\r") == b"\x07"
        assert exchange(sock, b"t00D80000\r") == b"\x07"  # truncated: DLC 8, two bytes
        assert exchange(sock, b"t" + b"A" * 200 + b"\r") == b"\x07"  # over-long, answered once
        assert exchange(sock, b"F\r") == b"F00\r"
        assert exchange(sock, b"t0010\r") == b"z\r"
        # A second host is refused while the first owns the line.
        with socket.create_connection(("127.0.0.1", adapter.server.port), timeout=2.0) as other:
            assert other.recv(16) == b""
    released(adapter)
    figures = adapter.figures()
    assert figures["refused"] == {"closed": 1, "garbage": 1, "wrong_length": 1, "overlong": 1}
    assert figures["refused_connections"] == 1
    # The host went away mid-line; the next one finds the adapter closed and working.
    taken = adapter.server.connections
    with socket.create_connection(("127.0.0.1", adapter.server.port), timeout=2.0) as sock:
        sock.sendall(b"t00D8000")
    released(adapter, connections=taken + 1)
    with socket.create_connection(("127.0.0.1", adapter.server.port), timeout=2.0) as sock:
        assert exchange(sock, b"V\r") == b"V1013\r"
        assert exchange(sock, b"t0010\r") == b"\x07"
        assert exchange(sock, b"O\r") == b"\r"


def test_python_can_reads_version_and_serial_number(adapter):
    bus = can.Bus(interface="slcan", channel=adapter.url, bitrate=500_000, sleep_after_open=0)
    try:
        assert bus.get_version(2.0) == (10, 13)
        assert bus.get_serial_number(2.0) == "MH01"
    finally:
        bus.shutdown()
    assert adapter.bridge.adapter.bitrate == 500_000  # python-can's S6


def wait_for(bus, condition, limit=3.0):
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        message = bus.recv(timeout=0.1)
        if message is not None:
            frame = CODEC.decode(message)
            if condition(frame):
                return frame
    raise AssertionError("no such frame")


def test_heartbeats_a_set_input_vel_round_trip_and_rtr_through_python_can(drives):
    bus = open_bus("slcan", drives.url, bitrate=1_000_000)
    try:
        seen = set()
        wait_for(
            bus,
            lambda f: (
                f.command is Command.HEARTBEAT and seen.add(f.node) is None and len(seen) == 4
            ),
        )
        node = 2
        for command, signals in (
            (Command.SET_CONTROLLER_MODE, {"Control_Mode": int(ControlMode.VELOCITY_CONTROL),
                                           "Input_Mode": int(InputMode.PASSTHROUGH)}),
            (Command.SET_AXIS_STATE, {"Axis_Requested_State": int(AxisState.CLOSED_LOOP_CONTROL)}),
        ):  # fmt: skip
            bus.send(CODEC.encode(command, node, signals))
        speed = 3.0  # [rev/s]
        frame = None
        for _ in range(100):  # within the drive's watchdog, until the axis follows
            signals = {"Input_Vel": speed, "Input_Torque_FF": 0.0}
            bus.send(CODEC.encode(Command.SET_INPUT_VEL, node, signals))
            frame = wait_for(
                bus, lambda f: f.command is Command.GET_ENCODER_ESTIMATES and f.node == node
            )
            if abs(frame.signals["Vel_Estimate"] - speed) < 0.01:
                break
        assert frame is not None and frame.signals["Vel_Estimate"] == pytest.approx(speed, abs=0.01)
        listener = open_bus("virtual", drives.channel)  # the drives' side of the adapter
        try:
            bus.send(can.Message(arbitration_id=(1 << 5) | Command.GET_ENCODER_ESTIMATES,
                                 is_extended_id=False, is_remote_frame=True, dlc=8))  # fmt: skip
            while (message := listener.recv(timeout=2.0)) is not None:
                if message.is_remote_frame:
                    break
            assert message is not None and message.arbitration_id == 0x029 and message.dlc == 8
            reply = wait_for(
                bus, lambda f: f.command is Command.GET_ENCODER_ESTIMATES and f.node == 1
            )
            assert reply.signals["Vel_Estimate"] == 0.0  # drive 1 was never armed
        finally:
            listener.shutdown()
    finally:
        bus.shutdown()
    assert drives.figures()["lost"] == {"to_host": 0, "to_drives": 0}


RUNNING_SPEED = 0.1
"""[rev/s] A drive turning this fast has been commanded by a running controller (start-up sends
zero), so a fault injected from then on meets the run, not its start."""


def controller_run(adapter, tmp_path, fault, **overrides):
    """A short real-time controller run through python-can's slcan; ``fault`` once it runs."""
    data = short(4.0, **overrides)
    data["initial_state"].update(v1=0.0, v2=0.0)  # at rest: a turning drive is a running run
    scenario = config.validate(data)
    done = threading.Event()

    def inject():
        while not done.wait(0.01):
            if any(abs(axis.velocity) > RUNNING_SPEED for axis in drives.axes.values()):
                fault()
                return

    out = RunDirectory(tmp_path)
    out.begin()
    with drives_behind(adapter, scenario) as drives:
        injector = threading.Thread(target=inject, daemon=True)
        injector.start()
        try:
            options = ControllerOptions("slcan", adapter.url)
            summary = RealtimeController(scenario, out, options).run().as_dict()
        finally:
            done.set()
            injector.join()
    _, rows = read_trace(tmp_path / CONTROLLER_TRACE)
    assert json.loads((tmp_path / CONTROLLER_SUMMARY).read_text()) == summary
    log = list(can.LogReader(tmp_path / "can.log"))
    return summary, rows, log


def test_a_dropped_connection_stops_the_robot_on_failed_sends(adapter, tmp_path):
    summary, rows, log = controller_run(adapter, tmp_path, adapter.server.drop_client)
    assert summary["stop_reason"].startswith("bus send failed 3 times")
    assert len(rows) > 0 and rows[-1][0] < 3.0  # stopped before the end, rows kept
    assert any(m.arbitration_id & 0x1F == Command.GET_ENCODER_ESTIMATES for m in log)


def test_a_hung_adapter_stops_the_robot_on_stale_encoder_data(adapter, tmp_path):
    summary, rows, log = controller_run(adapter, tmp_path, adapter.bridge.hang)
    assert summary["stop_reason"].startswith("stale encoder data from node")
    assert len(rows) > 0 and rows[-1][0] < 3.0
    # The stop, sent again while no drive answers: each drive's last command is zero, then IDLE.
    host = [m for m in log if not m.is_rx]
    for node in range(4):
        frames = [CODEC.decode(m) for m in host if m.arbitration_id >> 5 == node]
        speeds = [i for i, f in enumerate(frames) if f.command is Command.SET_INPUT_VEL]
        assert frames[speeds[-1]].signals["Input_Vel"] == 0.0
        after = frames[speeds[-1] :]
        assert any(
            f.command is Command.SET_AXIS_STATE
            and f.signals["Axis_Requested_State"] == AxisState.IDLE
            for f in after
        )
    assert summary["all_idle"] is False  # the hung adapter passes no heartbeat back


def test_a_bus_too_slow_for_the_loop_shows_as_stale_data_and_refused_frames(adapter, tmp_path):
    # 50 kbit/s carries 370 eight-byte frames a second; the loop and the drives offer 840.
    try:
        summary, rows, _ = controller_run(adapter, tmp_path, lambda: None, bus={"bitrate": 50_000})
    except StartupError as exc:  # the drives' own traffic lost the answers start-up waits for
        assert "a bus too busy for its traffic" in str(exc)  # no version, or no SDO answer
    else:
        # Late encoder data, or commands refused so long that a drive's watchdog disarmed it.
        reason = summary["stop_reason"]
        assert reason.startswith("stale encoder data") or "WATCHDOG_TIMER_EXPIRED" in reason
        assert len(rows) > 0
    assert adapter.bridge.adapter.bitrate == 50_000  # python-can's S2
    assert adapter.figures()["refused"]["tx_fifo_full"] > 0


@pytest.fixture(scope="module")
def slcan_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("slcan-run")
    path = root / "short.yaml"
    path.write_text(yaml.safe_dump(short(2.0)))
    code = main(["run", str(path), "--out", str(root / "run"), "--slcan", "--no-noise"])
    return code, root / "run", config.validate(short(2.0))


def test_run_slcan_tracks_to_its_normal_end_through_the_adapter(slcan_run):
    code, out, scenario = slcan_run
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["mode"] == "slcan" and summary["stop_reason"] is None
    assert summary["pids"]["controller"] != summary["pids"]["firmware"]
    adapter = summary["adapter"]
    assert summary["bad_frames"] == {}
    # python-can opens with C (closed: BEL), S8, an empty line, O, O (open: BEL).
    refused = adapter["refused"]
    assert refused["closed"] == 1 and refused["open"] == 1
    assert set(refused) <= {"closed", "open", "tx_fifo_full"}
    # Every frame the controller sent reached the drives, or was refused on a full FIFO (a
    # stalled process catching up sends a burst faster than the bus carries).
    sent = adapter["frames_to_drives"] + adapter["lost"]["to_drives"]
    controller = json.loads((out / "controller.json").read_text())
    assert sent == controller["frames_tx"]
    # The same scenario in lockstep on the virtual bus: the same path, to a few centimetres.
    lockstep = tmp_lockstep(scenario)
    assert summary["duration"] == pytest.approx(scenario.duration, abs=0.02)
    assert abs(summary["rms_position_error"] - lockstep["rms_position_error"]) < 0.1
    frames = list(can.LogReader(out / "can.log"))
    assert all(CODEC.decode(m) for m in frames)


def tmp_lockstep(scenario):
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    return InProcessRun(scenario, None, noise=False, operator=False).run()


def test_run_slcan_ends_with_zero_velocity_then_idle_on_the_wire(slcan_run):
    _, out, _ = slcan_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended_by"] == "completed" and summary["all_idle"]
    assert_stopped_on_the_wire(out / "can.log")


@pytest.mark.parametrize(
    ("argument", "message"),
    [
        ("10.1.2.3:5000", "serves loopback only"),
        ("127.0.0.1:http", "PORT must be a number"),
        ("70000", "not in 0..65535"),
    ],
)
def test_a_bad_server_address_is_one_line_and_exit_code_2(tmp_path, capsys, argument, message):
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(short(3.0)))
    assert main(["firmware-sim", str(path), "--slcan-server", argument]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1


def test_a_scenario_names_a_bitrate_no_slcan_code_has():
    data = short(3.0, bus={"interface": "slcan", "channel": "/dev/ttyACM0", "bitrate": 800_000})
    with pytest.raises(config.ConfigError, match=r"bus\.bitrate = 800000: an slcan adapter takes"):
        config.validate(data)
    slcan = config.validate(short(3.0, bus={"interface": "slcan", "channel": "/dev/ttyACM0"}))
    assert slcan.bus.bitrate == 1_000_000


def test_a_port_in_use_is_named(adapter):
    port = adapter.server.port
    with pytest.raises(config.ConfigError, match=f"cannot listen on 127.0.0.1:{port}"):
        SlcanAdapterServer("127.0.0.1", port, 1_000_000)
