"""Signals and process deaths end every run cleanly: the stop on the wire, the outputs kept,
one line, the exit status, and no process of the run left behind."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from mecanum_hil.deploy.record.outputs import read_trace
from mecanum_hil.deploy.tools.kill_matrix import process_table
from tests.conftest import LOADED_MACHINE, ROOT, as_a_terminal_job, scenario_data
from tests.wire import assert_stopped_on_the_wire


class Run:
    """``mecanum-hil run`` in a session of its own, as a terminal's job or a service is."""

    def __init__(self, tmp_path: Path, runner: str, duration: float = 20.0, **sections):
        data = scenario_data(
            duration=duration,
            settle_time=1.0,
            sigma={"initial": 0, "switches": []},
            operator={"port": 0},
            **{**LOADED_MACHINE, **sections},
        )
        path = tmp_path / "run.yaml"
        path.write_text(yaml.safe_dump(data))
        self.out = tmp_path / "out"
        command = [sys.executable, "-m", "mecanum_hil", "run", str(path), "--out", str(self.out)]
        command += [] if runner == "lockstep" else [f"--{runner}"]
        self.process = subprocess.Popen(
            command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True, env={**os.environ, "RERUN_ANALYTICS": "false"},
            preexec_fn=as_a_terminal_job,
        )  # fmt: skip

    def wait_running(self, seconds: float = 2.0) -> None:
        """Until the controller's operator channel says it has run ``seconds`` of the scenario:
        mid-run, the drives armed, whatever the recorder has written yet (ten nice levels below
        the run, a loaded machine leaves it writing late: a signal sent once its files grew had
        found the 20 s run already completed)."""
        assert self.process.stderr is not None
        line = self.process.stderr.readline()  # the run's first: its operator channel's address
        found = re.search(r"tcp://([\d.]+):(\d+)", line)
        assert found is not None, line
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and self.process.poll() is None:
            try:
                with socket.create_connection((found[1], int(found[2])), timeout=5) as sock:
                    sock.sendall(b"STATUS\n")
                    answer = sock.makefile().readline()
            except OSError:
                answer = ""
            if answer.startswith("OK "):
                status = json.loads(answer[3:])
                if status["state"] == "running" and status["t"] >= seconds:
                    return
            time.sleep(0.1)
        raise AssertionError(f"not running {seconds:g} s into the scenario within 60 s")

    def processes(self) -> dict[int, str]:
        """Every process of the run: its session's and its children's (in groups of their own)."""
        leader = self.process.pid
        return {
            pid: command
            for pid, parent, session, command in process_table()
            if leader in (session, parent)
        }

    def end(self, timeout: float = 90) -> tuple[int, str]:
        _, err = self.process.communicate(timeout=timeout)
        return self.process.returncode, err


def assert_gone(pids: dict[int, str]) -> None:
    """Each of ``pids`` ends (its parent's death reaches it) within a few seconds."""
    deadline = time.monotonic() + 15
    left = pids
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = {pid: cmd for pid, cmd in pids.items() if Path(f"/proc/{pid}").exists()}
    assert not left, f"left running: {left}"


def assert_complete(out: Path, stop_reason: str) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"].startswith(stop_reason), summary["stop_reason"]
    assert (out / "trace.csv").read_text().endswith("\n")
    columns, rows = read_trace(out / "trace.csv")
    assert len(rows) > 20 and rows.shape[1] == len(columns)
    assert np.all(np.isfinite(rows))
    return summary


def one_line(err: str) -> list[str]:
    lines = [line for line in err.splitlines() if not line.startswith("operator channel on")]
    assert "Traceback" not in err, err
    return lines


@pytest.mark.parametrize(
    ("runner", "signum", "group"),
    [
        # Ctrl-C in a terminal: the whole foreground group
        pytest.param("realtime", signal.SIGINT, True, id="realtime-SIGINT-group"),
        # SIGTERM to the main process: test_robustness; the other runners and kill -- -PGID:
        # mecanum-hil bench --kill-matrix (each a real-time run of its own: seconds apiece).
    ],
)
def test_a_signal_mid_run_stops_the_drives_and_keeps_every_output(tmp_path, runner, signum, group):
    run = Run(tmp_path, runner)
    run.wait_running()
    pids = run.processes()
    if group:
        os.killpg(run.process.pid, signum)
    else:
        os.kill(run.process.pid, signum)
    code, err = run.end()
    name = signal.Signals(signum).name
    assert code == 128 + signum, err
    assert one_line(err) == [f"mecanum-hil: interrupted by {name}: outputs in {run.out}/"]
    summary = assert_complete(run.out, f"interrupted by {name}")
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(run.out / "can.log")
    assert_gone(pids)


def test_ctrl_c_during_start_up_leaves_no_process_and_no_armed_drive(tmp_path):
    run = Run(tmp_path, "realtime")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(
        "firmware-sim" in command for command in run.processes().values()
    ):
        time.sleep(0.05)
    pids = run.processes()
    os.killpg(run.process.pid, signal.SIGINT)  # the drives' process is starting, or serving
    code, err = run.end()
    assert code == 130, err
    assert one_line(err)[-1].startswith("mecanum-hil: interrupted by SIGINT")
    assert_gone(pids)
    log = run.out / "can.log"
    if log.exists() and log.stat().st_size:  # the controller had begun: its stop is complete
        assert_stopped_on_the_wire(log)
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted by SIGINT"


def test_a_processes_run_ended_while_its_children_load_says_so_once(tmp_path):
    run = Run(tmp_path, "processes")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(run.processes()) < 3:
        time.sleep(0.05)  # the controller's and the drives' processes exist, loading or begun
    pids = run.processes()
    run.process.send_signal(signal.SIGTERM)  # as systemctl stop: the run's process alone
    code, err = run.end()
    assert code == 143, err
    assert one_line(err) == [f"mecanum-hil: interrupted by SIGTERM: outputs in {run.out}/"]
    assert_gone(pids)


def test_a_child_of_a_run_ended_while_it_loads_leaves_the_line_to_the_run(monkeypatch, capsys):
    import types

    from mecanum_hil.deploy import entry
    from mecanum_hil.deploy.lifetime import PARENT

    def loading(argv):  # the command's modules, interrupted while they load
        raise entry._TerminatedEarly()

    monkeypatch.setitem(sys.modules, "mecanum_hil.deploy.cli", types.SimpleNamespace(main=loading))
    handler = signal.getsignal(signal.SIGTERM)
    try:
        monkeypatch.setenv(PARENT, str(os.getppid()))
        assert entry.main([]) == 0 and capsys.readouterr().err == ""
        monkeypatch.delenv(PARENT)
        assert entry.main([]) == 143
        assert capsys.readouterr().err == "mecanum-hil: interrupted by SIGTERM while starting\n"
    finally:
        signal.signal(signal.SIGTERM, handler)


def test_the_drives_process_killed_during_start_up_is_named_in_the_summary(tmp_path):
    run = Run(tmp_path, "realtime")
    deadline = time.monotonic() + 60
    drives = None
    while drives is None and time.monotonic() < deadline:
        pids = run.processes()
        drives = next((pid for pid, command in pids.items() if "firmware-sim" in command), None)
        time.sleep(0.02)
    assert drives is not None
    os.kill(drives, signal.SIGKILL)  # before it serves its bus: nothing was commanded
    code, err = run.end()
    assert code == 2, err
    assert one_line(err) == [
        "mecanum-hil: error: the simulated drives did not serve their bus (killed by SIGKILL)"
    ]
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["stop_reason"].startswith("process simulated drives died (killed by SIGKILL)")
    assert summary["process_died"]["pid"] == drives
    assert summary["duration"] == 0.0 and summary["frames_tx"] == 0
    assert_gone(pids)


def test_the_drives_process_killed_mid_run_is_named_and_the_run_ends_without_traceback(tmp_path):
    run = Run(tmp_path, "realtime")
    run.wait_running()
    pids = run.processes()
    drives = next(pid for pid, command in pids.items() if "firmware-sim" in command)
    os.kill(drives, signal.SIGKILL)
    code, err = run.end()
    assert code == 1, err
    assert "Traceback" not in err, err
    summary = assert_complete(run.out, "process simulated drives died (killed by SIGKILL)")
    died = summary["process_died"]
    assert died["process"] == "simulated drives" and died["exit_status"] == -9
    assert died["noticed_at"] == summary["stop_time"]
    assert_gone(pids)


def test_a_dead_recorder_is_counted_named_and_stops_the_run(tmp_path):
    run = Run(tmp_path, "realtime", duration=12.0)
    run.wait_running()
    pids = run.processes()
    recorder = next(pid for pid, command in pids.items() if "spawn_main" in command)
    os.kill(recorder, signal.SIGKILL)
    code, err = run.end()
    assert code == 1, err
    assert "Traceback" not in err, err
    lost = [line for line in err.splitlines() if "the recorder process died" in line]
    assert len(lost) == 1 and "killed by SIGKILL" in lost[0] and "the run stops" in lost[0], err
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["stop_reason"].startswith("the recorder process died (killed by SIGKILL)")
    assert summary["process_died"]["process"] == "recorder"
    # What the recorder took and never wrote is counted; the rest the run wrote itself, the
    # stop that followed among it.
    lost_rows = summary["recording_lost"]["rows"]
    columns, rows = read_trace(run.out / "trace.csv")
    t = rows[:, columns.index("t")]
    assert len(t) + lost_rows == pytest.approx(round(t[-1] * 100) + 1, abs=2)
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(run.out / "can.log")
    assert_gone(pids)
    # The next run in the same directory starts and ends cleanly.
    code, err = Run(tmp_path, "lockstep", duration=2.0).end()
    assert code == 0, err
    assert json.loads((run.out / "summary.json").read_text())["stop_reason"] is None


def test_a_failing_write_is_recorded_never_raised(tmp_path):
    from mecanum_hil.deploy.record.outputs import WholeLineFile

    full = WholeLineFile(Path("/dev/full"), append=True)  # every write: ENOSPC
    full.write("a whole line\n")
    full.write("and half a")
    full.flush()
    assert full.error == "/dev/full: No space left on device"
    full.write(" line\nanother\n")
    full.close()
    assert full.lost_lines == 3


@pytest.fixture
def small_disk(tmp_path):
    """A 600 kB filesystem of the test's own (a tmpfs: mounting one takes root)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs takes root")
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mount)])
    if done.returncode != 0:
        pytest.skip("no tmpfs could be mounted here")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


def test_a_full_disk_stops_the_run_keeps_whole_records_and_the_summary(
    tmp_path, small_disk, capsys
):
    import can

    from mecanum_hil.deploy.cli import main
    from mecanum_hil.mecanum.protocol import Codec

    # 30 s of outputs are well over 600 kB (10 s came close to fitting): the disk fills mid-run.
    data = scenario_data(duration=30.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
    data["operator"] = {"enabled": False}
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    out = small_disk / "out"
    assert main(["run", str(path), "--out", str(out)]) == 1
    printed = capsys.readouterr()
    assert "Traceback" not in printed.err
    assert "not written" not in printed.err  # the stop's line says it; the rest is counted
    summary = json.loads((out / "summary.json").read_text())
    reason = summary["stop_reason"]
    assert reason.startswith(f"cannot write {out}/") and reason.endswith("No space left on device")
    assert f"stopped: {reason}" in printed.out
    assert summary["all_idle"] is True  # the drives stopped, though can.log could not say it
    lost = summary["recording_lost"]
    assert lost["rows"] + lost["frames"] > 0
    # Every file whole up to its last record: the trace to its last row, can.log to its last line.
    text = (out / "trace.csv").read_text()
    assert text.endswith("\n")
    _, rows = read_trace(out / "trace.csv")
    assert len(rows) > 50 and np.all(np.isfinite(rows))
    assert (out / "can.log").read_text().endswith("\n")
    codec = Codec()
    frames = [codec.decode(message) for message in can.LogReader(out / "can.log")]
    assert len(frames) > 400


def test_a_full_disk_in_real_time_is_said_in_one_line_naming_the_file(small_disk):
    run = Run(small_disk, "realtime", duration=30.0)
    code, err = run.end()
    assert code == 1, err
    ours = [line for line in one_line(err) if "re_" not in line]  # rerun's own log aside
    summary = json.loads((run.out / "summary.json").read_text())
    reason = summary["stop_reason"]
    assert reason.startswith(f"the recorder process died (cannot write {run.out}/"), reason
    assert "No space left on device)" in reason
    assert ours == [f"{reason}: nothing more is recorded, the run stops"], err
    assert summary["all_idle"] is True and summary["process_died"]["process"] == "recorder"
    lost = summary["recording_lost"]
    assert lost["rows"] + lost["frames"] > 0
    # The controller's rows and the plant's, whole up to the failure; the merged trace.csv,
    # written after the run on a disk already full, holds whole lines only, and what it could
    # not take is counted.
    for name in ("controller.csv", "plant.csv", "can.log"):
        assert (run.out / name).read_text().endswith("\n"), name
    controller = (run.out / "controller.csv").read_text().splitlines()
    assert len(controller) > 50
    assert all(len(line.split(",")) == len(controller[0].split(",")) for line in controller)
    trace = (run.out / "trace.csv").read_text()
    assert not trace or trace.endswith("\n")
    assert lost["trace_rows"] > 0
