"""``make lint`` covers every tracked Python file: ruff skips what .gitignore ignores, and an
unanchored ``runs/`` there once hid deploy/runs/ from ruff (and a new file there from git)."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.conftest import ROOT

RUFF = Path(sys.executable).with_name("ruff")

pytestmark = pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout"
)


def _lines(command: list[str]) -> set[str]:
    # Fixed commands on the repository: no shell, no input from outside.
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=True)
    return {line for line in result.stdout.splitlines() if line}


def _tracked_python() -> set[str]:
    """``git ls-files '*.py'``, with the files ``git add`` would take (a new module not committed
    yet is checked too) and without those deleted from the working tree."""
    files = _lines(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"])
    return {f for f in files if (ROOT / f).is_file()}


def test_ruff_checks_exactly_the_tracked_python_files():
    shown = _lines([str(RUFF), "check", "--show-files", "."])
    checked = {Path(p).relative_to(ROOT).as_posix() for p in shown if p.endswith(".py")}
    tracked = _tracked_python()
    assert checked == tracked, f"not checked: {tracked - checked}; not tracked: {checked - tracked}"


def test_ruff_format_finds_its_files_as_ruff_check_does():
    # `ruff format` has no --show-files: it resolves files as `ruff check` does unless the
    # configuration excludes some from one of them only.
    ruff = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["ruff"]
    for section in ("format", "lint"):
        assert "exclude" not in ruff.get(section, {}), f"[tool.ruff.{section}] exclude"


def test_no_tracked_file_is_matched_by_an_ignore_pattern():
    ignored = _lines(["git", "ls-files", "--cached", "--ignored", "--exclude-standard"])
    assert not ignored, f"tracked but ignored (a new file beside them would be too): {ignored}"
