"""`mecanum-hil simulate` end to end on the shipped scenario and on small ones."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.record.outputs import read_trace
from mecanum_hil.deploy.tools.compare import significant
from mecanum_hil.mecanum.noise import noise_process
from tests.conftest import CONFIG, ROOT, scenario_data

REQUIRED_COLUMNS = [
    *("t", "sigma_requested", "sigma", "x_d", "y_d", "theta_d", "x", "y", "theta"),
    *("v1", "v2", "u1", "u2", "u3", "wheel_fl", "wheel_fr", "wheel_rr", "wheel_rl"),
]


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("circle")
    assert main(["simulate", str(CONFIG / "circle.yaml"), "--out", str(out), "--no-noise"]) == 0
    return out


def test_circle_outputs_and_bounds(circle_run):
    columns, rows = read_trace(circle_run / "trace.csv")
    assert set(REQUIRED_COLUMNS) <= set(columns)
    assert len(rows) == 6001 and rows[1, 0] == pytest.approx(0.01)
    assert np.all(np.isfinite(rows))
    wheels = rows[:, [columns.index(f"wheel_{w}") for w in ("fl", "fr", "rr", "rl")]]
    assert np.max(np.abs(wheels)) <= 50.0
    summary = json.loads((circle_run / "summary.json").read_text())
    for key in (
        "controller",
        "duration",
        "peak_wheel_speed",
        "max_v2_jump",
        "rms_position_error",
        "switches",
        "energy",
        "energy_dexterous_only",
    ):
        assert key in summary
    assert summary["peak_wheel_speed"] == pytest.approx(np.max(np.abs(wheels)))
    assert summary["rms_position_error"] < 1e-3
    assert summary["energy"] < summary["energy_dexterous_only"]
    # the start is deferred too: energy-saving is requested at t = 0 but v1(0) is below the bound
    assert [s["to"] for s in summary["switches"]] == [0, 1, 0, 1, 0]
    assert summary["switches"][0]["t_requested"] == 0.0 < summary["switches"][0]["t_active"]
    assert all(
        set(s) == {"t_requested", "t_active", "from", "to", "reason"} for s in summary["switches"]
    )
    assert (circle_run / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_redraws_the_figure(circle_run, capsys):
    figure = circle_run / "figure.png"
    figure.unlink()
    assert main(["plot", str(circle_run)]) == 0
    assert figure.stat().st_size > 10_000


def test_naive_baseline_reports_its_v2_jump(tmp_path):
    data = scenario_data(duration=20.0, sigma={"initial": 0, "switches": [[6.0, 1], [12.0, 0]]})
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["simulate", str(path), "--out", str(tmp_path / "o"), "--controller", "naive"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["controller"] == "naive" and summary["max_v2_jump"] > 1.0


def test_compare_writes_into_the_first_run_and_prints_what_a_unified_run_achieves(
    circle_run, tmp_path, monkeypatch, capsys
):
    data = scenario_data(duration=20.0, sigma={"initial": 0, "switches": [[6.0, 1], [12.0, 0]]})
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    naive = tmp_path / "naive"
    assert (
        main(["simulate", str(tmp_path / "s.yaml"), "--out", str(naive), "--controller", "naive"])
        == 0
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert main(["compare", str(circle_run), str(naive)]) == 0
    out = capsys.readouterr().out
    figure = circle_run / f"compare-{circle_run.name}-naive.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not any(elsewhere.iterdir())
    assert out.endswith(f"wrote {figure}\n")
    rms = json.loads((circle_run / "summary.json").read_text())["rms_position_error"]
    row = next(line for line in out.splitlines() if line.startswith("rms position error"))
    assert row.split()[-2] == significant(1000 * rms) and float(row.split()[-2]) > 0, row
    assert len(significant(1000 * rms).strip("0.")) == 3  # three significant digits [mm]
    assert main(["compare", str(circle_run), str(naive), "--out", str(tmp_path / "both")]) == 0
    assert (tmp_path / "both" / figure.name).is_file()


@pytest.mark.parametrize(
    ("key", "raw", "printed"),
    [
        ("faults", False, "null"),
        ("controller.compensation", False, "true"),
        ("robot.node_ids", False, '{"fl": 0, "fr": 1, "rr": 2, "rl": 3}'),
        ("noise.model", False, '"sampled"'),
        ("noise.model", True, "sampled"),
        ("duration", True, "60.0"),
    ],
)
def test_check_get_prints_json_and_raw_strings_bare(key, raw, printed, capsys):
    assert main(["check", "circle", "--get", key, *(["--raw"] if raw else [])]) == 0
    assert capsys.readouterr().out == printed + "\n"


def test_can_up_reads_the_interface_from_the_config(tmp_path):
    hil = Path(sys.executable).parent / "mecanum-hil"
    script = [str(ROOT / "deploy" / "can-up.sh"), "--dry-run", str(CONFIG / "robot-socketcan.yaml")]
    result = subprocess.run(
        ["bash", *script], env={**os.environ, "MECANUM_HIL": str(hil)}, capture_output=True,
        text=True, check=False, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [
        "ip link set can0 down",
        "ip link set can0 type can bitrate 1000000 restart-ms 100",
        "ip link set can0 txqueuelen 1000",
        "ip link set can0 up",
    ]


def test_same_seed_same_trace_byte_for_byte(tmp_path):
    data = scenario_data(
        duration=8.0,
        settle_time=1.0,
        noise={"q": 0.4, "k": 0.1, "seed": 5},
        sigma={"initial": 0, "switches": [[3.0, 1], [5.0, 0]]},
    )
    traces = []
    for run, seed in enumerate((5, 5, 6)):
        data["noise"]["seed"] = seed
        path = tmp_path / f"s{run}.yaml"
        path.write_text(yaml.safe_dump(data))
        assert main(["simulate", str(path), "--out", str(tmp_path / f"o{run}")]) == 0
        traces.append((tmp_path / f"o{run}" / "trace.csv").read_bytes())
    assert traces[0] == traces[1]
    assert traces[0] != traces[2]
    # the noise added to u is in the trace (the continuous reading, drawn each 1 ms) and drawn
    columns, rows = read_trace(tmp_path / "o0" / "trace.csv")
    process = noise_process("continuous", 0.4, 0.1, 0.001, seed=5)
    expected = np.array([process.advance_to(t).copy() for t in rows[:, 0]])
    noise = rows[:, [columns.index(n) for n in ("n1", "n2", "n3")]]
    assert np.allclose(noise, expected, rtol=1e-12, atol=1e-15)
    assert (tmp_path / "o0" / "noise.png").stat().st_size > 10_000


def test_check_prints_the_resolved_configuration(capsys):
    assert main(["check", str(CONFIG / "line.yaml")]) == 0
    resolved = json.loads(capsys.readouterr().out)
    assert resolved["supervisor"]["min_sagittal_speed"] == 0.2
    assert resolved["controller"]["stale_periods"] == 8


def test_schema_is_json_schema(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["additionalProperties"] is False
    assert "duration" in schema["required"]


def test_a_baseline_that_meets_its_singularity_ends_with_its_reason(tmp_path, capsys):
    # the continuous reading's noise (std 0.89) drives the naive law into v1 = 0 (started at
    # speed: from rest its energy-saving law is singular at once)
    path = tmp_path / "line.yaml"
    text = (CONFIG / "line.yaml").read_text().replace("sampled", "continuous")
    path.write_text(text.replace("v1: 0.0,", "v1: 0.5,"))
    out = tmp_path / "naive"
    code = main(["simulate", str(path), "--out", str(out), "--controller", "naive"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"].startswith("naive energy-saving law is singular at v1 = 0 (t = ")
    stopped_at = float(summary["stop_reason"].rsplit("t = ", 1)[1].split()[0])
    _, rows = read_trace(out / "trace.csv")
    assert rows[-1, 0] == pytest.approx(stopped_at, abs=0.011) and np.all(np.isfinite(rows))
    assert "stopped: naive energy-saving law is singular" in capsys.readouterr().out


def test_a_baseline_singular_from_its_first_period_says_so_and_writes_its_summary(tmp_path, capsys):
    # the naive energy-saving law divides by v1: from rest it cannot take a first step
    out = tmp_path / "naive"
    code = main(["simulate", str(CONFIG / "circle.yaml"), "--out", str(out), "--controller",
                 "naive", "--no-noise"])  # fmt: skip
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "naive energy-saving law is singular at v1 = 0 (t = 0.00 s)"
    assert summary["rms_position_error"] is None and summary["peak_wheel_speed"] is None
    printed = capsys.readouterr().out
    assert "rms position error n/a" in printed and "stopped: naive" in printed
    assert not (out / "figure.png").exists()
