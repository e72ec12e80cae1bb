"""``mecanum-hil faults``: the standard fault table of a scenario, each fault alone, in lockstep:
the bus's and the nodes' faults, then those of the simulated drives and robot."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mecanum_hil.mecanum import config

FAULT_CASES: dict[str, dict[str, object]] = {
    "none": {},
    "drop 5 %": {"drop_rate": 0.05},
    "drop 10 %": {"drop_rate": 0.10},
    "drop 20 %": {"drop_rate": 0.20},
    "drop 30 %": {"drop_rate": 0.30},
    "burst 0.2 s every 10 s": {"burst": {"every": 10.0, "length": 0.2}},
    "burst 0.05 s every 5 s": {"burst": {"every": 5.0, "length": 0.05}},
    "delay 4 ms": {"delay": 0.004},
    "duplicates 1 %": {"duplicate_rate": 0.01},
    "reorder 5 %": {"reorder_rate": 0.05},
    "corruption 1 %": {"corrupt_rate": 0.01},
    "send errors 1 %": {"send_error_rate": 0.01},
    "send errors 20 %": {"send_error_rate": 0.2},
    "firmware stops at 25 s": {"firmware_stop_at": 25.0},
    "controller stops at 40 s": {"controller_stop_at": 40.0},
    "stall to the drives 0.3 s at 25 s (past the watchdog)": {
        "burst": {"every": 25.0, "length": 0.3},
        "direction": "to_drives",
        "until": 25.5,
    },
    "drive rr reboots at 25 s": {"reboot": {"node": "rr", "at": 25.0}},
}
"""The standard fault table: each case alone, on the scenario's path, in lockstep (a reboot's
node given as its wheel: the scenario's robot.node_ids says which node that is)."""


def simulated_cases(
    scenario: config.Scenario, at: float | None = None
) -> dict[str, dict[str, object]]:
    """The faults the simulated drives and robot carry (firmware_sim/faults.py), placed on the
    scenario: from ``at`` [s] on (default: half its duration, 10 s at most), the patch where
    its reference is then; the patch and the push only on the dynamic plant (they act on
    forces)."""
    from mecanum_hil.controller.trajectories import Reference

    if at is None:
        at = min(10.0, scenario.duration / 2)
    robot = scenario.robot
    node = next(n for n in range(10, 64) if n not in robot.node_ids.values())
    cases: dict[str, dict[str, object]] = {
        f"fr encoder position frozen at {at:g} s": {
            "encoder_freeze": {"wheel": "fr", "at": at, "what": "position"}
        },
        f"fr encoder frame frozen at {at:g} s": {
            "encoder_freeze": {"wheel": "fr", "at": at, "what": "frame"}
        },
        "fr motor reversed on the robot": {"plant": {"reversed_wheel": "fr"}},
        "wheel radius 10 % larger on the robot": {
            "plant": {"wheel_radius": 1.1 * robot.wheel_radius}
        },
        f"foreign device: node {node}'s heartbeats at 200 Hz": {
            "foreign": {"node": node, "rate": 200.0}
        },
    }
    if scenario.plant.model == "dynamic":
        sample = Reference(scenario.trajectory)(at)
        center = [float(sample.x[0]), float(sample.y[0])]
        cases[f"low-friction patch (mu 0.05, 1 m) on the path at {at:g} s"] = {
            "patch": {"center": center, "radius": 1.0, "friction_coefficient": 0.05}
        }
        cases[f"push 100 N for 0.3 s at {at:g} s"] = {
            "push": {"at": at, "force": [100.0, 0.0], "duration": 0.3}
        }
    return cases


def fault_table(
    scenario: config.Scenario, seed: int = 3, cases: dict[str, dict[str, object]] | None = None
) -> list[dict[str, object]]:
    """Run each case in lockstep (no outputs, noise off); one row of figures per case."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    rows = []
    if cases is None:
        cases = {**FAULT_CASES, **simulated_cases(scenario)}
    for name, faults in cases.items():
        injected: dict[str, Any] = {"seed": seed, **faults}
        reboot: Any = injected.get("reboot")
        if reboot is not None:
            injected["reboot"] = {**reboot, "node": scenario.robot.node_ids[reboot["node"]]}
        case = config.override(
            scenario, {"faults": injected, "operator.enabled": False}, f"fault case {name}"
        )
        summary = InProcessRun(case, None, noise=False, operator=False).run()
        figures = summary.get("faults", {})
        rows.append(
            {
                "case": name,
                "rms_position_error": summary.get("rms_position_error"),
                "max_position_error": summary.get("max_position_error"),
                "safe_stops": int(summary["stop_reason"] is not None),
                "completed": summary["stop_reason"] is None
                and summary["duration"] >= scenario.duration - 0.02,
                "stop_reason": summary["stop_reason"],
                "bad_frames": summary["bad_frames"],
                "send_retries": summary["send_retries"],
                "speed_at_end": summary.get("speed_at_end"),
                "left_rolling": summary.get("left_rolling"),
                **{k: v for k, v in figures.items() if k.endswith("_ms")},
            }
        )
    return rows


def format_fault_table(rows: list[dict[str, object]]) -> str:
    def mm(value: object) -> str:
        return "-" if value is None else f"{1000 * float(value):.1f}"  # type: ignore[arg-type]

    lines = [
        "| case | rms error [mm] | max error [mm] | safe stops | completed | note |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        notes = [str(row["stop_reason"])] if row["stop_reason"] else []
        notes += [f"{k} {float(v):.0f}" for k, v in row.items() if k.endswith("_ms")]  # type: ignore[arg-type]
        if row["bad_frames"]:
            notes.append(f"bad frames {row['bad_frames']}")
        if row["send_retries"]:
            notes.append(f"send retries {row['send_retries']}")
        if row.get("left_rolling"):
            notes.append(f"left rolling at {float(row['speed_at_end']):.2f} m/s")  # type: ignore[arg-type]
        lines.append(
            f"| {row['case']} | {mm(row['rms_position_error'])} | {mm(row['max_position_error'])} "
            f"| {row['safe_stops']} | {'yes' if row['completed'] else 'no'} | {'; '.join(notes)} |"
        )
    return "\n".join(lines)


# -- detection: each fault over seeds, with and without robot.imu ---------------------------
@dataclass(frozen=True)
class FaultCase:
    """A fault as the detection table runs it: its ``faults`` section, when it first acts on
    the motion [s on the run clock] (None: from the first running period; a patch: when a
    wheel first stands on it), and what a stop that names it says (lower case; empty: the
    fault is not one of the motion's, a run that completes is right)."""

    faults: dict[str, object]
    effect: float | None
    causes: tuple[str, ...]


def on_the_path(scenario: config.Scenario) -> config.Scenario:
    """``scenario`` started where its reference starts, heading along it at its speed (the
    shipped scenarios start metres off their paths: a fault in their approach would be
    measured against the approach)."""
    from mecanum_hil.controller.trajectories import Reference

    sample = Reference(scenario.trajectory)(0.0)
    vx, vy = float(sample.x[1]), float(sample.y[1])
    start = {
        "x": float(sample.x[0]),
        "y": float(sample.y[0]),
        "theta": math.atan2(vy, vx),
        "v1": math.hypot(vx, vy),
        "v2": 0.0,
    }
    return config.override(scenario, {"initial_state": start}, "faults")


def detection_cases(scenario: config.Scenario) -> dict[str, FaultCase]:
    """The faults of issue 27's table from half the scenario's duration on (a reversed motor
    and another radius from the start); the stall 0.3 s, past the drives' watchdog."""
    at = scenario.duration / 2
    simulated = simulated_cases(scenario, at)
    named = {
        "encoder position": ("encoder position frozen", "position lags"),
        "encoder frame": ("frame frozen",),
        "motor reversed": ("wheel fr turns against", "reversed motor"),
        "radius": ("wheel_radius",),
        "foreign": (),
        "patch": ("slip",),
        "push": ("slip",),
    }
    cases: dict[str, FaultCase] = {}
    for name, faults in simulated.items():
        key = next(k for k in named if k in name)
        effect: float | None = at
        if key in ("motor reversed", "radius"):
            effect = None
        elif key == "foreign":
            faults = {"foreign": {**faults["foreign"], "at": at}}  # type: ignore[dict-item]
        cases[name] = FaultCase(faults, effect, named[key])
    node = scenario.robot.node_ids["rr"]
    cases[f"drive rr reboots at {at:g} s"] = FaultCase(
        {"reboot": {"node": node, "at": at}}, at, ("rebooted",)
    )
    cases[f"stall to the drives 0.3 s at {at:g} s (past the watchdog)"] = FaultCase(
        {"burst": {"every": at, "length": 0.3}, "direction": "to_drives", "until": at + 0.5},
        at,
        ("watchdog",),
    )
    return cases


@dataclass(frozen=True)
class Detection:
    """One faulty run against the same seed's run without the fault."""

    seed: int
    ended_by: str
    action: str
    """stop, warn or - (nothing fired)."""
    reason: str | None
    right: bool | None
    """Whether the reason names the fault's cause (None: nothing fired)."""
    delay: float | None
    """From the fault's first effect to the stop [s]."""
    off_path: float
    """The most the true pose was off the path from the fault's effect to the stop or the
    end [m]."""
    off_path_free: float
    """The same over the same time without the fault [m]."""
    after_stop: float
    """From the true position at the stop to where the robot ended [m] (0 without one)."""
    speed_at_end: float
    """The robot's last measured speed (the stop's, the run's end) [m/s]."""


def _with_faults(
    scenario: config.Scenario, faults: dict[str, object] | None, seed: int, imu: bool
) -> config.Scenario:
    changes: dict[str, object] = {
        "faults": None if faults is None else {"seed": seed, **faults},
        "operator.enabled": False,
        "robot.imu": {"seed": seed} if imu else None,
    }
    if scenario.noise is not None:
        changes["noise.seed"] = seed
    return config.override(scenario, changes, "faults")


def _trace(scenario: config.Scenario) -> tuple[dict[str, Any], np.ndarray, tuple[float, float]]:
    """The run's summary, its rows and the true position where the plant ended [m]."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    run = InProcessRun(scenario, None, operator=False)
    summary = run.run()
    x, y, _ = run.firmware.plant.pose
    return summary, run.recorded(), (x, y)


def _effect_time(case: FaultCase, scenario: config.Scenario, rows: np.ndarray) -> float:
    """When the fault first acts on the motion [s on the run clock]."""
    from mecanum_hil.deploy.record.columns import HIL_COLUMNS
    from mecanum_hil.mecanum.kinematics import WHEELS
    from mecanum_hil.mecanum.loads import wheel_position

    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    times = rows[:, col["t_node"]]
    patch = case.faults.get("patch")
    if isinstance(patch, dict):
        cx, cy = patch["center"]
        x, y, theta = (rows[:, col[c]] for c in ("x_true", "y_true", "theta_true"))
        inside = np.zeros(len(times), dtype=bool)
        for wheel in WHEELS:
            bx, by = wheel_position(scenario.robot, wheel)
            wx = x + np.cos(theta) * bx - np.sin(theta) * by
            wy = y + np.sin(theta) * bx + np.cos(theta) * by
            inside |= np.hypot(wx - cx, wy - cy) <= patch["radius"]
        return float(times[np.argmax(inside)]) if inside.any() else math.inf
    if case.effect is None:
        return float(times[0])
    return case.effect


def _off_path(rows: np.ndarray, start: float, end: float) -> float:
    from mecanum_hil.deploy.record.columns import HIL_COLUMNS

    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    t = rows[:, col["t_node"]]
    inside = (t >= start - 1e-9) & (t <= end + 1e-9)
    if not inside.any():
        return 0.0
    part = rows[inside]
    error = np.hypot(part[:, col["x_true"]] - part[:, col["x_d"]],
                     part[:, col["y_true"]] - part[:, col["y_d"]])  # fmt: skip
    return float(np.max(error))


def _after(rows: np.ndarray, stop: float | None, end: tuple[float, float]) -> float:
    """How far the robot went from its true position at ``stop`` [s] to where the plant
    ended [m] (0 without a stop): the stop's travel, the brake's or the coast's."""
    from mecanum_hil.deploy.record.columns import HIL_COLUMNS

    if stop is None or not len(rows):
        return 0.0
    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    t = rows[:, col["t_node"]]
    at = min(int(np.searchsorted(t, stop)), len(t) - 1)
    row = rows[at]
    return math.hypot(end[0] - row[col["x_true"]], end[1] - row[col["y_true"]])


def detect(
    scenario: config.Scenario, case: FaultCase, seed: int, imu: bool, free: np.ndarray
) -> Detection:
    """Run ``case`` at ``seed`` (the noise's, the IMU's, the faults'), with or without the
    IMU; ``free``: the same run's trace without the fault."""
    faulty = _with_faults(scenario, case.faults, seed, imu)
    summary, rows, ended = _trace(faulty)
    effect = _effect_time(case, faulty, rows)
    reason = summary["stop_reason"]
    warnings = list(summary.get("warnings") or ())
    action = "stop" if reason is not None else "warn" if warnings else "-"
    said = reason if reason is not None else "; ".join(warnings) if warnings else None
    stop = summary.get("stop_time") if reason is not None else None
    end = stop if stop is not None else scenario.duration + 10.0
    right = None
    if said is not None:
        text = said.lower()
        right = bool(case.causes) and any(cause in text for cause in case.causes)
    speed = summary.get("speed_at_end")
    if speed is None and len(rows):  # a run that reached its end: its last measured speed
        from mecanum_hil.deploy.record.columns import HIL_COLUMNS

        speed = math.hypot(*rows[-1, [HIL_COLUMNS.index(c) for c in ("v1_meas", "v2_meas")]])
    return Detection(
        seed=seed,
        ended_by="stopped" if reason is not None else str(summary["ended_by"]),
        action=action,
        reason=said,
        right=right,
        delay=None if stop is None else max(0.0, stop - effect),
        off_path=_off_path(rows, effect, end),
        off_path_free=_off_path(free, effect, end),
        after_stop=_after(rows, stop, ended),
        speed_at_end=float(speed or 0.0),
    )


def detection_table(
    scenario: config.Scenario,
    seeds: Iterable[int],
    imu: bool,
    progress: Callable[[str], None] | None = None,
) -> dict[str, list[Detection]]:
    """Every fault of :func:`detection_cases` at each of ``seeds``, the scenario's noise on."""
    cases = detection_cases(scenario)
    found: dict[str, list[Detection]] = {name: [] for name in cases}
    for seed in seeds:
        _, free, _ = _trace(_with_faults(scenario, None, seed, imu))
        for name, case in cases.items():
            if progress is not None:
                progress(f"seed {seed}{', IMU' if imu else ''}: {name}")
            found[name].append(detect(scenario, case, seed, imu, free))
    return found


def target_misses(name: str, runs: list[Detection]) -> list[str]:
    """Issue 27's target 8 for each run: within twice its fault-free error and 1 cm, or stopped
    within 0.5 s naming the right cause; a line for each run that misses it. A stop that names
    the right cause later than 0.5 s meets it where the run had stayed within the bound until
    then (the fault moved it no further than that); any stop naming a wrong cause misses it."""
    misses = []
    for run in runs:
        bound = 2.0 * run.off_path_free + 0.01
        if run.action != "stop" and run.off_path > bound:
            warned = " (warned)" if run.action == "warn" else ""
            misses.append(
                f"{name}, seed {run.seed}: {run.ended_by}{warned}, "
                f"{1000 * run.off_path:.0f} mm off the path (bound {1000 * bound:.0f} mm)"
            )
        elif run.action == "stop" and (
            not run.right or ((run.delay or 0.0) > 0.5 and run.off_path > bound)
        ):
            misses.append(
                f"{name}, seed {run.seed}: stopped after {run.delay or 0.0:.2f} s, "
                f"{'right' if run.right else 'wrong'} cause: {run.reason}"
            )
    return misses


def format_detection_table(found: dict[str, list[Detection]], imu: bool) -> str:
    """One row a fault: over its seeds, how many were detected, the time to detect (median,
    most), the cause named right, stop or warn, off the path (median, most) beside the
    fault-free most, the travel after the stop and the speed at the end (most)."""

    def mm(values: list[float]) -> str:
        return f"{1000 * statistics.median(values):.0f} / {1000 * max(values):.0f}"

    lines = [
        f"| fault (IMU: {'yes' if imu else 'no'}) | detected | time to detect [s] | cause "
        "named right | stop/warn | off the path [mm] | fault-free [mm] | after the stop [mm] "
        "| speed at the end [m/s] | ended | cause named (first seed) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, runs in found.items():
        fired = [r for r in runs if r.action != "-"]
        delays = [r.delay for r in fired if r.delay is not None]
        timing = f"{statistics.median(delays):.2f} / {max(delays):.2f}" if delays else "-"
        actions = sorted({r.action for r in fired}) or ["-"]
        ends: dict[str, int] = {}
        for r in runs:
            ends[r.ended_by] = ends.get(r.ended_by, 0) + 1
        said = next((r.reason for r in fired), None) or "-"
        said = said if len(said) <= 160 else said[:157] + "..."
        lines.append(
            f"| {name} | {len(fired)}/{len(runs)} | {timing} | "
            f"{sum(bool(r.right) for r in fired)}/{len(fired)} | {'/'.join(actions)} | "
            f"{mm([r.off_path for r in runs])} | {1000 * max(r.off_path_free for r in runs):.0f} "
            f"| {mm([r.after_stop for r in runs])} | {max(r.speed_at_end for r in runs):.2f} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
            + f" | {said} |"
        )
    return "\n".join(lines)
