"""The operator channel under abuse; SIGTERM and exceptions leave complete outputs."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest
import yaml
from can.interfaces.virtual import channels as virtual_channels

from mecanum_hil.controller.node import NodeState
from mecanum_hil.deploy.operator import (
    OperatorServer,
    SerialChannel,
    Session,
    handle_line,
    send_command,
)
from mecanum_hil.deploy.pacing import (
    SHORT_SLICE,
    default_slice,
    granted_slice,
    paced_loop,
    request_short_slice,
)
from mecanum_hil.deploy.record.outputs import RunDirectory, read_trace
from mecanum_hil.deploy.record.telemetry import rerun_executable
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.protocol import AxisState, Codec, Command
from tests.conftest import LOADED_MACHINE, ROOT, scenario_data
from tests.wire import assert_stopped_on_the_wire


class Target:
    def __init__(self):
        self.modes = []
        self.paused = False

    def request_mode(self, sigma):
        self.modes.append(sigma)

    def pause(self):
        self.paused = True

    def resume(self):
        self.paused = False

    def status(self):
        return {"modes": self.modes}


@pytest.mark.parametrize(
    ("raw", "reply"),
    [
        (b"MODE DEXTEROUS", "OK mode DEXTEROUS requested"),
        (b"mode energy_saving", "OK mode ENERGY_SAVING requested"),
        (b"MODE SIDEWAYS", "ERR usage: MODE DEXTEROUS|ENERGY_SAVING"),
        (b"\xff\xfe\x00garbage", "ERR not an ASCII line"),
        (b"STATUS\x07", "ERR control characters in line"),
        (b"x" * 300, "ERR line longer than 256 bytes"),
        (b"   ", "ERR empty line"),
        (b"REBOOT", "ERR unknown command REBOOT"),
    ],
)
def test_line_protocol(raw, reply):
    target = Target()
    assert handle_line(target, Session(None), raw) == reply
    assert target.modes == (
        [1]
        if reply.endswith("DEXTEROUS requested")
        else [0]
        if "ENERGY" in reply and reply.startswith("OK")
        else []
    )


def test_token_is_required_before_any_command():
    target, session = Target(), Session("s3cret-token")
    assert handle_line(target, session, b"MODE DEXTEROUS") == "ERR AUTH <token> required first"
    assert handle_line(target, session, b"AUTH wrong-token") == "ERR bad token"
    assert target.modes == []
    assert handle_line(target, session, b"AUTH s3cret-token") == "OK authenticated"
    assert handle_line(target, session, b"MODE DEXTEROUS").startswith("OK")


def lines(sock, count=1):
    stream = sock.makefile("rb")
    return [stream.readline().decode().strip() for _ in range(count)]


def test_tcp_server_drops_over_long_lines_and_limits_connections():
    settings = config.Operator(port=0, max_connections=2, token="s3cret-token")
    server = OperatorServer(Target(), settings).start()
    try:
        host, port = server.server_address[:2]
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(b"A" * 400 + b"\n")
            assert lines(sock) == ["ERR line longer than 256 bytes"]
            assert sock.recv(10) == b""  # dropped
        keep = [socket.create_connection((host, port), timeout=5) for _ in range(2)]
        try:
            for sock in keep:
                sock.sendall(b"AUTH s3cret-token\n")
                assert lines(sock) == ["OK authenticated"]
            with socket.create_connection((host, port), timeout=5) as third:
                # At the limit one command after AUTH, and not a STOP: refused and closed.
                third.sendall(b"AUTH s3cret-token\nSTATUS\n")
                assert lines(third, 2) == ["OK authenticated", "ERR too many connections"]
                assert third.recv(10) == b""
        finally:
            for sock in keep:
                sock.close()
        assert send_command(server.url, "STATUS", token="s3cret-token").startswith("OK ")
        with socket.create_connection((host, port), timeout=5) as flood:
            flood.sendall(b"AUTH s3cret-token\n" + b"STATUS\n" * 400)
            replies = flood.makefile("rb").read().decode().splitlines()
        assert replies[-1] == "ERR rate limit exceeded" and len(replies) < 400
    finally:
        server.close()


def test_a_client_that_closed_is_not_counted_against_one_that_connects_at_once():
    # The race the loop can lose on a loaded machine: the new connection is served before the
    # old one's close has been read. Serving only the listener's event forces that order.
    server = OperatorServer(Target(), config.Operator(port=0, max_connections=1))
    listening = [(server.selector.get_key(server.listener), 0)]
    try:
        first = socket.create_connection(server.server_address[:2], timeout=5)
        server._serve_events(listening, 1)
        assert len(server.clients) == 1
        first.close()
        with socket.create_connection(server.server_address[:2], timeout=5) as second:
            server._serve_events(listening, 1)
            assert len(server.clients) == 1 and server.refused == 0
            second.sendall(b"STATUS\n")
            server.serve_until(time.monotonic() + 0.5)
            assert lines(second)[0].startswith("OK ")
        # A client still connected is counted: the next one's line, not a STOP, is refused.
        address = server.server_address[:2]
        with (
            socket.create_connection(address, timeout=5),
            socket.create_connection(address, timeout=5) as fourth,
        ):
            server.serve_until(time.monotonic() + 0.2)  # accepts in the order they came
            fourth.sendall(b"STATUS\n")
            server.serve_until(time.monotonic() + 0.5)
            assert lines(fourth) == ["ERR too many connections"]
            assert len(server.clients) == 1 and server.refused == 1
    finally:
        server.close()


def test_serial_transport_over_a_pty():
    import tty

    main_fd, sub_fd = os.openpty()
    tty.setraw(sub_fd)
    target = Target()
    channel = SerialChannel(target, os.ttyname(sub_fd), None).start()
    try:
        os.write(main_fd, b"MODE ENERGY_SAVING\n")
        reply = b""
        deadline = time.monotonic() + 5
        while not reply.endswith(b"\n") and time.monotonic() < deadline:
            reply += os.read(main_fd, 100)
        assert reply.strip() == b"OK mode ENERGY_SAVING requested"
        assert target.modes == [0]
    finally:
        channel.close()
        os.close(main_fd)
        os.close(sub_fd)


def start_run(tmp_path, duration, extra=(), operator=None, **sections):
    """A --realtime run in a subprocess, with safety bounds a loaded machine cannot trip;
    ``operator``: keys of its operator section besides the free port it serves on."""
    data = scenario_data(
        duration=duration,
        settle_time=1.0,
        sigma={"initial": 0, "switches": [[3.0, 1]]},
        operator={"port": 0, **(operator or {})},
        **{**LOADED_MACHINE, **sections},
    )
    path = tmp_path / "rt.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "mecanum_hil", "run", str(path), "--out", str(out), "--realtime",
         *extra],
        cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    url = None
    deadline = time.monotonic() + 30
    while url is None and time.monotonic() < deadline:
        line = process.stderr.readline()
        if line.startswith("operator channel on "):
            url = line.split()[-1]
    assert url is not None, "the run did not announce its operator channel"
    threading.Thread(target=process.stderr.read, daemon=True).start()
    return process, out, url


def flood_client(host, port, replies):
    """100 STATUS lines at once, then every reply until the server closes or goes quiet."""
    received = []
    try:
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(b"STATUS\n" * 100)
            sock.settimeout(2.0)
            stream = sock.makefile("rb")
            while len(received) < 100:
                line = stream.readline()
                if not line:
                    break
                received.append(line.decode("ascii").strip())
            time.sleep(1.0)  # hold the connection: up to 100 clients at once
    except OSError:
        pass  # cut off or timed out: what arrived is judged below
    replies.append(received)


def test_flood_of_lines_and_connections_is_throttled_and_answered_right(tmp_path):
    process, out, url = start_run(tmp_path, duration=6.0)
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    replies = []
    time.sleep(1.0)
    workers = [
        threading.Thread(target=flood_client, args=(host, int(port), replies)) for _ in range(100)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=60)
    code = process.wait(timeout=60)
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0, summary["stop_reason"]
    assert summary["stop_reason"] is None and summary["ended_by"] == "completed"
    assert summary["duration"] == pytest.approx(6.0) and summary["all_idle"]
    # At most operator.max_connections (8) are served at once: the rest are refused and counted.
    assert summary["operator_refused"] > 0
    refused = [r for r in replies if r == ["ERR too many connections"]]
    served = [r for r in replies if r and r[0] != "ERR too many connections"]
    assert refused and served and len(refused) + len(served) <= 100
    for answers in served:
        for answer in answers:
            assert answer.startswith("OK {") or answer == "ERR rate limit exceeded", answer
            if answer.startswith("OK"):
                status = json.loads(answer[3:])
                assert status["state"] in ("running", "stopping", "stopped")
                assert len(status["pose"]) == 3


def test_sigterm_mid_run_leaves_complete_outputs(tmp_path):
    process, out, _ = start_run(tmp_path, duration=30.0)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        trace = out / "controller.csv"  # the run's own trace, recorded while it runs
        if trace.exists() and trace.stat().st_size > 20_000:
            break
        time.sleep(0.2)
    else:
        raise AssertionError("the run recorded no trace within 30 s")
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=30) == 143
    check_complete_outputs(out, "interrupted by SIGTERM")
    assert json.loads((out / "summary.json").read_text())["all_idle"]
    assert_stopped_on_the_wire(out / "can.log")


def check_complete_outputs(out, stop_reason):
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == stop_reason or summary["stop_reason"].startswith(stop_reason)
    text = (out / "trace.csv").read_text()
    assert text.endswith("\n")
    columns, rows = read_trace(out / "trace.csv")
    assert len(rows) > 50 and rows.shape[1] == len(columns) and np.all(np.isfinite(rows))
    codec = Codec()
    frames = [codec.decode(m) for m in can.LogReader(out / "can.log")]
    assert len(frames) > 400
    subprocess.run(
        [rerun_executable(), "rrd", "verify", str(out / "run.rrd")], check=True, capture_output=True
    )


def test_an_exception_in_a_node_stops_the_wheels_and_keeps_the_outputs(tmp_path):
    scenario = config.validate(
        scenario_data(duration=10.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
    )
    out = RunDirectory(tmp_path / "out")
    out.begin()
    run = InProcessRun(scenario, out, noise=False, operator=False)
    law = run.controller.law
    calls = {"n": 0}
    original = law.control

    def failing(*args):
        calls["n"] += 1
        if calls["n"] > 300:
            raise RuntimeError("a bug in the law")
        return original(*args)

    law.control = failing
    with pytest.raises(RuntimeError, match="a bug in the law"):
        run.run()
    check_complete_outputs(out.path, "error: a bug in the law")
    # The last frames the host sent: zero velocity, then IDLE, to every drive; each confirmed.
    codec = Codec()
    last = {}
    for message in can.LogReader(out.path / "can.log"):
        frame = codec.decode(message)
        if not message.is_rx:
            last.setdefault(frame.node, []).append(frame)
    for frames in last.values():
        velocity, state = frames[-2], frames[-1]
        assert velocity.command is Command.SET_INPUT_VEL and velocity.signals["Input_Vel"] == 0.0
        assert state.command is Command.SET_AXIS_STATE
        assert state.signals["Axis_Requested_State"] == AxisState.IDLE
    assert len(last) == 4
    assert_stopped_on_the_wire(out.path / "can.log")
    assert json.loads((out.path / "summary.json").read_text())["all_idle"]


def test_paced_loop_deadlines_are_absolute_and_shifted_by_the_phase():
    times: list[float] = []

    def step(t: float) -> bool:
        times.append(t)
        return len(times) < 6

    start = time.monotonic()
    assert paced_loop(0.002, start, step, phase=0.001) == 6
    # A step never runs before its deadline (it may run later on a loaded machine).
    assert all(t >= 0.001 + k * 0.002 - 1e-9 for k, t in enumerate(times))


def test_a_short_scheduler_slice_is_granted_in_a_thread_and_given_back():
    # sched_setattr acts on the calling thread: a thread of its own keeps the suite's untouched.
    seen: list[float | None] = []

    def ask() -> None:
        seen.append(request_short_slice())
        seen.append(granted_slice())
        default_slice()
        seen.append(granted_slice())

    thread = threading.Thread(target=ask)
    thread.start()
    thread.join()
    release = tuple(int(part) for part in os.uname().release.split("-")[0].split(".")[:2])
    if release < (6, 12):
        pytest.skip("custom slices of the fair scheduler came with Linux 6.12")
    assert seen[0] == seen[1] == SHORT_SLICE
    assert seen[2] is not None and seen[2] > SHORT_SLICE  # the scheduler's own default


def test_a_busy_operator_port_releases_what_the_run_had_acquired(tmp_path):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    busy = holder.getsockname()[1]
    try:
        data = scenario_data(duration=2.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
        out = RunDirectory(tmp_path / "out")
        out.begin()
        before = set(threading.enumerate())
        with pytest.raises(config.ConfigError, match=rf"operator.port: cannot listen on .*{busy}"):
            InProcessRun(config.validate(data), out, operator_port=busy, channel="busy-port-run")
        # No thread of the run is left (one an earlier test left may have ended meanwhile).
        assert set(threading.enumerate()) <= before
        # Both ends of the run's virtual bus were shut down: python-can dropped the channel.
        assert "busy-port-run" not in virtual_channels
        assert (out.path / "can.log").read_text() == ""
    finally:
        holder.close()


def test_an_operator_client_killed_mid_line_leaves_the_run_and_its_channel_working(tmp_path):
    process, out, url = start_run(tmp_path, duration=6.0)
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    client_code = (
        "import socket, sys, time\n"
        f"s = socket.create_connection(({host!r}, {port}))\n"
        "s.sendall(b'MODE ENERGY_SAVING')\n"  # no end of line: it dies before it sends one
        "print('sent', flush=True)\n"
        "time.sleep(120)\n"
    )
    client = subprocess.Popen(
        [sys.executable, "-c", client_code], stdout=subprocess.PIPE, text=True
    )
    try:
        assert client.stdout.readline() == "sent\n"
    finally:
        client.kill()
        assert client.wait(timeout=30) == -signal.SIGKILL
    assert send_command(url, "STATUS").startswith("OK ")  # the channel serves the next client
    assert process.wait(timeout=120) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] is None and summary["all_idle"]
    columns, rows = read_trace(out / "trace.csv")
    t, requested = rows[:, columns.index("t")], rows[:, columns.index("sigma_requested")]
    # The schedule's switch to dexterous at 3 s held: the dead client's half line did nothing.
    assert np.all(requested[t > 3.05] == 1) and np.any(t > 5.0)
    assert_stopped_on_the_wire(out / "can.log")


def silent_connections(address, count):
    """``count`` TCP connections that never send a byte."""
    return [socket.create_connection(address, timeout=30) for _ in range(count)]


def still_open(sock):
    """Whether the server has neither closed ``sock`` nor written to it."""
    sock.setblocking(False)
    try:
        sock.recv(1, socket.MSG_PEEK)
    except BlockingIOError:
        return True
    finally:
        sock.setblocking(True)
    return False


def paused_status(url):
    """STATUS once the controller reports the operator's STOP (it takes effect at a period)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        status = json.loads(send_command(url, "STATUS", timeout=30).removeprefix("OK "))
        if status["state"] == "paused":
            return status
        time.sleep(0.05)
    raise AssertionError("the controller never reported paused")


def test_stop_gets_through_eight_silent_connections_under_realtime(tmp_path):
    # The channel's limit (operator.max_connections, 8) filled by clients that never send a
    # byte: `mecanum-hil operator stop` got `ERR too many connections` (exit 1) for as long as
    # they stayed, the robot driving on.
    process, out, url = start_run(tmp_path, duration=6.0, operator={"idle_timeout": 600.0})
    host, port = url.removeprefix("tcp://").rsplit(":", 1)
    try:
        silent = silent_connections((host, int(port)), 8)
        try:
            assert send_command(url, "STATUS", timeout=30) == "ERR too many connections"
            stop = subprocess.run(
                [sys.executable, "-m", "mecanum_hil", "operator", "--connect", url, "stop"],
                capture_output=True, text=True, timeout=120, cwd=ROOT,
            )  # fmt: skip
            assert (stop.returncode, stop.stdout) == (0, "OK stopping\n"), stop.stderr
            assert all(still_open(sock) for sock in silent)  # the limit stayed filled
        finally:
            for sock in silent:
                sock.close()
        status = paused_status(url)
        assert paused_status(url)["t"] == status["t"]  # the reference time frozen
        assert send_command(url, "RESUME") == "OK resuming"
        assert process.wait(timeout=120) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=30)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] is None and summary["ended_by"] == "completed"
    columns, rows = read_trace(out / "trace.csv")
    assert rows[-1, columns.index("t")] == pytest.approx(6.0)
    assert_stopped_on_the_wire(out / "can.log")


def authenticated_silent(address, token, count):
    """``count`` connections that authenticate, then never send another byte."""
    connections = silent_connections(address, count)
    for sock in connections:
        sock.sendall(f"AUTH {token}\n".encode())
        assert lines(sock) == ["OK authenticated"]
    return connections


@pytest.mark.parametrize("token", [None, "s3cret-token"], ids=["no token", "token"])
def test_stop_gets_through_a_limit_filled_by_silent_connections(token):
    data = scenario_data(
        duration=20.0,
        settle_time=1.0,
        sigma={"initial": 0, "switches": []},
        operator={"port": 0, "token": token, "idle_timeout": 600.0},
    )
    run = InProcessRun(config.validate(data), None, noise=False, operator_port=0)
    silent = []
    try:
        for _ in range(2000):
            if run.controller.state is NodeState.RUNNING:
                break
            run.step()
        url = run.operator_url
        address = run.channels[0].server_address[:2]
        if token is None:
            # The operator's slots, all of them, and as many again at the limit.
            silent += silent_connections(address, 16)
        else:
            # Never authenticated: as many as their own slots and as many again at the limit,
            # none of them the operator's.
            silent += silent_connections(address, 16)
            assert send_command(url, "MODE DEXTEROUS", token=token) == "OK mode DEXTEROUS requested"
            assert json.loads(send_command(url, "STATUS", token=token)[3:])["requested"] == (
                "dexterous"
            )
            assert send_command(url, "STOP") == "ERR too many connections"  # not authenticated
            silent += authenticated_silent(address, token, 8)  # now the operator's slots too
        requested = run.controller.supervisor.status()["requested"]
        assert send_command(url, "STATUS", token=token) == "ERR too many connections"
        assert send_command(url, "MODE ENERGY_SAVING", token=token) == "ERR too many connections"
        assert run.controller.state is NodeState.RUNNING
        assert send_command(url, "STOP", token=token) == "OK stopping"
        for _ in range(3):
            run.step()
        assert run.controller.status()["state"] == "paused"
        assert run.controller.supervisor.status()["requested"] == requested  # refused: unchanged
        assert still_open(silent[0]) and still_open(silent[-1])
        # A new client at the limit closed the oldest there that had sent nothing.
        assert lines(silent[8]) == ["ERR too many connections"]
    finally:
        for sock in silent:
            sock.close()
        run.close()


def serving(server, threaded):
    """Serve ``server`` from its own thread, or (``threaded`` false) as a real-time loop does,
    from its idle wait; returns the function that ends it."""
    if threaded:
        server.start()
        return server.close
    done = threading.Event()

    def loop():
        while not done.is_set():
            server.serve_until(time.monotonic() + 0.01)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()

    def end():
        done.set()
        thread.join(timeout=30)
        server.close()

    return end


@pytest.mark.parametrize("threaded", [True, False], ids=["threaded", "idle wait"])
def test_an_idle_client_is_closed_after_the_idle_timeout_and_its_slot_served(threaded):
    settings = config.Operator(port=0, max_connections=1, idle_timeout=0.2)
    server = OperatorServer(Target(), settings)
    end = serving(server, threaded)
    try:
        with socket.create_connection(server.server_address[:2], timeout=60) as idle:
            assert lines(idle) == ["ERR idle for 0.2 s"]
            assert idle.recv(10) == b""
        assert send_command(server.url, "STATUS", timeout=60).startswith("OK ")
        assert server.refused == 1
    finally:
        end()


def test_a_client_that_sends_lines_but_never_authenticates_is_closed_all_the_same():
    settings = config.Operator(port=0, token="s3cret-token", idle_timeout=0.2)
    server = OperatorServer(Target(), settings).start()
    try:
        with socket.create_connection(server.server_address[:2], timeout=60) as client:
            stream = client.makefile("rb")
            for _ in range(10_000):  # a line every 50 ms: well within the rate limit
                client.sendall(b"STATUS\n")
                reply = stream.readline().decode().strip()
                if reply != "ERR AUTH <token> required first":
                    break
                time.sleep(0.05)
            assert reply == "ERR not authenticated within 0.2 s"
            assert stream.readline() == b""
    finally:
        server.close()
