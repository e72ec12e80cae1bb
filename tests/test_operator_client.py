"""``mecanum-hil operator`` starts as fast as the interpreter: the command line's parsers, and the
operator's client, import none of the stack's heavy parts (the config schema's pydantic, numpy,
sympy, scipy, python-can, cantools, the controller)."""

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT

HEAVY = ("pydantic", "numpy", "sympy", "scipy", "can", "cantools", "mecanum_hil.controller")
IMPORTED = re.compile(r"^import time:\s+\d+ \|\s+\d+ \|\s*(\S+)$")


def imported_modules(importtime: str) -> list[str]:
    """The modules ``python -X importtime`` reported importing, by their full names."""
    return [m.group(1) for line in importtime.splitlines() if (m := IMPORTED.match(line))]


def heavy(module: str) -> bool:
    return any(module == name or module.startswith(name + ".") for name in HEAVY)


def other_lines(stderr: str) -> list[str]:
    """The command's own lines on stderr, without -X importtime's."""
    return [line for line in stderr.splitlines() if not line.startswith("import time:")]


def run_with_importtime(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "mecanum_hil", *argv],
        capture_output=True, text=True, cwd=ROOT, timeout=120, check=False,
    )  # fmt: skip


def test_the_operator_client_imports_no_heavy_module():
    # Nothing listens on port 1: the connection is refused, one line, exit 2.
    done = run_with_importtime(["operator", "--connect", "tcp://127.0.0.1:1", "status"])
    assert done.returncode == 2, done.stderr
    assert other_lines(done.stderr) == [
        "mecanum-hil: error: cannot reach the operator channel at tcp://127.0.0.1:1: "
        "Connection refused"
    ]
    modules = imported_modules(done.stderr)
    assert "mecanum_hil.deploy.operator" in modules  # the report is there to be read
    assert [m for m in modules if heavy(m)] == []


@pytest.mark.parametrize("command", ["run", "operator"])
def test_a_subcommand_s_help_imports_no_heavy_module(command):
    done = run_with_importtime([command, "--help"])
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: mecanum-hil {command} ")
    modules = imported_modules(done.stderr)
    assert "mecanum_hil.deploy.cli" in modules
    assert [m for m in modules if heavy(m)] == []
