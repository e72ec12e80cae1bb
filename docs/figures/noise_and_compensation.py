"""The README's noise and compensation figures, and the table of their numbers.

    .venv/bin/python docs/figures/noise_and_compensation.py

Runs the shipped scenarios offline and over the bus (lockstep) with each noise reading, and over
the bus without noise with and without the compensation; writes noise-readings.png and
compensation.png beside this file and the table of figures to stdout.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from deploy.record.columns import HIL_COLUMNS, TRACE_COLUMNS
from deploy.record.metrics import position_errors
from deploy.runs.lockstep import InProcessRun
from deploy.tools.simulate import integrate
from mecanum import config
from mecanum.noise import Reading, stationary_std

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent.parent / "config"
SCENARIOS = ("circle", "line")
READINGS: tuple[Reading, ...] = ("continuous", "sampled")


def scenario(name: str, reading: str | None = None, compensation: bool = True) -> config.Scenario:
    data = config.load(CONFIG / f"{name}.yaml").model_dump(exclude_none=True)
    if reading is not None:
        data["noise"]["model"] = reading
    data["controller"]["compensation"] = compensation
    return config.validate(data)


def offline(s: config.Scenario) -> tuple[np.ndarray, np.ndarray]:
    trace = integrate(s, noise=True).trace
    return trace, position_errors(trace)


def bus(s: config.Scenario, noise: bool) -> tuple[np.ndarray, np.ndarray, int, str | None]:
    run = InProcessRun(s, None, noise=noise, operator=False)
    summary = run.run()
    rows = np.array(run.rows)
    errors = position_errors(rows, HIL_COLUMNS, "_true")
    return rows, errors, int(summary["clipped_commands"]), summary["stop_reason"]


def settled(s: config.Scenario, t: np.ndarray, errors: np.ndarray) -> tuple[float, float]:
    after = errors[t >= s.settle_time]
    if after.size == 0:  # the run stopped before settle_time
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(after**2))), float(np.max(after))


def main() -> None:
    out = sys.stdout
    figure, axes = plt.subplots(3, 2, figsize=(13, 8), layout="constrained")
    out.write("| scenario | reading | std formula | measured std | run | rms | max | clipped ")
    out.write("| stop |\n")
    out.write("|---|---|---|---|---|---|---|---|---|\n")
    for column, reading in enumerate(READINGS):
        for name in SCENARIOS:
            s = scenario(name, reading)
            spec = s.noise
            assert spec is not None
            formula = stationary_std(spec.q, spec.k, reading, spec.step)
            trace, errors = offline(s)
            t = trace[:, 0]
            n = trace[:, [TRACE_COLUMNS.index(c) for c in ("n1", "n2", "n3")]]
            rms, peak = settled(s, t, errors)
            std = float(np.std(n[t >= s.settle_time]))
            out.write(
                f"| {name} | {reading} | {formula:.3f} | {std:.3f} | offline | "
                f"{1000 * rms:.1f} mm | {1000 * peak:.1f} mm | - | |\n"
            )
            rows, bus_errors, clipped, stop = bus(s, noise=True)
            rms, peak = settled(s, rows[:, 0], bus_errors)
            out.write(
                f"| {name} | {reading} | | | lockstep | {1000 * rms:.1f} mm | "
                f"{1000 * peak:.1f} mm | {clipped}/{len(rows)} | {stop or ''} |\n"
            )
            if name == "circle":
                for k, label in enumerate(("$n_1$", "$n_2$", "$n_3$")):
                    axes[0, column].plot(t, n[:, k], lw=1.0, label=label)
                axes[0, column].set_title(
                    f"{reading}: std {formula:.3f} (formula), {std:.3f} (this run)"
                )
                axes[0, column].legend(loc="upper left", fontsize=8)
                axes[1, column].plot(t, 1000 * errors, color="k", lw=1.0)
                axes[1, column].set_title(f"circle offline, {reading}: position error")
                axes[2, column].plot(rows[:, 0], 1000 * bus_errors, color="tab:red", lw=1.0)
                axes[2, column].set_title(f"circle over the bus (lockstep), {reading}")
    for ax in axes[1:, :].ravel():
        ax.set_ylabel("|p_d - p| [mm]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.set_xlabel("t [s]")
    axes[0, 0].set_ylabel("noise added to u")
    figure.savefig(HERE / "noise-readings.png", dpi=100)
    plt.close(figure)

    figure, axes = plt.subplots(1, 2, figsize=(13, 3.6), layout="constrained")
    out.write("\n| scenario | compensation | rms after settle | max after settle | clipped |\n")
    out.write("|---|---|---|---|---|\n")
    for ax, name in zip(axes, SCENARIOS, strict=True):
        for compensation, color in ((False, "tab:gray"), (True, "tab:green")):
            s = scenario(name, compensation=compensation)
            rows, errors, clipped, _ = bus(s, noise=False)
            rms, peak = settled(s, rows[:, 0], errors)
            label = ("with" if compensation else "without") + f" compensation: {1000 * rms:.2f} mm"
            ax.plot(rows[:, 0], 1000 * errors, color=color, lw=1.0, label=label + " rms")
            out.write(
                f"| {name} | {'on' if compensation else 'off'} | {1000 * rms:.2f} mm | "
                f"{1000 * peak:.2f} mm | {clipped} |\n"
            )
        ax.set_ylim(0, 16)
        ax.axvline(scenario(name).settle_time, color="k", ls=":", lw=1.0)
        ax.set_title(f"{name}.yaml over the bus (lockstep), no noise: true-pose error")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|p_d - p_true| [mm]")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    figure.savefig(HERE / "compensation.png", dpi=100)
    plt.close(figure)


if __name__ == "__main__":
    main()
