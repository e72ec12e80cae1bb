"""The mode supervisor: requested sigma (schedule, operator) vs active sigma (what the law uses).

Energy-saving mode is singular where det A_0 = -v1 vanishes (notes, points 4-5). The supervisor
never activates it there: on a request for energy-saving it keeps sigma = 1 and turns the robot
toward its direction of travel (the orientation reference is free in dexterous mode), and
switches once |v1| is large and the energy-saving command is bounded. It falls back to dexterous
mode, holding the heading, when energy-saving would become singular (for instance when the
desired speed goes to zero). Only the orientation target and sigma change: the position law is
untouched, so the position error keeps its designed dynamics throughout.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

from mecanum_hil.controller.form import check_sigma
from mecanum_hil.controller.trajectories import Sample
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import SingularityError
from mecanum_hil.mecanum.kinematics import Geometry, inverse
from mecanum_hil.mecanum.modes import MODE_NAMES


class Phase(Enum):
    """Where the supervisor stands."""

    DEXTEROUS = "dexterous"
    ALIGNING = "aligning"
    """energy-saving requested, dexterous still active while the robot turns to travel."""
    ENERGY_SAVING = "energy-saving"


class Target(Enum):
    """What the orientation reference of the law is."""

    REFERENCE = "reference"
    """theta_d(t) of the scenario."""
    TRAVEL = "travel"
    """The direction of the desired velocity, atan2(y_d', x_d')."""
    HOLD = "hold"
    """A constant heading (the desired speed is too low to give a direction)."""


@dataclass(frozen=True)
class SwitchEvent:
    """A change of the active sigma, with the time it was asked for and why it happened then."""

    t_requested: float
    t_active: float
    from_sigma: int
    to_sigma: int
    reason: str

    @classmethod
    def from_dict(cls, entry: dict[str, Any]) -> SwitchEvent:
        """The inverse of :meth:`as_dict` (events read back from a summary)."""
        return cls(
            entry["t_requested"], entry["t_active"], entry["from"], entry["to"], entry["reason"]
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "t_requested": round(self.t_requested, 9),
            "t_active": round(self.t_active, 9),
            "from": self.from_sigma,
            "to": self.to_sigma,
            "reason": self.reason,
        }


@dataclass(frozen=True, slots=True)
class Decision:
    """The supervisor's output for one period."""

    sigma: int
    target: Target
    hold_theta: float = 0.0
    event: SwitchEvent | None = None

    def orientation(self, sample: Sample) -> tuple[float, float]:
        """(theta_ref [rad], theta_ref' [rad/s]) at the sample's time."""
        if self.target is Target.TRAVEL:
            heading, rate = sample.travel_direction()
            if not math.isnan(heading):
                return heading, rate
        if self.target is Target.REFERENCE:
            return sample.theta
        return self.hold_theta, 0.0


Reason = tuple[Any, ...]
"""A message template and its values, formatted only when someone reads it."""

EnergySavingProbe = Callable[[], Sequence[float]]

_DEXTEROUS = Decision(1, Target.REFERENCE)
_ENERGY_SAVING = Decision(0, Target.REFERENCE)
_TOWARD_TRAVEL = Decision(1, Target.TRAVEL)
"""Evaluates the law with sigma = 0 at the current state: u = (u1, u2, u3)."""


class ModeSupervisor:
    """Turns the requested sigma into the active sigma and the orientation target."""

    def __init__(
        self,
        limits: config.Supervisor,
        geometry: Geometry,
        max_wheel_speed: float,
        max_yaw_rate: float,
    ) -> None:
        """``max_yaw_rate``: the gate on energy-saving mode's yaw rate [rad/s]
        (controller/setup.py resolves ``limits.max_yaw_rate``)."""
        self.limits = limits
        self.max_yaw_rate = max_yaw_rate
        self.geometry = geometry
        self.max_wheel_speed = max_wheel_speed
        self.phase: Phase | None = None
        self.requested = 1
        self.t_request = 0.0
        self.hold_theta = 0.0
        self._waiting: Reason = ("",)
        self.events: list[SwitchEvent] = []

    @property
    def active(self) -> int:
        return 0 if self.phase is Phase.ENERGY_SAVING else 1

    def step(
        self, t: float, x: Sequence[float], requested: int, sample: Sample, probe: EnergySavingProbe
    ) -> Decision:
        """Decide sigma for the period starting at ``t`` (x = (x, y, theta, v1, v2))."""
        requested = check_sigma(requested)
        first = self.phase is None
        if requested != self.requested or first:
            self.t_request = t
        self.requested = requested
        if requested == 1:
            event = None
            if self.phase is Phase.ENERGY_SAVING:
                event = self._record(t, t, 0, 1, "requested")
            self.phase = Phase.DEXTEROUS
            self._waiting = ("",)
            return _DEXTEROUS if event is None else Decision(1, Target.REFERENCE, event=event)
        if self.phase in (None, Phase.DEXTEROUS):
            self.phase = Phase.ALIGNING
            self.hold_theta = x[2]
        if self.phase is Phase.ALIGNING:
            blocker = self._blocker(x, sample, probe)
            if blocker is None:
                self.phase = Phase.ENERGY_SAVING
                self._waiting = ("",)
                if first:
                    return _ENERGY_SAVING
                delayed = t > self.t_request
                reason = "aligned with the direction of travel" if delayed else "requested"
                return Decision(
                    0, Target.REFERENCE, event=self._record(self.t_request, t, 1, 0, reason)
                )
            self._waiting = blocker
            return self._aligning(sample)
        fault = self._fallback_reason(x, probe)
        if fault is None:
            return _ENERGY_SAVING
        self.phase = Phase.ALIGNING
        self.hold_theta = x[2]
        self.t_request = t
        self._waiting = (fault,)
        event = self._record(t, t, 0, 1, f"fallback: {fault}")
        decision = self._aligning(sample)
        return Decision(1, decision.target, decision.hold_theta, event)

    @property
    def waiting_for(self) -> str:
        """What a pending switch to energy-saving waits for."""
        template, *values = self._waiting
        return template.format(*values)

    def status(self) -> dict[str, Any]:
        """Requested and active mode, and the pending transition if any."""
        pending = None
        if self.phase is Phase.ALIGNING:
            pending = {
                "to": MODE_NAMES[0],
                "since": self.t_request,
                "waiting_for": self.waiting_for,
            }
        return {
            "requested": MODE_NAMES[self.requested],
            "active": MODE_NAMES[self.active],
            "pending": pending,
        }

    def _aligning(self, sample: Sample) -> Decision:
        if sample.speed >= self.limits.min_sagittal_speed:
            return _TOWARD_TRAVEL
        return Decision(1, Target.HOLD, hold_theta=self.hold_theta)

    def _record(self, t_req: float, t_act: float, old: int, new: int, reason: str) -> SwitchEvent:
        event = SwitchEvent(t_req, t_act, old, new, reason)
        self.events.append(event)
        return event

    def _blocker(
        self, x: Sequence[float], sample: Sample, probe: EnergySavingProbe
    ) -> Reason | None:
        """Why energy-saving mode cannot be activated now, or None when it can."""
        limits = self.limits
        v1, v2 = x[3], x[4]
        speed = sample.speed
        if speed < limits.min_sagittal_speed:
            return ("desired speed {:.3f} m/s >= {} m/s", speed, limits.min_sagittal_speed)
        if abs(v1) < limits.min_sagittal_speed:
            return ("|v1| = {:.3f} m/s >= {} m/s", abs(v1), limits.min_sagittal_speed)
        try:
            u3 = probe()[2]
        except SingularityError:
            return ("a regular decoupling matrix",)
        if abs(u3) > self.max_yaw_rate:
            return ("yaw rate {:.2f} rad/s <= {} rad/s", abs(u3), self.max_yaw_rate)
        peak = max(abs(w) for w in inverse(self.geometry, v1, v2, u3))
        if peak > self.max_wheel_speed:
            return ("wheel speed {:.1f} rad/s <= {} rad/s", peak, self.max_wheel_speed)
        return None

    def _fallback_reason(self, x: Sequence[float], probe: EnergySavingProbe) -> str | None:
        """Why energy-saving mode must be left now, or None."""
        limits = self.limits
        if abs(x[3]) < limits.fallback_sagittal_speed:
            return f"|v1| = {abs(x[3]):.3f} m/s below {limits.fallback_sagittal_speed} m/s"
        try:
            u3 = probe()[2]
        except SingularityError:
            return "singular decoupling matrix"
        if abs(u3) > 2.0 * self.max_yaw_rate:
            return f"yaw rate {abs(u3):.2f} rad/s above {2.0 * self.max_yaw_rate} rad/s"
        return None


class ModeController:
    """The supervisor and the law for one period: decide sigma, then the command u.

    The supervisor's look at the energy-saving command is reused when energy-saving is what it
    decides (sigma = 0 does not use the orientation reference), so the law runs once a period.
    """

    def __init__(self, law: Any, supervisor: ModeSupervisor) -> None:
        self.law = law
        self.supervisor = supervisor
        self._x: Sequence[float] = ()
        self._sample: Sample | None = None
        self._probed: list[float] | None = None

    def step(
        self, t: float, x: Sequence[float], requested: int, sample: Sample
    ) -> tuple[Decision, list[float]]:
        self._x, self._sample, self._probed = x, sample, None
        decision = self.supervisor.step(t, x, requested, sample, self._probe)
        if decision.sigma == 0 and self._probed is not None:
            return decision, self._probed
        return decision, self.law.control(
            x, decision.sigma, (sample.x, sample.y), (decision.orientation(sample),)
        )

    def _probe(self) -> list[float]:
        if self._probed is None:
            sample = self._sample
            assert sample is not None  # set by step() before the supervisor may probe
            self._probed = self.law.control(self._x, 0, (sample.x, sample.y), (sample.theta,))
        return self._probed
