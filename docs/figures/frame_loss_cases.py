"""The table of frame loss (docs/faults.md): every run tracks, or stops naming its cause, or
says how far it went wrong.

    .venv/bin/python docs/generate.py frame-loss

Lockstep runs of config/circle.yaml without noise, each frame lost with a probability (both
directions, or one), over fault seeds 1..20, and with the loss confined to the first second
(start-up). A run is *tracked* when it completes within twice the fault-free RMS error plus
1 cm, *stopped* when a safety stop names its cause, *off* when it completes with more: what the
encoders cannot tell the controller (the true pose is the plant's, which only a HIL run knows).
"""

from __future__ import annotations

import copy
from collections import Counter
from pathlib import Path
from typing import Any

from docs.blocks import Block, Outcomes
from docs.runs import Job
from mecanum_hil.mecanum import config

ROOT = Path(__file__).resolve().parent.parent.parent
SEEDS = range(1, 21)
CASES: dict[str, dict[str, Any]] = {
    "5 %": {"drop_rate": 0.05},
    "10 %": {"drop_rate": 0.10},
    "20 %": {"drop_rate": 0.20},
    "20 %, to the drives only": {"drop_rate": 0.20, "direction": "to_drives"},
    "20 %, to the host only": {"drop_rate": 0.20, "direction": "to_host"},
    "10 %, first second only": {"drop_rate": 0.10, "until": 1.0},
    "20 %, first second only": {"drop_rate": 0.20, "until": 1.0},
}


def _scenario(faults: dict[str, Any] | None) -> dict[str, Any]:
    data = copy.deepcopy(config.load(ROOT / "config" / "circle.yaml").model_dump(mode="json"))
    data["noise"] = None
    data["faults"] = faults
    return data


def _clean() -> Job:
    return Job.of("run", _scenario(None))


def _case(faults: dict[str, Any], seed: int) -> Job:
    return Job.of("run", _scenario({**faults, "seed": seed}))


def _jobs(figures: bool) -> list[Job]:
    return [_clean()] + [_case(f, s) for f in CASES.values() for s in SEEDS]


def _table(outcomes: Outcomes) -> str:
    clean = outcomes[_clean()].summary["rms_position_error"]
    bound = 2 * clean + 0.01
    lines = [
        f"Fault-free: {1e3 * clean:.2f} mm RMS; tracked: within {1e3 * bound:.1f} mm; "
        f"{len(SEEDS)} fault seeds a row.",
        "",
        "| frame loss | tracked | stopped, cause named | off | worst completed, RMS [mm] "
        "| odometry drift, worst [mm] | encoders' disagreement, worst [mm] | stop causes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, faults in CASES.items():
        kinds: Counter[str] = Counter()
        causes: Counter[str] = Counter()
        worst = drift = disagreement = 0.0
        for seed in SEEDS:
            summary = outcomes[_case(faults, seed)].summary
            drift = max(drift, (summary.get("odometry_drift") or {}).get("max") or 0.0)
            disagreement = max(disagreement, summary.get("encoder_disagreement") or 0.0)
            if summary["stop_reason"] is not None:
                kinds["stopped"] += 1
                causes[_cause(summary["stop_reason"])] += 1
                continue
            rms = summary["rms_position_error"]
            worst = max(worst, rms)
            kinds["tracked" if rms <= bound else "off"] += 1
        listed = "; ".join(f"{cause} ({n})" for cause, n in causes.most_common()) or "none"
        lines.append(
            f"| {name} | {kinds['tracked']} | {kinds['stopped']} | {kinds['off']} | "
            f"{1e3 * worst:.2f} | {1e3 * drift:.1f} | {1e3 * disagreement:.2f} | {listed} |"
        )
    return "\n".join(lines) + "\n"


def _cause(reason: str) -> str:
    """A stop reason without its figures: what stopped the run."""
    for cause in (
        "silent", "stale encoder data", "not ready", "no Get_Version answer", "slipped",
        "does not follow its commands", "bus send failed",
    ):  # fmt: skip
        if cause in reason:
            return cause
    return reason.split(":")[0]


BLOCKS = [
    Block(
        "frame-loss",
        "Simulation 1 over the bus, frames lost, 20 seeds a case",
        _jobs,
        _table,
        cheap=False,
    )
]
