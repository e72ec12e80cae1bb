"""Whether the robot followed its reference: the join's end, the periods the limits scaled
after it, the position error's RMS after it (the controller's own view: odometry against the
scenario's reference). A run that could not follow does not end 'completed'.

Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from typing import Any

from mecanum_hil.mecanum import config

QUIET = 2.0
"""How long no limit may act, the join over, for the join to have ended [s]."""
LIMITED = "limited"
"""How a run that reached its end but could not follow ended (summary.json's ended_by)."""


class Following:
    """Counts, period by period, what the limits did and how far the robot was off."""

    def __init__(self, scenario: config.Scenario) -> None:
        self.settle_time = scenario.settle_time
        self.bounds = scenario.limits
        self.join_end: float | None = None
        """The first period after which no limit acted for QUIET, the join over [s]."""
        self.join_planned_end = 0.0
        """When the last join planned ends [s]."""
        self.limited = 0
        """Periods whose demand the limits scaled, over the run."""
        self.counted = 0
        """Periods after settle_time."""
        self.limited_counted = 0
        self._quiet_since: float | None = None
        self._tentative = (0.0, 0)
        self._squares = (0.0, 0)
        """(sum of squared errors [m^2], periods) after the join's end and settle_time."""
        self._fallback = (0.0, 0)
        """The same after the planned join, for a run whose join never ended."""

    def rejoin(self, end: float) -> None:
        """A reference replaced while the run goes, joined until ``end`` [s]: the join's end
        is looked for again, and the error counts from there."""
        self.join_planned_end = end
        self.join_end, self._quiet_since = None, None
        self._fallback = (0.0, 0)

    def note(self, tau: float, limited: bool, error: float) -> None:
        """One period at reference time ``tau`` [s]: scaled or not, the position error [m]."""
        settled = tau >= self.settle_time - 1e-9
        squared = error * error
        if limited:
            self.limited += 1
        if settled:  # a join is planned within the limits: one they cut could not be followed
            self.counted += 1
            self.limited_counted += limited
            if tau >= self.join_planned_end - 1e-9:
                self._fallback = (self._fallback[0] + squared, self._fallback[1] + 1)
        if self.join_end is not None:
            if settled:
                self._squares = (self._squares[0] + squared, self._squares[1] + 1)
            return
        if limited or tau < self.join_planned_end - 1e-9:
            self._quiet_since = None
            return
        if self._quiet_since is None:
            self._quiet_since, self._tentative = tau, (0.0, 0)
        if settled:
            self._tentative = (self._tentative[0] + squared, self._tentative[1] + 1)
        if tau - self._quiet_since >= QUIET - 1e-9:
            self.join_end, self._squares = self._quiet_since, self._tentative

    @property
    def rms(self) -> float | None:
        """The error's RMS after settle_time and the join's end (after the planned join when
        it never ended) [m]; None before any such period."""
        total, count = self._squares if self.join_end is not None else self._fallback
        return math.sqrt(total / count) if count else None

    @property
    def limited_share(self) -> float:
        return self.limited_counted / self.counted if self.counted else 0.0

    def verdict(self) -> str | None:
        """Why the run could not follow, or None."""
        bounds, share, rms = self.bounds, self.limited_share, self.rms
        if share > bounds.max_limited_share:
            return (
                f"the robot could not follow: {100 * share:.1f} % of the periods after "
                f"settle_time had their demand scaled (limits.max_limited_share "
                f"{100 * bounds.max_limited_share:g} %)"
            )
        if bounds.max_rms_error is not None and rms is not None and rms > bounds.max_rms_error:
            return (
                f"the robot could not follow: the position error's RMS after the join and "
                f"settle_time is {1000 * rms:.1f} mm (limits.max_rms_error "
                f"{1000 * bounds.max_rms_error:g} mm)"
            )
        return None

    def figures(self) -> dict[str, Any]:
        return {
            "limited_commands": self.limited,
            "limited_share": self.limited_share,
            "join_end": self.join_end,
            "rms_after_join": self.rms,
        }
