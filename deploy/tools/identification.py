"""Drive identification, the pure part: the excitation, and the fit of the drive model to it.

The excitation (motor [rev/s] against time [s]) holds zero, steps up, across and back (the
ramp limits the large steps), then sweeps a chirp whose slope stays below the ramp (the lag and
the dead time shape its phase), and ends at zero. The fit is a least-squares match of the
closed-form drive model (controller/drive_model.py) driven by the commands actually sent to the
speeds the drive reported, at the times they arrived.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from mecanum_hil.controller.drive_model import DriveModel, DriveParams
from mecanum_hil.mecanum.errors import SafetyError

SETTLE = 0.5
"""Zero held before the first step and after the chirp [s]."""
STEP_HOLD = 0.8
"""Each step level is held this long [s]."""
CHIRP = (0.5, 8.0, 4.0)
"""Chirp start and end frequency [Hz], and length [s]."""
RAMP_NONE = 1e5
"""A fitted ramp above this [rev/s^2] means no ramp limit was seen."""
FIT_EVALUATIONS = 40
"""Most steps one drive's fit may take (scipy's ``max_nfev``; each also runs the model three
times more for its Jacobian, a pass over the whole experiment each, a second on a slow
computer): 9 to 19 suffice on clean data and on data that arrived up to 0.2 s late alike. A fit
that has not converged by then is reported as such, rather than left to run scipy's default
of 300 steps (1200 model runs: tens of minutes on a small robot computer)."""


def excitation_length() -> float:
    """Length of the whole excitation [s]."""
    return 2 * SETTLE + 3 * STEP_HOLD + CHIRP[2]


def excitation(t: float, amplitude: float) -> float:
    """The command [rev/s] at time t [s] of an excitation of ``amplitude`` [rev/s]."""
    if t < SETTLE:
        return 0.0
    t -= SETTLE
    if t < 3 * STEP_HOLD:
        return (amplitude, -amplitude, 0.5 * amplitude)[int(t // STEP_HOLD)]
    t -= 3 * STEP_HOLD
    start, end, length = CHIRP
    if t < length:
        phase = 2.0 * math.pi * (start * t + 0.5 * (end - start) / length * t * t)
        return 0.25 * amplitude * math.sin(phase)
    return 0.0


@dataclass(frozen=True)
class DriveEstimate:
    """Fitted lag [s], dead time [s] and ramp [rev/s^2] (None: no limit seen); RMS residual
    [rev/s]; model runs taken, and whether the fit converged within FIT_EVALUATIONS."""

    lag: float
    dead_time: float
    ramp: float | None
    residual: float
    evaluations: int = 0
    converged: bool = True


def simulate(
    params: DriveParams, commands: Sequence[tuple[float, float]], times: Sequence[float]
) -> np.ndarray:
    """Speeds of the drive model at ``times`` [s] for ``commands`` (send time [s], value)."""
    model = DriveModel(params)
    out = np.empty(len(times))
    next_command = 0
    for i, t in enumerate(times):
        while next_command < len(commands) and commands[next_command][0] <= t:
            sent_at, value = commands[next_command]
            model.advance_to(sent_at)
            model.send(sent_at, value)
            next_command += 1
        model.advance_to(t)
        out[i] = model.speed
    return out


def fit_drive(
    commands: Sequence[tuple[float, float]],
    samples: Sequence[tuple[float, float]],
    max_steps: int = FIT_EVALUATIONS,
) -> DriveEstimate:
    """Fit (lag, dead time, ramp) to the reported speeds ``samples`` (arrival time [s], rev/s)
    in at most ``max_steps`` steps."""
    if len(samples) < 10:
        raise SafetyError(f"identify: {len(samples)} encoder samples, too few to fit")
    times = [t for t, _ in samples]
    measured = np.array([v for _, v in samples])
    gaps = np.diff(times)
    spaced = gaps > 0  # frames drained in the same period share an arrival time
    steepest = float(np.max(np.abs(np.diff(measured)[spaced] / gaps[spaced]), initial=1.0))

    def residuals(p: np.ndarray) -> np.ndarray:
        params = DriveParams(math.exp(p[0]), p[1], math.exp(p[2]))
        return simulate(params, commands, times) - measured

    lower = [math.log(1e-4), 0.0, math.log(0.1)]
    upper = [math.log(2.0), 0.5, math.log(10 * RAMP_NONE)]
    ramp_start = min(max(1.5 * steepest, 1.0), RAMP_NONE)
    start = np.array([math.log(0.03), 0.01, math.log(ramp_start)])
    best = least_squares(
        residuals,
        start,
        bounds=(lower, upper),
        x_scale=[0.5, 0.01, 0.5],
        # A relative change of 1e-6 is far below what the data can tell; scipy's 1e-8 lets
        # a fit of sparse, late speeds crawl on for hundreds of steps.
        ftol=1e-6,
        xtol=1e-6,
        max_nfev=max_steps,
    )
    ramp = math.exp(best.x[2])
    return DriveEstimate(
        lag=math.exp(best.x[0]),
        dead_time=float(best.x[1]),
        ramp=None if ramp > RAMP_NONE else ramp,
        residual=float(np.sqrt(np.mean(best.fun**2))),
        evaluations=int(best.nfev),
        converged=best.status > 0,  # 0: out of evaluations; <0: the fit failed
    )
