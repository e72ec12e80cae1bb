"""Bad command-line inputs exit 2 with one line naming what was wrong (no traceback unless
--debug, and then exit 2 too)."""

import socket
from pathlib import Path

import pytest
import yaml

from deploy.cli import main
from tests.conftest import scenario_data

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


def test_debug_exits_2_as_without_it_with_the_traceback(tmp_path, capsys, scenario):
    target = tmp_path / "taken"
    target.write_text("")
    assert main(["--debug", "run", str(scenario), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert err.strip().splitlines()[-1] == (
        f"mecanum-hil: error: {target}: exists and is not a directory"
    )


@pytest.mark.parametrize("port", ["-1", "65536", "http"])
@pytest.mark.parametrize("command", ["run", "controller"])
def test_an_operator_port_out_of_range_is_refused(tmp_path, capsys, scenario, command, port):
    line = usage_error(capsys, [command, str(scenario), "--out", str(tmp_path / "o"),
                                "--operator-port", port])  # fmt: skip
    assert line.startswith(f"mecanum-hil {command}: error: argument --operator-port: '{port}'")
    assert not (tmp_path / "o").exists()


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
