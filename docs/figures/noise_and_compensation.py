"""The paper's noise in its two readings, and the compensation, on the shipped scenarios.

Block ``noise-tracking``: circle and line offline and over the bus (lockstep) with each noise
reading; figure noise-readings.png. Block ``compensation-shipped``: both over the bus without
noise, with and without ``controller.compensation``; figure compensation.png.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from docs.blocks import Block, Outcomes
from docs.figures.formats import mm, mm2
from docs.figures.simulation import shipped
from docs.runs import Job, Outcome, Runner

SCENARIOS = ("circle", "line")
READINGS = ("continuous", "sampled")
RUNNERS: tuple[Runner, ...] = ("integrate", "run")


def scenario(name: str, reading: str | None = None, compensation: bool = True) -> dict[str, Any]:
    data = shipped(name)
    if reading is not None:
        data["noise"]["model"] = reading
    data["controller"]["compensation"] = compensation
    return data


def _noise_job(runner: Runner, name: str, reading: str) -> Job:
    return Job.of(runner, scenario(name, reading), noise=True)


def _noise_jobs(figures: bool) -> list[Job]:
    return [
        _noise_job(runner, name, reading)
        for reading in READINGS
        for name in SCENARIOS
        for runner in RUNNERS
    ]


def pair(summary: dict[str, Any]) -> str:
    """rms / max after settle_time: ``39.6 / 84.5 mm``."""
    rms, peak = mm(summary["rms_position_error"]), mm(summary["max_position_error"])
    return f"{rms.removesuffix(' mm')} / {peak}"


def _noise_table(outcomes: Outcomes) -> str:
    lines = [
        "| scenario | reading | offline rms / max | over the bus (lockstep) rms / max "
        "| clipped commands |",
        "|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for reading in READINGS:
            offline = outcomes[_noise_job("integrate", name, reading)].summary
            bus = outcomes[_noise_job("run", name, reading)]
            reason = bus.summary["stop_reason"]
            over_bus = pair(bus.summary)
            if reason:
                over_bus = f"stopped at {bus.summary['stop_time']:.1f} s ({reason})"
            clipped = f"{bus.summary['clipped_commands']} of {bus.periods}"
            lines.append(f"| {name} | {reading} | {pair(offline)} | {over_bus} | {clipped} |")
    return "\n".join(lines) + "\n"


def _errors(outcome: Outcome) -> tuple[np.ndarray, np.ndarray]:
    from mecanum_hil.deploy.record.metrics import position_errors

    suffix = "_true" if "x_true" in outcome.columns else ""
    return outcome.rows[:, 0], position_errors(outcome.rows, outcome.columns, suffix)


def _noise_draw(outcomes: Outcomes, folder: Path) -> list[str]:
    import matplotlib.pyplot as plt

    from mecanum_hil.mecanum import config
    from mecanum_hil.mecanum.noise import stationary_std

    figure, axes = plt.subplots(3, 2, figsize=(13, 8), layout="constrained")
    for column, reading in enumerate(READINGS):
        spec = config.validate(scenario("circle", reading)).noise
        assert spec is not None
        formula = stationary_std(spec.q, spec.k, spec.model, spec.step)
        offline = outcomes[_noise_job("integrate", "circle", reading)]
        t, errors = _errors(offline)
        n = offline.rows[:, [offline.columns.index(c) for c in ("n1", "n2", "n3")]]
        std = float(np.std(n[t >= settle(offline)]))
        for k, label in enumerate(("$n_1$", "$n_2$", "$n_3$")):
            axes[0, column].plot(t, n[:, k], lw=1.0, label=label)
        axes[0, column].set_title(f"{reading}: std {formula:.3f} (formula), {std:.3f} (this run)")
        axes[0, column].legend(loc="upper left", fontsize=8)
        axes[1, column].plot(t, 1000 * errors, color="k", lw=1.0)
        axes[1, column].set_title(f"circle offline, {reading}: position error")
        bus_t, bus_errors = _errors(outcomes[_noise_job("run", "circle", reading)])
        axes[2, column].plot(bus_t, 1000 * bus_errors, color="tab:red", lw=1.0)
        axes[2, column].set_title(f"circle over the bus (lockstep), {reading}")
    for ax in axes[1:, :].ravel():
        ax.set_ylabel("|p_d - p| [mm]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.set_xlabel("t [s]")
    axes[0, 0].set_ylabel("noise added to u")
    figure.savefig(folder / "noise-readings.png", dpi=100)
    plt.close(figure)
    return ["noise-readings.png"]


def settle(outcome: Outcome) -> float:
    """The run's settle_time [s]: its figures are taken after it."""
    return float(outcome.summary["settle_time"])


def _compensation_job(name: str, compensation: bool) -> Job:
    return Job.of("run", scenario(name, compensation=compensation))


def _compensation_jobs(figures: bool) -> list[Job]:
    return [_compensation_job(n, c) for n in SCENARIOS for c in (False, True)]


def _compensation_table(outcomes: Outcomes) -> str:
    lines = [
        "| lockstep, no noise | without compensation rms / max | with compensation rms / max |",
        "|---|---|---|",
    ]
    for name in SCENARIOS:
        cells = []
        for compensation in (False, True):
            s = outcomes[_compensation_job(name, compensation)].summary
            cell = f"{mm2(s['rms_position_error'])} mm / {mm2(s['max_position_error'])} mm"
            if compensation:
                n = s["clipped_commands"]
                cell += f" ({n} command{'' if n == 1 else 's'} trimmed)"
            cells.append(cell)
        lines.append(f"| `config/{name}.yaml` | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def _compensation_draw(outcomes: Outcomes, folder: Path) -> list[str]:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(13, 3.6), layout="constrained")
    for ax, name in zip(axes, SCENARIOS, strict=True):
        for compensation, color in ((False, "tab:gray"), (True, "tab:green")):
            outcome = outcomes[_compensation_job(name, compensation)]
            t, errors = _errors(outcome)
            rms = 1000 * outcome.summary["rms_position_error"]
            label = f"{'with' if compensation else 'without'} compensation: {rms:.2f} mm rms"
            ax.plot(t, 1000 * errors, color=color, lw=1.0, label=label)
        ax.set_ylim(0, 16)
        ax.axvline(settle(outcome), color="k", ls=":", lw=1.0)
        ax.set_title(f"{name}.yaml over the bus (lockstep), no noise: true-pose error")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|p_d - p_true| [mm]")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    figure.savefig(folder / "compensation.png", dpi=100)
    plt.close(figure)
    return ["compensation.png"]


BLOCKS = [
    Block(
        "noise-tracking",
        "the shipped scenarios with each noise reading, offline and over the bus",
        _noise_jobs,
        _noise_table,
        _noise_draw,
        cheap=False,
        figures=("noise-readings.png",),
    ),
    Block(
        "compensation-shipped",
        "the shipped scenarios over the bus, with and without the compensation",
        _compensation_jobs,
        _compensation_table,
        _compensation_draw,
        figures=("compensation.png",),
    ),
]
