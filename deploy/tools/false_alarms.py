"""The checks on runs where nothing is wrong: a shipped scenario with its noise, seeded, on a
plant, with or without ``robot.imu``, in lockstep; what stopped or warned, and how near each
check came to firing (its worst figure over its bound)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mecanum_hil.mecanum import config


@dataclass(frozen=True)
class QuietRun:
    """One run's end and each check's margin (its worst figure over its bound [-]; 1 fires)."""

    ended_by: str
    """How the run ended: completed, limited (it reached its end but could not follow:
    ``limits``), or stopped."""
    stop_reason: str | None
    warnings: tuple[str, ...]
    margins: dict[str, float]

    @property
    def fired(self) -> bool:
        return self.stop_reason is not None or bool(self.warnings)


def scenario_for(
    scenario: config.Scenario, model: str, seed: int, imu: bool, seconds: float | None = None
) -> config.Scenario:
    """``scenario`` on ``model``, its noise's seed (and the IMU's, with one) ``seed``, cut to
    ``seconds`` where given; the operator's channel off."""
    if seconds is not None:
        scenario = config.shortened(scenario, seconds)
    changes: dict[str, object] = {
        "plant.model": model,
        "operator.enabled": False,
        "robot.imu": {"seed": seed} if imu else None,
    }
    if scenario.noise is not None:
        changes["noise.seed"] = seed
    return config.override(scenario, changes, "false-alarms")


def margins(scenario: config.Scenario, summary: dict[str, Any], run: Any) -> dict[str, float]:
    """Each check's worst figure over its bound in a finished run [-]."""
    settings = scenario.controller
    node = run.controller
    found: dict[str, float] = {"encoder_check": node.bank.encoder_check.worst}
    if settings.watch_speed_error is not None:
        found["wheel_watch"] = max(node.watch.largest) / settings.watch_speed_error
    if settings.slip_limit is not None:
        found["slip_guard"] = node.slips.worst / settings.slip_limit
    imu = summary.get("imu")
    if imu:
        if settings.imu_heading_limit is not None:
            found["imu_heading"] = imu["heading_disagreement"] / settings.imu_heading_limit
        if settings.imu_slip_limit is not None:
            found["imu_velocity"] = imu["velocity_disagreement"] / settings.imu_slip_limit
    return found


def quiet_run(scenario: config.Scenario) -> QuietRun:
    """Run ``scenario`` in lockstep with its noise."""
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    run = InProcessRun(scenario, None, operator=False)
    summary = run.run()
    return QuietRun(
        ended_by=str(summary["ended_by"]),
        stop_reason=summary["stop_reason"],
        warnings=tuple(summary.get("warnings") or ()),
        margins=margins(scenario, summary, run),
    )


PLANTS = ("kinematic", "dynamic")


@dataclass(frozen=True)
class QuietCase:
    """One run of the sweep: the plant, the seed, the IMU or none, and how it went."""

    plant: str
    seed: int
    imu: bool
    run: QuietRun


def sweep(
    scenario: config.Scenario,
    seeds: int,
    seconds: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[QuietCase]:
    """``scenario`` over seeds 0..seeds-1 on both plants, with and without the IMU (one seed
    where it has no noise: the IMU's seed alone then differs)."""
    count = seeds if scenario.noise is not None else 1
    cases = []
    for plant in PLANTS:
        for imu in (False, True):
            for seed in range(count):
                if progress is not None:
                    progress(f"{plant} plant, seed {seed}{', IMU' if imu else ''}")
                run = quiet_run(scenario_for(scenario, plant, seed, imu, seconds))
                cases.append(QuietCase(plant, seed, imu, run))
    return cases


def format_sweep(cases: list[QuietCase]) -> str:
    """A markdown table: per plant and IMU, the runs, those where a check fired (and why), how
    they ended, and each check's worst margin (-: not checked)."""
    checks = sorted({name for case in cases for name in case.run.margins})
    lines = [
        "| plant | IMU | runs | fired | ended | " + " | ".join(checks) + " |",
        "|---|---|---|---|---|" + "---|" * len(checks),
    ]
    groups: dict[tuple[str, bool], list[QuietCase]] = {}
    for case in cases:
        groups.setdefault((case.plant, case.imu), []).append(case)
    for (plant, imu), group in groups.items():
        fired = [c for c in group if c.run.fired]
        ends: dict[str, int] = {}
        for c in group:
            ends[c.run.ended_by] = ends.get(c.run.ended_by, 0) + 1
        worst = [
            max((c.run.margins[n] for c in group if n in c.run.margins), default=None)
            for n in checks
        ]
        why = "; ".join(
            f"seed {c.seed}: {c.run.stop_reason or ', '.join(c.run.warnings)}" for c in fired
        )
        lines.append(
            f"| {plant} | {'yes' if imu else 'no'} | {len(group)} | {len(fired)}"
            f"{' (' + why + ')' if why else ''} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
            + " | "
            + " | ".join("-" if w is None else f"{w:.3f}" for w in worst)
            + " |"
        )
    return "\n".join(lines)
