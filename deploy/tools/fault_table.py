"""``mecanum-hil faults``: the standard fault table of a scenario, each fault alone, in lockstep:
the bus's and the nodes' faults, then those of the simulated drives and robot."""

from __future__ import annotations

from typing import Any

from mecanum import config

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


def simulated_cases(scenario: config.Scenario) -> dict[str, dict[str, object]]:
    """The faults the simulated drives and robot carry (firmware_sim/faults.py), placed on the
    scenario: from half its duration (10 s at most) on, the patch where its reference is then;
    the patch and the push only on the dynamic plant (they act on forces)."""
    from controller.trajectories import Reference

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
    from deploy.runs.lockstep import InProcessRun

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
