"""What a scenario's reference asks of its robot, before it runs (``mecanum-hil check``).

The reference is looked at every STEP over the run: its acceleration against what the robot
gives in every direction (controller/limits.py: the floor's grip, the drives' ramp and current,
with their margins), and its wheel speeds against ``robot.max_wheel_speed`` with the body
turned as the requested mode turns it (dexterous: theta_d; energy-saving: along the direction
of travel). Where the reference asks more for part of the run, the run will be limited there;
a reference whose wheel speeds are beyond the wheels for the whole run cannot run at all.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.controller.limits import RobotLimits
from mecanum_hil.controller.trajectories import Reference, SigmaSchedule
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError
from mecanum_hil.mecanum.kinematics import inverse

STEP = 0.01
"""[s]"""


@dataclass(frozen=True)
class Span:
    """Where along the run a demand exceeds a limit: from, to [s], and the worst value."""

    start: float
    end: float
    worst: float


def _spans(times: list[float], values: list[float], bound: float) -> list[Span]:
    spans: list[Span] = []
    start: float | None = None
    worst = previous = 0.0
    for t, value in zip([*times, math.inf], [*values, 0.0], strict=True):
        if value > bound:
            start = t if start is None else start
            worst = max(worst, value)
        elif start is not None:
            spans.append(Span(start, previous, worst))
            start, worst = None, 0.0
        previous = t
    return spans


def wheel_demand(scenario: config.Scenario, reference: Reference, t: float) -> float:
    """The largest wheel speed [rad/s] the reference's motion at t asks for."""
    sample = reference(t)
    requested = SigmaSchedule(scenario.sigma)(t)
    vx, vy = sample.x[1], sample.y[1]
    if requested == 0:
        heading, rate = sample.travel_direction()
        if math.isnan(heading):
            return 0.0
        return max(abs(w) for w in inverse(scenario.robot.geometry, math.hypot(vx, vy), 0.0, rate))
    theta, rate = sample.theta
    cos, sin = math.cos(theta), math.sin(theta)
    v1, v2 = cos * vx + sin * vy, -sin * vx + cos * vy
    return max(abs(w) for w in inverse(scenario.robot.geometry, v1, v2, rate))


def check(scenario: config.Scenario, source: str) -> list[str]:
    """One line each where the reference asks more than the robot gives; raises ConfigError
    where it cannot run at all."""
    limits = RobotLimits.of(scenario)
    reference = Reference(scenario.trajectory)
    times = [k * STEP for k in range(int(scenario.duration / STEP) + 1)]
    samples = [reference(t) for t in times]
    accelerations = [math.hypot(s.x[2], s.y[2]) for s in samples]
    wheels = [wheel_demand(scenario, reference, t) for t in times]
    top = limits.max_speed
    if min(wheels) > top:
        raise ConfigError(
            f"{source}: the reference asks {min(wheels):.1f} to {max(wheels):.1f} rad/s of a "
            f"wheel for the whole run, more than the wheels give ({top:g} rad/s: "
            "robot.max_wheel_speed, drive.vel_limit): slow the reference"
        )
    lines = []
    for span in _spans(times, wheels, top):
        lines.append(
            f"{source}: the reference asks up to {span.worst:.1f} rad/s of a wheel from "
            f"{span.start:.2f} s to {span.end:.2f} s, more than the wheels give ({top:g} "
            "rad/s): the run will lag its reference there"
        )
    budget = limits.acceleration()
    for span in _spans(times, accelerations, budget):
        lines.append(
            f"{source}: the reference accelerates at up to {span.worst:.2f} m/s^2 from "
            f"{span.start:.2f} s to {span.end:.2f} s, more than the robot gives in every "
            f"direction ({budget:.2f} m/s^2: the floor's grip plant.friction_coefficient "
            f"{scenario.plant.friction_coefficient:g} with limits.grip_margin, the drives' ramp "
            "and current): the run will be limited there"
        )
    return lines
