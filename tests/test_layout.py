"""One installed package, ``mecanum_hil``: the repository's folders are its subpackages, and no
code imports them by their bare folder names (a module loaded twice, under two names, would hold
two copies of its state)."""

import ast
import subprocess
from pathlib import Path

import pytest

from tests.conftest import ROOT

FOLDERS = ("controller", "deploy", "firmware_sim", "mecanum", "config")


def _python_files() -> list[Path]:
    if not (ROOT / ".git").exists():
        return sorted(p for p in ROOT.rglob("*.py") if ".venv" not in p.parts)
    listed = subprocess.run(
        ["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [ROOT / name for name in listed if (ROOT / name).is_file()]


def _imported(tree: ast.AST) -> list[tuple[int, str]]:
    names: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append((node.lineno, node.module))
    return names


def test_no_code_imports_the_folders_by_their_bare_names():
    bare = [
        f"{path.relative_to(ROOT)}:{line}: {name}"
        for path in _python_files()
        for line, name in _imported(ast.parse(path.read_text(), str(path)))
        if name.split(".")[0] in FOLDERS
    ]
    assert not bare, "import mecanum_hil.<folder> instead:\n" + "\n".join(bare)


@pytest.mark.parametrize("folder", FOLDERS)
def test_each_folder_is_linked_into_the_package(folder):
    link = ROOT / "mecanum_hil" / folder
    assert link.is_symlink() and link.resolve() == (ROOT / folder).resolve()


def test_the_package_is_the_repository_s_folders():
    import mecanum_hil.controller.node as node
    import mecanum_hil.firmware_sim.node as drives

    assert Path(node.__file__).resolve() == ROOT / "controller" / "node.py"
    assert Path(drives.__file__).resolve() == ROOT / "firmware_sim" / "node.py"
