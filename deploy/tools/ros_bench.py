"""``--ros`` in ``mecanum-hil bench``: the real-time loop's lateness and each process's CPU per
period at each rate, without ``--ros``, with it, and with it beside a ROS 2 reader that stopped
reading (a process subscribed to odom with a reliable QoS that never spins), side by side in
one run. The runs have a ROS_DOMAIN_ID of their own, discovery on localhost only.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mecanum_hil.mecanum import config

DOMAIN = 97
"""The bench's ROS_DOMAIN_ID (the tests take 10-99 by process: one of those, rarely at once)."""
VARIANTS = ("without", "ros", "ros_stalled_reader")
STALL_WAIT = 30.0
"""How long the stalled reader's run waits for it to be matched [s] (ros.wait_for_subscriber)."""


@contextlib.contextmanager
def ros_environment() -> Iterator[None]:
    """The bench's own domain, discovery on localhost only, for the runs started inside."""
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def stalled_reader(namespace: str, ready: Any) -> None:
    """A ROS 2 process that subscribes to odom (reliable, depth 100) and never spins."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node("stalled_reader")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    topic = f"{namespace.rstrip('/')}/odom"
    node.create_subscription(Odometry, topic, lambda message: None, qos)
    ready.set()
    while True:  # until the bench ends it: never reading
        time.sleep(1.0)


@contextlib.contextmanager
def stalled(namespace: str) -> Iterator[int]:
    """A :func:`stalled_reader` process for the runs inside; yields its pid."""
    context = multiprocessing.get_context("spawn")
    ready = context.Event()
    process = context.Process(target=stalled_reader, args=(namespace, ready), daemon=True)
    process.start()
    try:
        ready.wait(STALL_WAIT)
        yield process.pid or 0
    finally:
        process.kill()
        process.join(timeout=5)


def _with_ros(scenario: config.Scenario, wait: float) -> config.Scenario:
    from mecanum_hil.deploy.ros import with_drive_reports

    return config.override(with_drive_reports(scenario), {"ros.wait_for_subscriber": wait}, "bench")


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    cpu = summary.get("cpu") or {}
    ros = summary.get("ros") or {}
    return {
        "jitter_ms": summary.get("jitter_ms"),
        "deadline_misses": summary.get("deadline_misses"),
        "stop_reason": summary.get("stop_reason"),
        "cpu_us_per_period": {
            role: (figure or {}).get("us_per_period")
            for role, figure in cpu.items()
            if isinstance(figure, dict)
        },
        "ros_dropped": ros.get("dropped"),
        "published_odom": (ros.get("published") or {}).get("odom"),
    }


def bench_ros(
    scenario: config.Scenario,
    rates: list[float],
    duration: float,
    priority: int | None = None,
    repeats: int = 1,
) -> dict[str, Any]:
    """The three variants at each of ``rates`` [Hz], ``duration`` [s] each, ``repeats`` times
    in turn (the host's stalls come and go: one pair of runs tells them apart from the reader
    poorly); each variant's figures are its median run's by p99, ``p99_runs`` every run's p99,
    ``p99_ratio`` the stalled reader's median p99 over the median of the runs without --ros."""
    from mecanum_hil.deploy.ros import missing
    from mecanum_hil.deploy.tools.bench import _at_rate, machine_load

    absent = missing()
    if absent:
        return {"skipped": f"ROS 2's wheels are not installed ({', '.join(absent)})"}
    results: dict[str, Any] = {
        "duration": duration,
        "repeats": repeats,
        "machine_before": machine_load(),
    }
    with ros_environment(), tempfile.TemporaryDirectory(prefix="mecanum-ros-bench-") as tmp:
        for rate in rates:
            at_rate = _at_rate(scenario, rate, duration, priority)
            runs: dict[str, list[dict[str, Any]]] = {variant: [] for variant in VARIANTS}
            for n in range(repeats):
                for variant, figures in _variants(at_rate, Path(tmp) / f"{rate:g}-{n}").items():
                    runs[variant].append(figures)
            results[f"{rate:g}"] = _row(runs)
    results["machine_after"] = machine_load()
    return results


def _variants(at_rate: config.Scenario, out: Path) -> dict[str, dict[str, Any]]:
    """One run of each variant, in VARIANTS' order, their directories under ``out``."""
    from mecanum_hil.deploy.tools.bench import realtime_run

    figures = {"without": _figures(realtime_run(at_rate, out / "without"))}
    figures["ros"] = _figures(realtime_run(_with_ros(at_rate, 0.0), out / "ros", ros=True))
    with stalled(at_rate.ros.namespace) as pid:
        reader = {pid}
        figures["ros_stalled_reader"] = _figures(
            realtime_run(
                _with_ros(at_rate, STALL_WAIT),
                out / "stalled",
                exclude=functools.partial(set, reader),
                ros=True,
            )
        )
    return figures


def _p99(figures: dict[str, Any]) -> float | None:
    p99 = (figures["jitter_ms"] or {}).get("p99")
    return None if p99 is None else float(p99)


def _row(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """A rate's row: each variant's median run, every run's p99, the ratio of the medians."""
    row: dict[str, Any] = {}
    p99s: dict[str, list[float]] = {}
    for variant, figures in runs.items():
        ranked = sorted((p, n) for n, f in enumerate(figures) if (p := _p99(f)) is not None)
        p99s[variant] = [p for p, _ in ranked]
        order = [figures[n] for _, n in ranked] or figures
        row[variant] = order[(len(order) - 1) // 2]
    row["p99_runs"] = p99s
    base, reader = p99s["without"], p99s["ros_stalled_reader"]
    row["p99_ratio"] = (
        statistics.median(reader) / statistics.median(base) if base and reader else None
    )
    return row


def format_ros(results: dict[str, Any]) -> list[str]:
    """The ROS figures' lines of bench's table."""
    if "skipped" in results:
        return [f"ros: skipped: {results['skipped']}"]
    lines = [
        f"ros (real time, {results['duration']:g} s each; lateness ms p50 p99, misses; CPU us "
        "per period: controller, drives, ros; the stalled reader's p99 over the run without)"
    ]
    for rate, row in results.items():
        if not isinstance(row, dict) or "without" not in row:
            continue
        for variant in VARIANTS:
            v = row[variant]
            j = v["jitter_ms"] or {}
            cpu = v["cpu_us_per_period"]
            cells = ", ".join(
                "-" if cpu.get(role) is None else f"{cpu[role]:.0f}"
                for role in ("controller", "drives", "ros")
            )
            lines.append(
                f"  {rate:>4} Hz  {variant:<19} {j.get('p50', float('nan')):6.3f} "
                f"{j.get('p99', float('nan')):6.3f}  {v['deadline_misses']!s:>4}  cpu {cells}"
                + ("" if not v["ros_dropped"] else f"  dropped {v['ros_dropped']}")
            )
        ratio = row["p99_ratio"]
        text = f"  {rate:>4} Hz  p99 ratio {'-' if ratio is None else f'{ratio:.2f}'}"
        if results.get("repeats", 1) > 1:
            text += (
                " (medians of "
                + ", ".join(
                    f"{variant} {' '.join(f'{p:.3f}' for p in row['p99_runs'][variant])}"
                    for variant in VARIANTS
                )
                + ")"
            )
        lines.append(text)
    return lines
