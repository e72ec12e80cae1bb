"""The machine-bound figures of docs/speed.md and docs/guest.md, as the commands print them.

Blocks ``bench`` (``mecanum-hil bench --config config/line.yaml``: the control step, the node's
period, lockstep's speed, real time at 100 to 1000 Hz with the host's floor and each process's
CPU per period, ``--ros`` beside it, the bus budget, the campaigns), ``bench-ros`` (its --ros
lines, for docs/ros2.md), ``kill-matrix`` (``bench --kill-matrix`` on config/line.yaml cut to
8 s with the real-time tests' safety bounds, docs/faults.md), ``bench-stress`` (``bench
--stress --stress-duration 15``) and ``guest-run`` (what the last ``make guest`` left in
runs/guest/: the boot, each test's time, the start-up figure) and ``first-frame`` (the same
start-up on the host, docs/figures/first_frame.py). Their figures are this machine's
at the load it had: the block's first line says when, and the tables give the load.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable
from pathlib import Path
from typing import Any

from docs.blocks import Block

ROOT = Path(__file__).resolve().parents[2]
LINE = ROOT / "config" / "line.yaml"
GUEST = ROOT / "runs" / "guest"
FIRST_FRAME_RUNS = 5
STRESS_SECONDS = 15.0
"""Each stressed run's length [s]: four runs and their floors in about three minutes."""


def _text(table: str) -> str:
    return f"```text\n{table}\n```\n"


_MEASURED: dict[str, Any] = {}
"""The full bench's results once run: ``bench-ros`` takes its --ros figures from them."""


def _bench(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    from mecanum_hil.deploy.tools.bench import format_table, run_bench
    from mecanum_hil.mecanum import config

    results = run_bench(config.load(LINE), False, lambda text: None, None)
    _MEASURED["bench"] = results
    return _text(format_table(results)), []


def _ros(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    from mecanum_hil.deploy.tools.bench import machine_load
    from mecanum_hil.deploy.tools.ros_bench import bench_ros, format_ros
    from mecanum_hil.mecanum import config

    if "bench" in _MEASURED:  # the same runs, not a second set beside them
        ros = _MEASURED["bench"]["ros"]
    else:
        ros = bench_ros(config.load(LINE), [100.0, 500.0], 20.0, None)
    if "skipped" in ros:
        raise RuntimeError(ros["skipped"])
    load = machine_load() if "machine_before" not in ros else ros["machine_before"]
    lines = [*format_ros(ros), f"machine: {load['cpus']} CPUs, load {load['loadavg_1m']:.2f}"]
    return _text("\n".join(lines)), []


def _stress(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    from mecanum_hil.deploy.tools.bench import bench_stress, format_stress, machine_load
    from mecanum_hil.mecanum import config

    before = machine_load()
    results = bench_stress(config.load(LINE), STRESS_SECONDS, None)
    load = f"load {before['loadavg_1m']:.2f} before the stressors"
    return _text(f"{format_stress(results)}\nmachine: {before['cpus']} CPUs, {load}"), []


def guest_table(folder: Path) -> str:
    """The guest suite's boot, its tests' times and its start-up figure, from ``folder``
    (runs/guest/ after ``make guest``)."""
    suite = ElementTree.parse(folder / "junit.xml").getroot()  # noqa: S314 (our own suite's)
    cases = sorted(suite.iter("testcase"), key=lambda c: -float(c.get("time", 0)))
    failed = sum(1 for c in cases if c.find("failure") is not None or c.find("error") is not None)
    total = sum(float(c.get("time", 0)) for c in cases)
    lines = [
        "| figure | measured |",
        "|---|---|",
        f"| the guest's boot (its kernel's clock when the suite began) | {_boot(folder)} |",
        f"| the suite | {len(cases) - failed} of {len(cases)} passed in {total:.0f} s |",
    ]
    for case in cases:
        lines.append(f"| `{case.get('name')}` | {float(case.get('time', 0)):.0f} s |")
    figures = json.loads((folder / "figures.json").read_text())
    for name, value in sorted(figures.items()):
        shown = f"{value:.2f} s" if isinstance(value, float) else str(value)
        lines.append(f"| {name.replace('_', ' ')} | {shown} |")
    return "\n".join(lines) + "\n"


def _boot(folder: Path) -> str:
    """The guest's boot, as tests/guest/inside.sh wrote it first (the kernel's clock)."""
    log = (folder / "guest.log").read_text(errors="replace")
    found = re.search(r"booted in ([\d.]+) s", log)
    return f"{float(found.group(1)):.1f} s" if found else "not in guest.log"


def _guest(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    missing = [n for n in ("junit.xml", "figures.json", "guest.log") if not (GUEST / n).exists()]
    if missing:
        raise RuntimeError(f"runs/guest/ has no {', '.join(missing)}: run make guest first")
    return guest_table(GUEST), []


def _first_frame(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    import statistics
    import tempfile

    from docs.figures.first_frame import first_frame
    from mecanum_hil.deploy.tools.bench import machine_load

    before = machine_load()
    seconds = []
    for _ in range(FIRST_FRAME_RUNS):
        with tempfile.TemporaryDirectory() as where:
            seconds.append(first_frame(Path(where)))
    return (
        "| where | command to first frame: median (min to max) [s] | load before |\n|---|---|---|\n"
        f"| the host, {FIRST_FRAME_RUNS} runs | {statistics.median(seconds):.2f} "
        f"({min(seconds):.2f} to {max(seconds):.2f}) | {before['loadavg_1m']:.2f} |\n"
    ), []


def _kill_matrix(workers: int, figures: Path | None) -> tuple[str, list[str]]:
    from mecanum_hil.deploy.tools.bench import machine_load
    from mecanum_hil.deploy.tools.kill_matrix import format_matrix, kill_matrix
    from mecanum_hil.mecanum import config
    from tests.conftest import LOADED_MACHINE

    bounds = {f"{section}.{key}": value for section, keys in LOADED_MACHINE.items()
              for key, value in keys.items()}  # fmt: skip
    scenario = config.override(config.shortened(config.load(LINE), 8.0), bounds, "kill matrix")
    before = machine_load()
    table = format_matrix(kill_matrix(scenario, seed=1, moments=1))
    load = f"machine: {before['cpus']} CPUs, load {before['loadavg_1m']:.2f} before"
    return f"{table}\n\n{load}\n", []


def _measured(
    name: str, summary: str, run: Callable[[int, Path | None], tuple[str, list[str]]]
) -> Block:
    return Block(name, summary, campaign=run, cheap=False, machine_bound=True)


BLOCKS = [
    _measured("bench", "mecanum-hil bench on config/line.yaml", _bench),
    _measured("bench-ros", "bench's --ros figures (the full bench's, or bench --ros alone)", _ros),
    _measured("bench-stress", "mecanum-hil bench --stress, 15 s runs", _stress),
    _measured(
        "kill-matrix", "bench --kill-matrix on config/line.yaml cut to 8 s, seed 1", _kill_matrix
    ),
    _measured("guest-run", "the last make guest's times, from runs/guest/", _guest),
    _measured("first-frame", "the command to its first frame on the host's bus", _first_frame),
]
