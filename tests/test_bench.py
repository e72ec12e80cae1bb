"""`mecanum-hil bench --quick` runs and reports every figure (no timing is asserted here)."""

import json

import pytest

from mecanum_hil.deploy.cli import main


def test_bench_quick_reports_every_figure(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(path)]) == 0
    results = json.loads(path.read_text())
    step = results["control_step_us"]
    for name in ("closed_form", "generic", "reference_numpy"):
        assert step[name]["median"] > 0 and step[name]["p99"] >= step[name]["median"]
    node = results["node_period_us"]
    assert node["stop_reason"] is None and node["bus_time_us_1M"] == 8 * 135
    assert node["running_periods"] == node["periods"]  # every timed period was one of control
    assert node["fraction_of_bus_time"] == node["median"] / 1080
    assert set(results["lockstep_realtime_factor"]) == {"100", "1000"}
    # Real-time figures depend on the machine's load: their presence is checked, not their values.
    realtime = results["realtime"]
    assert set(realtime) == {"100", "500", "work_us"}
    for rate in ("100", "500"):
        run = realtime[rate]
        assert {"jitter_ms", "deadline_misses", "stop_reason", "cpu", "host_floor"} <= set(run)
        floor = run["host_floor"]
        assert floor["cpu_us_per_period"] > 0 and "deadline_misses" in floor
        cpu = run["cpu"]
        if run["stop_reason"] is not None or cpu is None:
            # A loaded machine stopped it (stale data), or started its 2 s loop too late for a
            # window: the figures' presence is checked, and /proc's accounting below.
            continue
        # Each process of the run was found and cost something.
        opened, closed = cpu["window_node_time_s"]
        assert cpu["steady"] and cpu["window_s"] > 0 and 0.5 <= opened < closed <= 1.8 + 0.5
        roles = ("controller", "drives", "recorder")
        assert len({cpu[role]["pid"] for role in roles}) == 3  # three processes, each found
        for role in roles:
            assert cpu[role]["threads_us_per_period"]
        # /proc counts in 10 ms ticks: the recorder's 1.3 s at 100 Hz may not reach one, and
        # a window a late loop cut short (a loaded machine) may hold none of the others' either.
        assert cpu["recorder"]["us_per_period"] >= 0
        if cpu["window_s"] >= 0.5:
            assert cpu["controller"]["us_per_period"] > 0 and cpu["drives"]["us_per_period"] > 0
    work = realtime["work_us"]
    assert work["law"] > 0 and work["node_step"] > work["law"]
    assert work["physics_tick"]["dynamic"] > 0 and work["physics_tick"]["kinematic"] > 0
    # --ros beside the run without it (the wheels installed: make test installs them).
    ros = results["ros"]
    if "skipped" not in ros:
        row = ros["100"]
        assert set(row) == {"without", "ros", "ros_stalled_reader", "p99_runs", "p99_ratio"}
        for variant in ("without", "ros", "ros_stalled_reader"):
            assert {"jitter_ms", "deadline_misses", "cpu_us_per_period"} <= set(row[variant])
        assert row["ros"]["published_odom"] and row["without"]["published_odom"] is None
    bus = results["bus_load"]
    assert bus["frames_per_period"] == 8 and bus["bits_per_period"] == 8 * 135
    assert 900 < bus["1000k"]["max_rate_hz"] < 930
    campaign = results["sweep"]["two_workers"]
    assert campaign["runs"] == 4 and campaign["workers"] == 2 and campaign["failures"] == 0
    assert campaign["run_s"] > 0 and results["sweep"]["speedup"] is None
    assert 0 < campaign["cores_used"] <= 2.5  # two single-threaded workers (and their comms)
    table = capsys.readouterr().out
    assert "control_step_us" in table and "lockstep_realtime_factor" in table
    assert "CPU per period" in table and "floor" in table


def test_the_kernel_accounts_a_busy_child_and_its_threads():
    """/proc's CPU time of a child process that spins, found among this process's children."""
    import os
    import subprocess
    import sys
    import time

    from mecanum_hil.deploy.tools.cpu import children, command_line, cpu_seconds, thread_seconds

    # Our own interpreter with a fixed program: no shell, no outside input.
    child = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        deadline = time.monotonic() + 10.0
        while (cpu_seconds(child.pid) or 0.0) <= 0.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cpu_seconds(child.pid) > 0
        assert child.pid in children(os.getpid()) and "while True" in command_line(child.pid)
        assert set(thread_seconds(child.pid)) == {child.pid}  # one thread, the main one
    finally:
        child.kill()
        child.wait()
    assert cpu_seconds(child.pid) is None  # gone: no figure, no error


def test_the_ros_rows_compare_the_medians_of_runs_taken_in_turn():
    from mecanum_hil.deploy.tools.ros_bench import _row, format_ros

    def run(p99):
        return {"jitter_ms": {"p50": 0.1, "p99": p99}, "deadline_misses": 0,
                "cpu_us_per_period": {}, "ros_dropped": 0, "published_odom": 1}  # fmt: skip

    runs = {
        "without": [run(1.0), run(9.0), run(1.2)],  # one run beside a host's stall
        "ros": [run(1.1), run(1.3), run(1.0)],
        "ros_stalled_reader": [run(1.3), run(1.1), run(8.0)],
    }
    row = _row(runs)
    assert row["p99_runs"]["without"] == [1.0, 1.2, 9.0]
    assert row["without"]["jitter_ms"]["p99"] == 1.2 and row["ros"]["jitter_ms"]["p99"] == 1.1
    assert row["p99_ratio"] == pytest.approx(1.3 / 1.2)
    lines = format_ros({"duration": 20.0, "repeats": 3, "100": row})
    assert lines[-1] == (
        "   100 Hz  p99 ratio 1.08 (medians of without 1.000 1.200 9.000, ros 1.000 1.100 1.300, "
        "ros_stalled_reader 1.100 1.300 8.000)"
    )
