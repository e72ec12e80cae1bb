"""Bad command-line inputs exit 2 with one line naming what was wrong (no traceback unless
--debug, and then exit 2 too); ``--duration`` shortens the scenario of the commands that run
one, as :func:`mecanum.config.shortened` does."""

import json
import socket
from pathlib import Path

import pytest
import yaml

from mecanum_hil.deploy.cli import main
from mecanum_hil.mecanum import config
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
    from mecanum_hil.deploy.commands.common import write_json
    from mecanum_hil.deploy.record.outputs import OutputError

    with pytest.raises(OutputError, match=r"nowhere/rows.json: not written: No such file"):
        write_json(str(tmp_path / "nowhere" / "rows.json"), [])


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
@pytest.mark.parametrize(
    "command", ["run", "simulate", "controller", "check", "faults", "firmware-sim", "sweep"]
)
def test_a_duration_that_is_no_time_is_refused(tmp_path, capsys, scenario, command, seconds):
    out = [] if command in ("check", "faults") else ["--out", str(tmp_path / "o")]
    line = usage_error(capsys, [command, str(scenario), *out, "--duration", seconds])
    assert line == (
        f"mecanum-hil {command}: error: argument --duration: '{seconds}': "
        "seconds must be finite and > 0"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["run", "simulate", "controller", "check", "faults"])
def test_a_duration_longer_than_the_scenario_is_one_line(tmp_path, capsys, scenario, command):
    out = [] if command in ("check", "faults") else ["--out", str(tmp_path / "o")]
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


def test_the_fault_table_runs_the_shortened_scenario(monkeypatch, capsys, scenario):
    from mecanum_hil.deploy.tools import fault_table

    given = []
    monkeypatch.setattr(fault_table, "fault_table", lambda s, seed: given.append(s) or [])
    assert main(["faults", str(scenario), "--duration", "0.8", "--seed", "4"]) == 0
    assert [(s.duration, s.settle_time, s.sigma.switches) for s in given] == [(0.8, 0.4, [])]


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
    from mecanum_hil.deploy.tools.bench import _at_rate

    scenario = config.validate(scenario_data(**SHORT))
    at = _at_rate(scenario, 200.0, 2.0)
    assert (at.duration, at.settle_time, at.sigma.switches) == (2.0, 1.0, [(1.0, 1)])
    assert at.controller.rate_hz == 200.0
    assert _at_rate(scenario, 100.0, 10.0).duration == 10.0  # the bench's runs may be longer


def _missing(tmp_path: Path) -> tuple[str, str]:
    path = tmp_path / "absent.yaml"
    return str(path), f"{path}: cannot read: No such file or directory"


def _not_yaml(tmp_path: Path) -> tuple[str, str]:
    path = tmp_path / "broken.yaml"
    path.write_text("duration: [1, 2\n")
    return str(path), "broken.yaml: not valid YAML at line 2"


def _unknown_key(tmp_path: Path) -> tuple[str, str]:
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump({**scenario_data(**SHORT), "colour": "red"}))
    return str(path), "typo.yaml: colour: unknown key"


def _no_builtin(tmp_path: Path) -> tuple[str, str]:
    from mecanum_hil.mecanum import catalog

    names = ", ".join(b.name for b in catalog.builtins("scenario"))
    return "circel", (
        f"circel: no such file, and no built-in scenario of that name (built-in: {names}; "
        "mecanum-hil list)"
    )


SCENARIO_COMMANDS = {
    "simulate": ["simulate", "CONFIG", "--out", "OUT"],
    "run": ["run", "CONFIG", "--out", "OUT"],
    "controller": ["controller", "CONFIG", "--out", "OUT"],
    "firmware-sim": ["firmware-sim", "CONFIG", "--out", "OUT"],
    "identify": ["identify", "CONFIG", "--out", "OUT"],
    "faults": ["faults", "CONFIG", "--json", "OUT/rows.json"],
    "energy": ["energy", "CONFIG", "--json", "OUT/rows.json"],
    "bench": ["bench", "--config", "CONFIG", "--json", "OUT/figures.json"],
    "check": ["check", "CONFIG"],
}
"""Every command that reads a scenario, CONFIG and OUT to be filled in."""

TESTED_ELSEWHERE = {("simulate", "_unknown_key"), ("check", "_no_builtin")}
"""test_config's bad scenarios (simulate) and test_catalog's bad names (check)."""


@pytest.mark.parametrize(
    ("command", "bad"),
    [
        pytest.param(command, bad, id=f"{command}-{bad.__name__.strip('_')}")
        for command in SCENARIO_COMMANDS
        for bad in (_missing, _not_yaml, _unknown_key, _no_builtin)
        if (command, bad.__name__) not in TESTED_ELSEWHERE
    ],
)
def test_every_command_refuses_a_bad_scenario_in_one_line(tmp_path, capsys, command, bad):
    config_argument, expected = bad(tmp_path)
    before = sorted(tmp_path.iterdir())
    out = str(tmp_path / "out")
    argv = [config_argument if a == "CONFIG" else a.replace("OUT", out)
            for a in SCENARIO_COMMANDS[command]]  # fmt: skip
    assert main(argv) == 2
    assert error_line(capsys) == f"mecanum-hil: error: {expected}"
    assert sorted(tmp_path.iterdir()) == before  # refused before anything was made


@pytest.mark.parametrize(
    ("contents", "expected"),
    [
        (None, "SWEEP: cannot read: No such file or directory"),
        ("vary: [1, 2\n", "sweep.yaml: not valid YAML at line 2"),
    ],
    ids=["missing", "not-yaml"],
)
def test_sweep_refuses_a_sweep_file_it_cannot_read_in_one_line(
    tmp_path, capsys, contents, expected
):
    path = tmp_path / "sweep.yaml"
    if contents is not None:
        path.write_text(contents)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert error_line(capsys) == f"mecanum-hil: error: {expected.replace('SWEEP', str(path))}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["run", "circle", "--out", "OUT", "--realtime", "--viewer", "web"],
         "--viewer web: live viewing is for lockstep runs; a real-time run writes run.rrd when it "
         "ends (open it with rerun)"),
        (["firmware-sim", "circle", "--out", "OUT", "--serve", "--serve-datagram"],
         "--serve and --serve-datagram: one bus at a time"),
        (["firmware-sim", "circle", "--out", "OUT", "--slcan-server", "0", "--channel", "vcan0"],
         "--slcan-server serves its own bus: no --interface/--channel"),
        (["check", "circle", "--get", "gains.nothing"], "--get gains.nothing: no such key"),
        (["plot", "OUT"], "OUT: no trace.csv to plot"),
        (["compare", "OUT", "OUT"], "OUT: no summary.json (not a finished run)"),
        (["operator", "--connect", "bogus://x", "status"],
         "cannot open the operator link bogus://x: invalid URL, protocol 'bogus' not known"),
    ],
    ids=["run-viewer", "firmware-two-buses", "firmware-slcan-channel", "check-get", "plot",
         "compare", "operator-url"],
)  # fmt: skip
def test_a_bad_option_of_a_command_is_one_line_before_anything_is_made(
    tmp_path, capsys, argv, expected
):
    out = tmp_path / "out"
    if "plot" in argv or "compare" in argv:
        out.mkdir()  # a directory that holds no run
    before = sorted(tmp_path.rglob("*"))
    assert main([a.replace("OUT", str(out)) for a in argv]) == 2
    assert error_line(capsys) == f"mecanum-hil: error: {expected.replace('OUT', str(out))}"
    assert sorted(tmp_path.rglob("*")) == before


def test_the_command_lists_each_subcommand_module_once_in_its_order():
    import argparse

    from mecanum_hil.deploy import commands
    from mecanum_hil.deploy.cli import build_parser

    parser = build_parser()
    choices = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert list(choices.choices) == [
        "simulate", "run", "controller", "firmware-sim", "operator", "compare", "faults",
        "false-alarms", "energy", "identify", "bench", "sweep", "check", "schema", "list", "copy",
        "plot",
    ]  # fmt: skip
    handlers = [choices.choices[name].get_default("handler") for name in choices.choices]
    assert handlers == [module.run for module in commands.COMMANDS]
    assert set(commands.DRIVING) <= set(choices.choices)


@pytest.mark.parametrize(
    ("argv", "value", "expected"),
    [
        (["faults", "circle", "--seed"], "-1", "at least 0"),
        (["bench", "--kill-matrix", "--seed"], "-1", "at least 0"),
        (["bench", "--kill-matrix", "--moments"], "-1", "at least 0"),
        (["bench", "--realtime-priority"], "100", "1 to 99"),
        (["bench", "--realtime-priority"], "0", "1 to 99"),
        (["sweep", "circle-seeds", "--out", "OUT", "--workers"], "0", "at least 1"),
        (["sweep", "circle-seeds", "--out", "OUT", "--workers"], "two", "a whole number"),
    ],
)
def test_a_count_or_seed_out_of_its_range_is_refused_before_anything_runs(
    tmp_path, capsys, argv, value, expected
):
    out = str(tmp_path / "out")
    line = usage_error(capsys, [*(a.replace("OUT", out) for a in argv), value])
    option = argv[-1]
    assert line == f"mecanum-hil {argv[0]}: error: argument {option}: '{value}': {expected}"
    assert not (tmp_path / "out").exists()
