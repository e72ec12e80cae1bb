"""Campaigns: the sweep schema and its grid, and runs on local and external Dask clusters."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.tools import campaign
from mecanum_hil.deploy.tools.sweep import Cluster, connect, run_plan, run_task
from mecanum_hil.mecanum import sweep
from tests.conftest import as_a_terminal_job

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent

SHORT = {
    "duration": 6.0,
    "settle_time": 1.0,
    "robot": {"wheel_radius": 0.05, "half_length": 0.2, "half_width": 0.15,
              "max_wheel_speed": 50.0},
    "initial_state": {"x": 1.0, "y": -6.5, "theta": 0.0, "v1": 0.5, "v2": 0.0},
    "trajectory": {
        "position": {"type": "circle", "center": [0.0, 0.0], "radius": 8.0, "omega": 0.15},
        "orientation": {"type": "linear", "offset": 1.5707963267948966, "rate": 0.15},
    },
    "gains": {"position_p": [1.0, 1.0], "position_d": [1.0, 1.0], "orientation": 0.75,
              "transversal": 0.65},
    "sigma": {"initial": 0, "switches": [[1.0, 1], [3.0, 0]]},
    "noise": {"q": 0.4, "k": 0.1, "seed": 1},
    "operator": {"enabled": False},
}  # fmt: skip
"""A few seconds of Simulation 1: about 0.3 s a run offline."""

GRID = {"gains.orientation": [0.5, 1.0], "noise.seed": {"range": [1, 5]}}


def write_sweep(directory: Path, vary: dict, runner: str = "simulate", **extra) -> Path:
    (directory / "short.yaml").write_text(yaml.safe_dump(SHORT))
    path = directory / "sweep.yaml"
    path.write_text(
        yaml.safe_dump(
            {"scenario": "short.yaml", "runner": runner, "vary": vary, **extra}, sort_keys=False
        )
    )
    return path


def comparable(rows: dict) -> list[dict]:
    """Every field of every row but the times it took, in combination order."""
    timing = ("wall_time", "cpu_time")
    return [{k: v for k, v in rows[i].items() if k not in timing} for i in sorted(rows)]


def table(plan: sweep.Plan, rows: dict) -> list[dict]:
    return [
        {k: v for k, v in campaign.table_row(plan, rows[i]).items() if k != "wall_time"}
        for i in sorted(rows)
    ]


# --- the schema and its grid ---------------------------------------------------------------


def test_the_grid_is_the_product_in_file_order_with_range_stop_excluded(tmp_path):
    plan = sweep.load(write_sweep(tmp_path, GRID))
    assert plan.keys == ("gains.orientation", "noise.seed")
    assert [c.values for c in plan.combinations] == [
        {"gains.orientation": g, "noise.seed": s} for g in (0.5, 1.0) for s in (1, 2, 3, 4)
    ]
    third = plan.combinations[2].scenario
    assert third["gains"]["orientation"] == 0.5 and third["noise"]["seed"] == 3
    assert third["gains"]["transversal"] == 0.65  # the rest of the scenario, resolved
    assert third["controller"]["rate_hz"] == 100.0  # defaults filled in


def test_linspace_includes_both_ends_and_range_takes_a_step(tmp_path):
    vary = {
        "supervisor.min_sagittal_speed": {"linspace": [0.3, 0.5, 3]},
        "noise.seed": {"range": [10, 3, -3]},
    }
    plan = sweep.load(write_sweep(tmp_path, vary))
    speeds = sorted({c.values["supervisor.min_sagittal_speed"] for c in plan.combinations})
    assert speeds == pytest.approx([0.3, 0.4, 0.5], abs=1e-15)
    assert [c.values["noise.seed"] for c in plan.combinations[:3]] == [10, 7, 4]


def test_an_absent_section_is_created_with_its_defaults(tmp_path):
    plan = sweep.load(write_sweep(tmp_path, {"faults.drop_rate": [0.0, 0.1]}, runner="run"))
    faults = plan.combinations[1].scenario["faults"]
    assert faults["drop_rate"] == 0.1 and faults["seed"] == 0 and faults["direction"] == "both"


@pytest.mark.parametrize(
    ("vary", "extra", "message"),
    [
        ({"gains.orientation": [0.5, 0.0]}, {},
         "sweep.yaml: combination 1 (gains.orientation=0.0): short.yaml: gains.orientation = 0.0"),
        ({"gains.foo": [1]}, {}, "vary: gains.foo: no such key in the scenario schema"),
        ({"duration.x": [1]}, {}, "vary: duration.x: no such key in the scenario schema"),
        ({"Gains": [1]}, {}, "'Gains' is not a dotted key"),
        ({"noise.seed": {"range": [3, 3]}}, {}, "range = [3, 3]: range [3, 3] is empty"),
        ({"noise.seed": {"linspace": [0, 1]}}, {}, "noise.seed: linspace = [0, 1]"),
        ({"noise.seed": 3}, {}, "vary: noise.seed = 3: expected a list of values"),
        ({"noise.seed": [1.5]}, {}, "combination 0 (noise.seed=1.5): short.yaml: noise.seed = 1.5"),
        ({"noise.seed": [1]}, {"runner": "sim"}, "runner = 'sim'"),
        ({"noise.seed": [1]}, {"seeds": 3}, "seeds: unknown key"),
        ({"noise.seed": [1]}, {"scenario": "absent.yaml"}, "absent.yaml: cannot read"),
        ({"noise.seed": [1]}, {"controller": "naive", "runner": "run"}, "naive exists only with"),
        ({"noise.seed": {"range": [0, 400_000]}}, {}, "more than 100000 combinations"),
    ],
)  # fmt: skip
def test_bad_sweep_files_get_one_line_and_exit_2(tmp_path, capsys, vary, extra, message):
    path = write_sweep(tmp_path, vary)
    data = yaml.safe_load(path.read_text())
    data.update(extra)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1, error
    assert not (tmp_path / "out").exists()  # refused before anything ran


def test_local_cluster_options_are_refused_with_a_scheduler(tmp_path, capsys):
    path = write_sweep(tmp_path, {"noise.seed": [1]})
    argv = ["sweep", str(path), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9"]
    assert main([*argv, "--workers", "2"]) == 2
    assert "--workers and --dashboard are for the local cluster" in capsys.readouterr().err


def test_the_sweep_reference_matches_the_schema():
    from docs import readme
    from mecanum_hil.mecanum.reference import SWEEP_SECTIONS, markdown_reference

    expected = markdown_reference(SWEEP_SECTIONS)
    assert readme.read("sweep-reference") == expected, "regenerate with: make reference"


def test_the_example_sweeps_are_valid():
    files = sorted((ROOT / "config" / "sweeps").glob("*.yaml"))
    assert len(files) >= 3
    for path in files:
        assert sweep.load(path).combinations


def test_a_failing_run_is_a_row_with_its_error():
    bad = dict(SHORT, gains=dict(SHORT["gains"], orientation=-1.0))
    row = run_task(7, bad, "simulate", "unified", True, None)
    assert row["index"] == 7 and row["summary"] is None
    assert "gains.orientation = -1.0" in row["error"]


# --- campaigns on clusters --------------------------------------------------------------------


@pytest.fixture(scope="module")
def grid_plan(tmp_path_factory) -> sweep.Plan:
    return sweep.load(write_sweep(tmp_path_factory.mktemp("grid"), GRID))


@pytest.fixture(scope="module")
def one_worker(grid_plan):
    with connect(workers=1) as cluster:
        return run_plan(cluster, grid_plan)


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, no dashboard."""
    directory = tmp_path_factory.mktemp("dask")
    scheduler_file = directory / "scheduler.json"
    processes = []

    def start(*args: str) -> subprocess.Popen:
        process = subprocess.Popen(
            [str(BIN / "dask"), *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=directory,
        )
        processes.append(process)
        return process

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(scheduler_file))  # fmt: skip
        workers = {
            name: start("worker", "--scheduler-file", str(scheduler_file), "--host", "127.0.0.1",
                        "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", name)
            for name in ("w0", "w1")
        }  # fmt: skip
        for _ in range(300):
            if scheduler_file.exists() and scheduler_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        yield address, workers
    finally:
        for process in processes:
            process.kill()
        for process in processes:
            process.wait(timeout=30)


def test_two_local_workers_give_the_rows_of_one(grid_plan, one_worker):
    with connect(workers=2) as cluster:
        assert cluster.workers == 2 and cluster.local
        assert cluster.scheduler.startswith("tcp://127.0.0.1:")
        two = run_plan(cluster, grid_plan)
    assert len(two.rows) == len(grid_plan.combinations) == 8
    assert all(row["error"] is None for row in two.rows.values())
    assert comparable(two.rows) == comparable(one_worker.rows)
    assert not two.interrupted and two.retries == 0
    # Different seeds and gains give different runs: the comparison above could fail.
    assert len({row["summary"]["rms_position_error"] for row in two.rows.values()}) == 8


def test_an_external_cluster_that_loses_a_worker_completes_every_row(
    grid_plan, one_worker, external_cluster
):
    from distributed import Client

    address, workers = external_cluster
    client = Client(address, timeout="30s")
    try:
        client.wait_for_workers(2, timeout=60)
        killed: list[str] = []

        def kill_a_busy_worker(row: dict) -> None:
            if killed:
                return
            info = client.scheduler_info(n_workers=-1)["workers"]
            for worker, keys in client.processing().items():
                if keys:
                    name = info[worker]["name"]
                    workers[name].kill()
                    killed.append(name)
                    return

        outcome = run_plan(
            Cluster(client, address, 2, local=False), grid_plan, None, kill_a_busy_worker
        )
    finally:
        client.close()
    assert killed, "no worker was busy after the first row"
    assert workers[killed[0]].wait(timeout=30) == -signal.SIGKILL
    assert outcome.retries >= 1  # the killed worker's task ran again elsewhere
    assert len(outcome.rows) == 8 and all(row["error"] is None for row in outcome.rows.values())
    assert comparable(outcome.rows) == comparable(one_worker.rows)


def test_the_sweep_command_on_an_external_cluster_writes_the_local_rows(
    tmp_path, grid_plan, one_worker, external_cluster
):
    address, _ = external_cluster
    path = write_sweep(tmp_path, GRID)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--scheduler", address]) == 0
    names, rows = campaign.read_results(tmp_path / "out" / campaign.RESULTS)
    assert names[:2] == ["gains.orientation", "noise.seed"]
    assert names[2:] == [*campaign.FIGURES, *campaign.COLUMNS_AFTER]
    expected = table(grid_plan, one_worker.rows)
    for row, want in zip(rows, expected, strict=True):
        assert row["gains.orientation"] == repr(want["gains.orientation"])
        assert float(row["rms_position_error"]) == want["rms_position_error"]
        assert float(row["energy"]) == want["energy"]
        assert row["error"] == "" and row["stop_reason"] == ""
    figures = json.loads((tmp_path / "out" / campaign.CAMPAIGN).read_text())
    assert figures["scheduler"] == address and figures["finished"] == 8
    assert (tmp_path / "out" / campaign.FIGURE).stat().st_size > 10_000


def test_a_hil_campaign_keeps_its_runs_and_records_safe_stops(tmp_path):
    vary = {"faults.drop_rate": [0.0, 0.1], "faults.firmware_stop_at": [None, 2.0]}
    path = write_sweep(tmp_path, vary, runner="run")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--keep-runs"]) == 0
    _, rows = campaign.read_results(out / campaign.RESULTS)
    assert [r["faults.firmware_stop_at"] for r in rows] == ["", "2.0", "", "2.0"]
    for row in rows:
        stopped = row["faults.firmware_stop_at"] != ""
        assert (row["stop_reason"] != "") == stopped and row["error"] == ""
    for index, row in enumerate(rows):
        run = out / campaign.RUNS / f"{index:04d}"
        summary = json.loads((run / "summary.json").read_text())
        assert (summary["stop_reason"] is not None) == (index % 2 == 1)
        # The drives' own energy figure, where they report power (empty where they do not).
        measured = summary["energy_measured"]
        if measured is None:
            assert row["energy_measured"] == ""
        else:
            assert float(row["energy_measured"]) == pytest.approx(measured)
        assert (run / "can.log").stat().st_size > 0
    figures = json.loads((out / campaign.CAMPAIGN).read_text())
    assert figures["stopped"] == 2 and figures["failures"] == 0 and figures["workers"] == 2


def test_ctrl_c_keeps_the_finished_rows(tmp_path):
    # 40 runs of about 0.3 s: Ctrl-C comes after the second, long before the last, even when
    # this test's own process waits seconds for a core on a loaded machine.
    path = write_sweep(tmp_path, {"noise.seed": {"range": [1, 41]}})
    out = tmp_path / "out"
    command = [str(BIN / "mecanum-hil"), "sweep", str(path), "--out", str(out), "--workers", "1",
               "--keep-runs"]  # fmt: skip
    process = subprocess.Popen(
        command,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=as_a_terminal_job,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list(out.glob("runs/*/summary.json"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, err
    assert "Traceback" not in err, err
    figures = json.loads((out / campaign.CAMPAIGN).read_text())
    assert figures["interrupted"] is True
    _, rows = campaign.read_results(out / campaign.RESULTS)
    # Two runs had written their directories; the second's result may not have reached the
    # campaign when Ctrl-C came, the first's had.
    assert 1 <= len(rows) == figures["finished"] < 40, (len(rows), figures)
    for row in rows:  # each kept row is its run's own summary
        summary = json.loads(
            (out / campaign.RUNS / f"{int(row['run']):04d}" / "summary.json").read_text()
        )
        assert float(row["rms_position_error"]) == summary["rms_position_error"]
    assert group_ends(process.pid, within=30.0)  # nothing of the campaign is left running


def group_ends(group: int, within: float) -> bool:
    """Whether a process group empties (its last exited children are reaped by init) in time."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def test_a_shortened_sweep_shortens_every_combination_as_run_duration_does(tmp_path):
    from mecanum_hil.mecanum import config

    plan = sweep.load(write_sweep(tmp_path, {"noise.seed": [1, 2]}))
    short = sweep.shortened(plan, 2.0)
    assert [c.values for c in short.combinations] == [c.values for c in plan.combinations]
    for before, after in zip(plan.combinations, short.combinations, strict=True):
        expected = config.shortened(config.validate(before.scenario), 2.0).model_dump(mode="json")
        assert after.scenario == expected
        assert (after.scenario["duration"], after.scenario["sigma"]["switches"]) == (
            2.0,
            [[1.0, 1]],
        )


def test_a_sweep_duration_longer_than_its_scenario_is_one_line(tmp_path, capsys):
    path = write_sweep(tmp_path, {"noise.seed": [1, 2]})
    argv = ["sweep", str(path), "--out", str(tmp_path / "out"), "--duration", "7"]
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        "mecanum-hil: error: --duration 7: sweep.yaml: combination 0 (noise.seed=1): "
        "7 s is longer than the scenario (6 s)\n"
    )
    assert not (tmp_path / "out").exists()
