"""The files shipped with the package, by name: built-in scenarios and sweeps, and the DBC.

They are the repository's config/ folder, installed as the package ``mecanum_hil.config``. A
built-in's name is its file's stem: ``circle`` is circle.yaml, ``circle-seeds`` is
sweeps/circle-seeds.yaml. A command given a path reads that file; a bare name (no folder, no
suffix) that is no file reads the built-in.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

from mecanum_hil.mecanum.errors import ConfigError, MecanumHilError

Kind = Literal["scenario", "sweep"]
SUFFIX = ".yaml"
SWEEPS = "sweeps"
DBC = "odrive_cansimple.dbc"
IMU_DBC = "imu.dbc"
USAGE: dict[Kind, str] = {
    "scenario": "mecanum-hil run NAME --out DIR",
    "sweep": "mecanum-hil sweep NAME --out DIR",
}


@dataclass(frozen=True)
class Builtin:
    """One shipped file: its name, kind and path."""

    name: str
    kind: Kind
    path: Path

    @property
    def description(self) -> str:
        """The file's first comment line, up to its first ': ' unless it is a whole sentence."""
        first = self.path.read_text(encoding="utf-8").splitlines()[0].removeprefix("#").strip()
        if not first.endswith(".") and ": " in first:
            first = first.split(": ", 1)[0]
        return first.rstrip(",;:")


def directory() -> Path:
    """The folder of the shipped files: the package ``mecanum_hil.config`` (config/ in the
    repository)."""
    root = resources.files("mecanum_hil.config")
    if not isinstance(root, Path):  # a zipped install: the runners need files they can name
        raise MecanumHilError(f"the shipped files are not on the file system ({root})")
    return root.resolve()  # in the repository: config/, not the package's link to it


def dbc_path() -> Path:
    """The project's DBC of ODrive CAN Simple 0.6."""
    return directory() / DBC


def imu_dbc_path() -> Path:
    """The DBC of the body IMU's messages."""
    return directory() / IMU_DBC


def builtins(kind: Kind | None = None) -> list[Builtin]:
    """The shipped scenarios, then the sweeps (or those of ``kind``), sorted by name."""
    found = [Builtin(p.stem, "scenario", p) for p in sorted(directory().glob(f"*{SUFFIX}"))]
    found += [
        Builtin(p.stem, "sweep", p) for p in sorted((directory() / SWEEPS).glob(f"*{SUFFIX}"))
    ]
    return [b for b in found if kind is None or b.kind == kind]


def find(name: str) -> Builtin | None:
    """The built-in of that name, of either kind."""
    return next((b for b in builtins() if b.name == name), None)


def is_name(text: str) -> bool:
    """Whether ``text`` is a bare name rather than a path: no folder and no suffix."""
    if "/" in text or "\\" in text or text in ("", ".", ".."):
        return False
    return not Path(text).suffix


def resolve(given: str | Path, kind: Kind, base: Path | None = None) -> Path:
    """The file a command reads for ``given``: the path when it is a file (relative to ``base``,
    default the working directory), else the built-in ``kind`` of that name."""
    text = str(given)
    path = Path(text) if base is None else base / text
    if path.exists() or not is_name(text):
        return path
    builtin = find(text)
    if builtin is not None and builtin.kind == kind:
        return builtin.path
    if builtin is not None:
        usage = USAGE[builtin.kind].replace("NAME", text)
        raise ConfigError(f"{text}: a built-in {builtin.kind}, not a {kind} ({usage})")
    names = ", ".join(b.name for b in builtins(kind))
    raise ConfigError(
        f"{text}: no such file, and no built-in {kind} of that name (built-in: {names}; "
        "mecanum-hil list)"
    )
