"""Scenario validation: every bad file exits 2 with one line naming the key."""

import os
import re
import subprocess
import sys

import pytest
import yaml

from mecanum_hil.deploy.cli import main
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError
from tests.conftest import CONFIG, ROOT, scenario_data


def write(tmp_path, data, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return path


def mutate(path_keys, value):
    data = scenario_data()
    node = data
    for key in path_keys[:-1]:
        node = node[key]
    node[path_keys[-1]] = value
    return data


BAD = [
    ("unknown key", {**scenario_data(), "durration": 3.0}, "durration: unknown key"),
    (
        "misspelled required key",
        {**{k: v for k, v in scenario_data().items() if k != "duration"}, "duraton": 40.0},
        "duraton: unknown key (did you mean duration?); duration: required key is missing",
    ),
    (
        "misspelled required key of a section",
        {
            **scenario_data(),
            "robot": {
                **{k: v for k, v in scenario_data()["robot"].items() if k != "wheel_radius"},
                "wheel_radus": 0.05,
            },
        },
        "robot.wheel_radus: unknown key (did you mean wheel_radius?); "
        "robot.wheel_radius: required key is missing",
    ),
    (
        "misspelled optional key",
        {**{k: v for k, v in scenario_data().items() if k != "settle_time"}, "settle_tme": 1.0},
        "settle_tme: unknown key (did you mean settle_time?)",
    ),
    (
        "negative radius",
        mutate(["trajectory", "position", "radius"], -8.0),
        "trajectory.position.radius = -8.0",
    ),
    ("sigma = 2", mutate(["sigma", "initial"], 2), "sigma.initial = 2"),
    ("decreasing switches", mutate(["sigma", "switches"], [[10.0, 1], [5.0, 0]]), "sigma.switches"),
    ("nan gain", mutate(["gains", "orientation"], float("nan")), "gains.orientation = nan"),
    ("zero wheel radius", mutate(["robot", "wheel_radius"], 0.0), "robot.wheel_radius = 0.0"),
    ("string for a number", mutate(["duration"], "60"), "duration = '60'"),
    ("empty file", "", "the file is empty"),
    (
        "sigma switch value",
        mutate(["sigma", "switches"], [[10.0, 0.5]]),
        "sigma.switches[0][1] = 0.5",
    ),
    (
        "missing section",
        {k: v for k, v in scenario_data().items() if k != "gains"},
        "gains: required key is missing",
    ),
    (
        "unknown trajectory",
        mutate(["trajectory", "position", "type"], "spiral"),
        "trajectory.position",
    ),
    (
        "duplicate node",
        mutate(["robot", "node_ids"], {"fl": 1, "fr": 1, "rr": 2, "rl": 3}),
        "robot.node_ids",
    ),
    (
        "settle after end",
        mutate(["settle_time"], 100.0),
        "settle_time 100.0 must be below duration 40.0",
    ),
    (
        "switch after end",
        mutate(["sigma", "switches"], [[50.0, 1]]),
        "sigma.switches: switch at 50.0 s is after duration 40.0",
    ),
    (
        "no hysteresis",
        {**scenario_data(), "supervisor": {"min_sagittal_speed": 0.1}},
        "supervisor: fallback_sagittal_speed must be below min_sagittal_speed",
    ),
    (
        "open operator",
        {**scenario_data(), "operator": {"host": "0.0.0.0"}},
        "operator: host 0.0.0.0 is not loopback: a token is required",
    ),
    (
        "operator idle timeout of zero",
        {**scenario_data(), "operator": {"idle_timeout": 0.0}},
        "operator.idle_timeout = 0.0: Input should be greater than 0",
    ),
    (
        "drop rate above 1",
        {**scenario_data(), "faults": {"drop_rate": 1.5}},
        "faults.drop_rate = 1.5: Input should be less than or equal to 1",
    ),
    ("not yaml", "duration: [1, 2\n", "not valid YAML at line"),
    ("duplicate key", "duration: 1\nduration: 2\n", "duplicate key 'duration' at line 2"),
    (
        "infinite gain",
        mutate(["gains", "position_p"], [float("inf"), 1.0]),
        "gains.position_p[0] = inf",
    ),
    ("unstable gain", mutate(["gains", "position_d"], [-1.0, 1.0]), "gains.position_d"),
]


@pytest.mark.parametrize(("label", "data", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_exits_2_with_one_line_naming_the_key(tmp_path, capsys, label, data, expected):
    path = write(tmp_path, data)
    out = tmp_path / "out"
    code = main(["simulate", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("mecanum-hil: error: bad.yaml: ")
    assert expected in lines[0]
    assert not out.exists()


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        config.load(tmp_path / "nope.yaml")


def _binary(path):
    path.write_bytes(b"\xff\xfe\x00")
    return path, r"not UTF-8 text \(byte 0xff at offset 0\)"


def _directory(path):
    path.mkdir()
    return path, "is a directory, not a scenario file"


def _huge(path):
    with path.open("wb") as handle:
        handle.truncate(100 * 1024 * 1024)  # sparse: 100 MB that take no disk
    return path, r"104857600 bytes is too large for a scenario file \(at most 1048576\)"


def _nul(path):
    path.write_bytes(b"duration: 1\n\x00\n")
    return path, r"not a text file \(it holds NUL bytes\)"


def _unreadable(path):
    if os.geteuid() == 0:
        pytest.skip("root reads files whatever their mode")
    path.write_text("duration: 1\n")
    path.chmod(0)
    return path, "cannot read: Permission denied"


@pytest.mark.parametrize("make", [_binary, _directory, _huge, _nul, _unreadable])
def test_a_file_that_is_no_scenario_exits_2_naming_the_file(tmp_path, capsys, make):
    path, expected = make(tmp_path / "bad.yaml")
    code = main(["run", str(path), "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"mecanum-hil: error: {path}: ")
    assert re.search(expected, lines[0]), lines[0]
    assert not (tmp_path / "out").exists()


def test_shipped_scenarios_validate():
    for name in ("circle.yaml", "line.yaml"):
        scenario = config.load(CONFIG / name)
        assert scenario.gains.orientation == 0.75 and scenario.gains.transversal == 0.65
        assert scenario.noise is not None and scenario.noise.q == 0.4 and scenario.noise.k == 0.1


@pytest.mark.parametrize(
    ("rate_hz", "largest", "expected"),
    [(100, 0.002, 0.002), (200, 0.002, 0.005 / 3), (500, 0.002, 0.002), (30, 0.004, 1 / 270)],
)
def test_the_physics_step_divides_the_control_period(rate_hz, largest, expected):
    scenario = config.validate(
        scenario_data(controller={"rate_hz": rate_hz}, drive={"physics_step": largest})
    )
    assert scenario.physics_step == pytest.approx(expected, rel=1e-12)
    assert scenario.period / scenario.physics_step == pytest.approx(
        round(scenario.period / scenario.physics_step), abs=1e-9
    )


def test_console_script_reports_without_traceback(tmp_path):
    path = write(tmp_path, mutate(["robot", "wheel_radius"], -1.0))
    result = subprocess.run(
        [sys.executable, "-m", "mecanum_hil", "check", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "robot.wheel_radius = -1.0" in result.stderr


def test_debug_flag_shows_the_traceback_and_exits_2_as_without_it(tmp_path, capsys, debug_logging):
    path = write(tmp_path, mutate(["robot", "wheel_radius"], -1.0))
    assert main(["--debug", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert "mecanum.errors.ConfigError: bad.yaml: robot.wheel_radius = -1.0" in err
    assert err.splitlines()[-1].startswith("mecanum-hil: error: bad.yaml: robot.wheel_radius")


def test_shortened_cuts_the_run_as_every_short_run_of_the_stack_does():
    data = scenario_data(settle_time=10.0, sigma={"initial": 0, "switches": [[5.0, 1], [20.0, 0]]})
    scenario = config.validate(data)
    short = config.shortened(scenario, 12.0)
    assert (short.duration, short.settle_time) == (12.0, 6.0)  # settle_time at most half
    assert short.sigma.switches == [(5.0, 1)]  # the switch at 20 s is after the end
    assert short.model_dump(exclude={"duration", "settle_time", "sigma"}) == scenario.model_dump(
        exclude={"duration", "settle_time", "sigma"}
    )
    assert config.shortened(scenario, 40.0).settle_time == 10.0  # the whole run: unchanged
    assert config.shortened(scenario, 60.0, longer=True).duration == 60.0  # the bench's runs


@pytest.mark.parametrize(
    ("seconds", "expected"),
    [
        (0.0, "0 s: a run lasts more than 0 s"),
        (-5.0, "-5 s: a run lasts more than 0 s"),
        (float("nan"), "nan s: a run lasts more than 0 s"),
        (41.0, r"41 s is longer than the scenario \(40 s\)"),
    ],
)
def test_shortened_refuses_what_is_no_shorter_run(seconds, expected):
    with pytest.raises(ConfigError, match=expected):
        config.shortened(config.validate(scenario_data()), seconds)


def test_override_edits_by_dotted_key_and_validates_as_a_file_is():
    scenario = config.validate(scenario_data(noise=None))
    edited = config.override(
        scenario, {"controller.rate_hz": 200.0, "noise": {"q": 0.0, "k": 1.0}, "noise.seed": 7}
    )
    assert (edited.controller.rate_hz, edited.noise.seed) == (200.0, 7)
    assert edited.model_dump(exclude={"controller", "noise"}) == scenario.model_dump(
        exclude={"controller", "noise"}
    )
    assert edited.controller.model_dump(exclude={"rate_hz"}) == scenario.controller.model_dump(
        exclude={"rate_hz"}
    )
    assert scenario.controller.rate_hz != 200.0 and scenario.noise is None  # not edited
    with pytest.raises(ConfigError, match=r"^bench: robot.wheel_radius = -1.0"):
        config.override(scenario, {"robot.wheel_radius": -1.0}, "bench")


def test_the_scenario_reference_page_matches_the_schema():
    from docs import readme
    from mecanum_hil.mecanum.reference import markdown_reference

    assert readme.holder("reference") == ROOT / "docs" / "scenario-reference.md"
    assert readme.read("reference") == markdown_reference(), "regenerate with: make reference"
