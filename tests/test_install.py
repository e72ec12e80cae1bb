"""The package as a user installs it: the sdist and the wheel built from it, the wheel installed
(not editable) in a fresh venv outside the tree, and the command run from an empty folder."""

import email
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from pathlib import Path

import yaml

from tests.conftest import CONFIG, ROOT

PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
NAME = f"mecanum_hil-{PROJECT['version']}"
OUTPUTS = {".git", ".venv", "runs", "build", "dist"}
"""What the tree's own commands write at its top, not sources."""
SHIPPED = sorted(p.relative_to(CONFIG).as_posix() for p in CONFIG.rglob("*.yaml"))
SHIPPED.append("odrive_cansimple.dbc")
"""The files of config/ the package carries (beside config/__init__.py)."""


def _source(target: Path) -> Path:
    """A copy of the working tree (building writes its egg-info beside the sources)."""

    def ignore(folder: str, names: list[str]) -> set[str]:
        top = OUTPUTS if Path(folder) == ROOT else set()
        return {n for n in names if n in top or n.endswith((".egg-info", "_cache", "__pycache__"))}

    shutil.copytree(ROOT, target, ignore=ignore)
    return target


def _run(command: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    # Our own interpreter and the venv this test made, arguments built here: no shell.
    environment = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    result = subprocess.run(
        command, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=environment
    )
    assert result.returncode == 0, f"{command}: {result.returncode}\n{result.stdout}{result.stderr}"
    return result


def test_the_wheel_installed_in_a_fresh_venv_runs_from_an_empty_folder(tmp_path):
    source, dist = _source(tmp_path / "source"), tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--outdir", str(dist), str(source)], tmp_path)
    # build makes the wheel from the sdist: what the sdist lacks, the wheel lacks too
    with tarfile.open(dist / f"{NAME}.tar.gz") as sdist:
        members = {m.removeprefix(f"{NAME}/") for m in sdist.getnames()}
    assert {"LICENSE", "README.md", "pyproject.toml"} <= members
    assert {f"mecanum_hil/config/{name}" for name in SHIPPED} <= members
    wheel = dist / f"{NAME}-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        for name in SHIPPED:
            assert archive.read(f"mecanum_hil/config/{name}") == (CONFIG / name).read_bytes(), name
        entry_points = archive.read(f"{NAME}.dist-info/entry_points.txt").decode()
        metadata = email.message_from_bytes(archive.read(f"{NAME}.dist-info/METADATA"))
        licence = archive.read(f"{NAME}.dist-info/licenses/LICENSE")
    assert licence == (ROOT / "LICENSE").read_bytes()
    assert metadata["License-Expression"] == "MIT"
    assert metadata["Requires-Python"] == PROJECT["requires-python"]
    assert "Programming Language :: Python :: 3.11" in metadata.get_all("Classifier")
    assert metadata.get_payload() == (ROOT / "README.md").read_text(encoding="utf-8")
    # One top-level name: the package (beside its metadata)
    assert {n.split("/")[0] for n in names} == {"mecanum_hil", f"{NAME}.dist-info"}
    sources = {
        f"mecanum_hil/{p.relative_to(ROOT).as_posix()}"
        for top in ("mecanum", "controller", "firmware_sim", "deploy", "config")
        for p in (ROOT / top).rglob("*.py")
    }
    assert "mecanum-datagram = mecanum_hil.deploy.bus.datagram:" in entry_points
    assert "mecanum-slcan = mecanum_hil.deploy.slcan.host:" in entry_points
    assert sources <= names, f"not in the wheel (pyproject's packages): {sorted(sources - names)}"

    venv, here = tmp_path / "venv", tmp_path / "empty"
    here.mkdir()
    # pip from this venv installs into the new one (--python): no pip of its own to set up there
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    python, command = venv / "bin" / "python", str(venv / "bin" / "mecanum-hil")
    pip = [sys.executable, "-m", "pip", "--python", str(python)]
    # --no-compile: the byte code of numpy, scipy and sympy would double the install's time
    _run([*pip, "install", "--quiet", "--no-compile", str(wheel)], here)
    assert "No broken requirements found" in _run([*pip, "check"], here).stdout
    code = "import mecanum_hil.mecanum.catalog as c; print(c.__file__); print(c.directory())"
    where = _run([str(python), "-c", code], here).stdout.split()
    assert all(Path(w).is_relative_to(venv / "lib") for w in where), where
    assert Path(where[1], "circle.yaml").read_bytes() == (CONFIG / "circle.yaml").read_bytes()

    assert _run([command, "--version"], here).stdout == f"mecanum-hil {PROJECT['version']}\n"
    checked = _run([command, "check", "circle", "--get", "duration"], here).stdout
    assert checked == f"{yaml.safe_load((CONFIG / 'circle.yaml').read_text())['duration']}\n"

    _run([command, "copy", "circle", "short.yaml"], here)
    data = yaml.safe_load((here / "short.yaml").read_text())
    data.update(duration=2.0, settle_time=1.0)
    data["sigma"]["switches"] = []
    (here / "short.yaml").write_text(yaml.safe_dump(data))
    run = [command, "run", "short.yaml", "--out", "run", "--no-noise", "--operator-port", "0"]
    assert "lockstep: 2.00 s simulated" in _run(run, here).stdout
    summary = json.loads((here / "run" / "summary.json").read_text())
    assert summary["ended_by"] == "completed" and summary["all_idle"] is True
    log = (here / "run" / "can.log").read_text()
    for node in range(4):  # Set_Axis_State IDLE to every drive, on the wire
        assert re.search(rf" {node << 5 | 0x07:03X}#01000000(00000000)? T$", log, re.M), node

    usage = _run([command, "firmware-sim", "--help"], here).stdout
    assert usage.startswith("usage: mecanum-hil firmware-sim") and "--slcan-server" in usage
    assert sorted(p.name for p in here.iterdir()) == ["run", "short.yaml"]
    shutil.rmtree(venv)  # 1 GB (rerun's viewer, pyarrow): pytest keeps its last three tmp trees
