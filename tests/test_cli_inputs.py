"""Bad command-line inputs exit 2 with one line naming what was wrong (no traceback unless
--debug, and then exit 2 too); ``--duration`` shortens the scenario of the commands that run
one, as :func:`mecanum.config.shortened` does."""

import json
import socket
from pathlib import Path

import pytest
import yaml

from deploy.cli import main
from mecanum import config
from tests.conftest import LOADED_MACHINE, scenario_data

SHORT = {"duration": 4.0, "settle_time": 2.0, "sigma": {"initial": 0, "switches": [[1.0, 1]]}}


@pytest.fixture
def scenario(tmp_path) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario_data(**SHORT, operator={"port": 0})))
    return path


def error_line(capsys) -> str:
    """The one line the command wrote to stderr."""
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def usage_error(capsys, argv: list[str]) -> str:
    """argparse's refusal of an option's value: exit 2, its usage then one line."""
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("command", ["run", "simulate"])
def test_an_output_path_that_is_a_file_is_one_line(tmp_path, capsys, scenario, command):
    target = tmp_path / "taken"
    target.write_text("a file\n")
    assert main([command, str(scenario), "--out", str(target)]) == 2
    assert error_line(capsys) == f"mecanum-hil: error: {target}: exists and is not a directory"
    assert target.read_text() == "a file\n"


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="no /proc")
def test_an_output_path_that_cannot_be_made_is_one_line(capsys, scenario):
    assert main(["run", str(scenario), "--out", "/proc/nope"]) == 2
    assert error_line(capsys) == (
        "mecanum-hil: error: /proc/nope: cannot create the directory: No such file or directory"
    )


def test_a_json_file_that_cannot_be_written_is_one_line(tmp_path, capsys):
    from deploy.cli import _write_json
    from deploy.record.outputs import OutputError

    with pytest.raises(OutputError, match=r"nowhere/rows.json: not written: No such file"):
        _write_json(str(tmp_path / "nowhere" / "rows.json"), [])


@pytest.mark.parametrize("port", ["-1", "65536", "http"])
@pytest.mark.parametrize("command", ["run", "controller"])
def test_an_operator_port_out_of_range_is_refused(tmp_path, capsys, scenario, command, port):
    line = usage_error(capsys, [command, str(scenario), "--out", str(tmp_path / "o"),
                                "--operator-port", port])  # fmt: skip
    assert line.startswith(f"mecanum-hil {command}: error: argument --operator-port: '{port}'")
    assert not (tmp_path / "o").exists()


def test_debug_exits_2_as_without_it_with_the_traceback(tmp_path, capsys, scenario, debug_logging):
    target = tmp_path / "taken"
    target.write_text("")
    assert main(["--debug", "run", str(scenario), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert err.strip().splitlines()[-1] == (
        f"mecanum-hil: error: {target}: exists and is not a directory"
    )


@pytest.fixture
def busy_port():
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    try:
        yield holder.getsockname()[1]
    finally:
        holder.close()


@pytest.mark.parametrize(
    "argv", [["run"], ["run", "--realtime"], ["run", "--slcan"], ["controller"]],
    ids=["lockstep", "realtime", "slcan", "controller"],
)  # fmt: skip
def test_a_busy_operator_port_refuses_the_run_before_it_makes_anything(
    tmp_path, capsys, scenario, busy_port, argv
):
    out = tmp_path / "out"
    command = [*argv[:1], str(scenario), *argv[1:]]
    assert main([*command, "--out", str(out), "--operator-port", str(busy_port)]) == 2
    line = error_line(capsys)
    assert line == (
        f"mecanum-hil: error: operator.port: cannot listen on 127.0.0.1:{busy_port}: "
        "Address already in use"
    )
    assert not out.exists()
    # A directory a previous run left is left as it was (its summary.json too).
    out.mkdir()
    (out / "summary.json").write_text("{}\n")
    assert main([*command, "--out", str(out), "--operator-port", str(busy_port)]) == 2
    assert [p.name for p in out.iterdir()] == ["summary.json"]


@pytest.mark.parametrize("seconds", ["-5", "0", "nan", "inf", "soon"])
def test_bench_refuses_a_stress_duration_that_is_no_time(capsys, seconds):
    line = usage_error(capsys, ["bench", "--stress", "--stress-duration", seconds])
    assert line.startswith(f"mecanum-hil bench: error: argument --stress-duration: '{seconds}'")


@pytest.mark.parametrize("seconds", ["-1", "0", "nan"])
@pytest.mark.parametrize("command", ["run", "simulate", "controller", "check"])
def test_a_duration_that_is_no_time_is_refused(tmp_path, capsys, scenario, command, seconds):
    out = [] if command == "check" else ["--out", str(tmp_path / "o")]
    line = usage_error(capsys, [command, str(scenario), *out, "--duration", seconds])
    assert line == (
        f"mecanum-hil {command}: error: argument --duration: '{seconds}': "
        "seconds must be finite and > 0"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["run", "simulate", "controller", "check"])
def test_a_duration_longer_than_the_scenario_is_one_line(tmp_path, capsys, scenario, command):
    out = [] if command == "check" else ["--out", str(tmp_path / "o")]
    assert main([command, str(scenario), *out, "--duration", "4.5"]) == 2
    assert error_line(capsys) == (
        "mecanum-hil: error: --duration 4.5: 4.5 s is longer than the scenario (4 s)"
    )
    assert not (tmp_path / "o").exists()


def test_check_shows_the_shortened_scenario(capsys, scenario):
    argv = ["check", str(scenario), "--duration", "0.5", "--get", "duration", "--get", "sigma"]
    assert main([*argv, "--get", "settle_time"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["0.5", json.dumps({"initial": 0, "switches": []}), "0.25"]


def test_a_run_shortened_by_duration_is_the_file_shortened_by_hand(tmp_path, scenario):
    by_hand = tmp_path / "by-hand.yaml"
    data = scenario_data(**SHORT, operator={"port": 0})
    data.update(duration=1.5, settle_time=0.75, sigma={"initial": 0, "switches": [[1.0, 1]]})
    by_hand.write_text(yaml.safe_dump(data))
    outputs = []
    for path, shorter in ((scenario, ["--duration", "1.5"]), (by_hand, [])):
        out = tmp_path / path.stem
        assert main(["run", str(path), "--out", str(out), "--no-noise", *shorter]) == 0
        outputs.append([(out / name).read_bytes() for name in ("trace.csv", "can.log")])
        assert json.loads((out / "summary.json").read_text())["duration"] == pytest.approx(1.5)
    assert outputs[0] == outputs[1]


def test_simulate_runs_for_the_duration(tmp_path, scenario):
    out = tmp_path / "sim"
    assert main(["simulate", str(scenario), "--out", str(out), "--duration", "1"]) == 0
    rows = (out / "trace.csv").read_text().strip().splitlines()
    assert float(rows[-1].split(",")[0]) == pytest.approx(1.0)


def test_a_processes_run_gives_its_controller_the_duration(tmp_path):
    # The run's processes read the scenario the run wrote once, in its folder: --duration's.
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(scenario_data(**SHORT, **LOADED_MACHINE)))
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--processes", "--duration", "1.5"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["duration"] == pytest.approx(1.5) and summary["stop_reason"] is None
    assert config.load(out / "scenario.yaml").duration == 1.5


def test_the_bench_shortens_its_runs_with_shortened():
    # The bench, the kill matrix and --duration: one rule, config.shortened.
    from deploy.tools.bench import _at_rate

    scenario = config.validate(scenario_data(**SHORT))
    at = _at_rate(scenario, 200.0, 2.0)
    assert (at.duration, at.settle_time, at.sigma.switches) == (2.0, 1.0, [(1.0, 1)])
    assert at.controller.rate_hz == 200.0
    assert _at_rate(scenario, 100.0, 10.0).duration == 10.0  # the bench's runs may be longer
