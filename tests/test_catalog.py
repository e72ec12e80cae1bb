"""The shipped files by name: mecanum-hil list, copy, and built-in names wherever a file goes."""

import json
import tomllib

import pytest

from mecanum_hil.deploy.cli import main
from mecanum_hil.mecanum import __version__, catalog, config, protocol, sweep
from tests.conftest import CONFIG, ROOT


def test_the_shipped_files_are_config_of_the_source_tree_by_name():
    assert catalog.directory().resolve() == CONFIG.resolve()
    assert catalog.dbc_path() == protocol.DBC_PATH and protocol.DBC_PATH.is_file()
    names = {(b.kind, b.name) for b in catalog.builtins()}
    assert {("scenario", "circle"), ("scenario", "line"), ("scenario", "robot-socketcan")} <= names
    assert {("sweep", "circle-seeds"), ("sweep", "circle-gains")} <= names
    assert ("sweep", "circle-frame-loss") in names
    for builtin in catalog.builtins("scenario"):
        assert config.load(builtin.path).duration > 0, builtin.name
    for builtin in catalog.builtins("sweep"):
        assert sweep.load(builtin.path).scenario_path == (CONFIG / "circle.yaml").resolve()


def test_a_file_of_the_name_comes_before_the_builtin(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert catalog.resolve("circle", "scenario") == CONFIG / "circle.yaml"
    (tmp_path / "circle").write_text("duration: 1\n")
    assert catalog.resolve("circle", "scenario").resolve() == (tmp_path / "circle").resolve()
    # a path is a path: no built-in stands in for a missing file
    assert catalog.resolve("missing/circle", "scenario").name == "circle"
    assert catalog.resolve("circle.yaml", "scenario").name == "circle.yaml"


def names(kind=None):
    return ", ".join(b.name for b in catalog.builtins(kind))


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["check", "circel"], lambda: "circel: no such file, and no built-in scenario of that "
         f"name (built-in: {names('scenario')}; mecanum-hil list)"),
        (["run", "circle-seeds", "--out", "x"], lambda: "circle-seeds: a built-in sweep, not a "
         "scenario (mecanum-hil sweep circle-seeds --out DIR)"),
        (["sweep", "circle", "--out", "x"],
         lambda: "circle: a built-in scenario, not a sweep (mecanum-hil run circle --out DIR)"),
        (["copy", "square"], lambda: f"square: no built-in of that name ({names()}, dbc)"),
    ],
)  # fmt: skip
def test_a_name_that_is_no_builtin_is_one_line_and_exit_2(argv, expected, tmp_path, capsys):
    assert names("scenario").startswith("circle, line, robot-socketcan")
    assert main(argv) == 2
    assert capsys.readouterr().err == f"mecanum-hil: error: {expected()}\n"
    assert not (tmp_path / "x").exists()


def test_check_by_name_is_check_of_the_file(capsys):
    assert main(["check", "line"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["check", str(CONFIG / "line.yaml")]) == 0
    assert by_name == json.loads(capsys.readouterr().out)


def test_list_names_each_builtin_with_its_first_comment_line(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for builtin in catalog.builtins():
        line = next(text for text in out.splitlines() if text.split()[:1] == [builtin.name])
        assert line.endswith(builtin.description) and builtin.description, line
    assert catalog.builtins()[0].description.startswith("The paper's Simulation 1: a circle")
    assert f"files in {catalog.directory()}/" in out


def test_copy_writes_a_builtin_out_and_never_replaces_a_file_unasked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["copy", "circle"]) == 0
    assert (tmp_path / "circle.yaml").read_bytes() == (CONFIG / "circle.yaml").read_bytes()
    assert "edit it, then: mecanum-hil run circle.yaml --out DIR" in capsys.readouterr().out
    (tmp_path / "circle.yaml").write_text("edited\n")
    assert main(["copy", "circle"]) == 2
    assert "circle.yaml: exists (--force replaces it)" in capsys.readouterr().err
    assert (tmp_path / "circle.yaml").read_text() == "edited\n"
    assert main(["copy", "circle", "--force"]) == 0
    assert (tmp_path / "circle.yaml").read_bytes() == (CONFIG / "circle.yaml").read_bytes()
    assert main(["copy", "dbc", str(tmp_path / "can.dbc")]) == 0
    assert (tmp_path / "can.dbc").read_bytes() == protocol.DBC_PATH.read_bytes()


def test_a_copied_sweep_still_finds_its_builtin_scenario(tmp_path):
    assert main(["copy", "circle-gains", str(tmp_path)]) == 0
    plan = sweep.load(tmp_path / "circle-gains.yaml")
    assert plan.scenario_path == (CONFIG / "circle.yaml").resolve()
    assert len(plan.combinations) == 36


def test_the_version_is_pyprojects(capsys):
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert __version__ == project["version"]
    with pytest.raises(SystemExit) as exited:
        main(["--version"])
    assert exited.value.code == 0
    assert capsys.readouterr().out == f"mecanum-hil {project['version']}\n"
