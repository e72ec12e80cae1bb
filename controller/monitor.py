"""What stops a running robot: the drives' own reports, their silence, and wheels that do not
do what they are told.

The fault monitor checks each period that every drive's encoder data are fresh
(``controller.stale_periods``), that it still sends heartbeats (``controller.heartbeat_timeout``)
and that no ``controller.fault_confirmations`` heartbeats in a row report an error or a state
other than closed loop. The wheel watch compares each wheel's measured speed with what the
drive model (controller/drive_model.py, the drives' measured lag and ramp) predicts from the
commands sent: a drive armed in another control mode, a wheel held by a fault, another host
commanding the drive, all look alike from here, as a wheel that stays away from its model for
``controller.watch_periods`` periods by more than ``controller.watch_speed_error``. A scenario
whose robot is disturbed (its ``noise``: the paper's noise on u, whose integral moves the body's
velocity off the commanded one) moves all four wheels off their models as one body twist that
drifts without bound but no faster than the noise: the watch follows that twist at the noise's
bounded rate and counts only the departure it leaves (:class:`Disturbance`). Each
drive's encoder is checked against itself (controller/encoder_check.py): its position must
follow the integral of its velocity, and its frames must not repeat while the wheel moves.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from mecanum_hil.controller.drive_bank import DriveBank, state_name
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, forward, inverse
from mecanum_hil.mecanum.noise import stationary_std
from mecanum_hil.mecanum.protocol import AxisState, error_names

REVERSED_SHARE = 0.25
"""A wheel is named reversed when its speed turned back leaves at most this share of the
encoders' disagreement [-]: a wheel that slips or is dragged is not turned exactly around."""
REVERSED_NEARER = 0.5
"""... and brings the four at least this much nearer [-] the wheel speeds the reference's motion
asks for (a start on the path in Simulation 1: 0.33 for the reversed wheel, over 1 for the
others, whose reversal the disagreement alone does not rule out in near-straight motion)."""
NOISE_SIGMAS = 5.0
"""How many of the noise's standard deviations bound its size [-]: each component of n is a
Gaussian process of correlation time 1/k (10 s for the paper's k), so a run of minutes draws a
few dozen independent values; 5 sigma is exceeded once in 1.7 million."""


def fault(bank: DriveBank, t: float) -> str | None:
    """Why the robot must stop now, or None."""
    settings = bank.scenario.controller
    stale_after = settings.stale_periods * bank.period
    for node, drive in bank.drives.items():
        if drive.rebooted_at is not None:
            return bank.reboot_reason(node)
    for node, drive in bank.drives.items():
        if drive.heartbeat_at is not None and t - drive.heartbeat_at > settings.heartbeat_timeout:
            silence = 1000 * (t - drive.heartbeat_at)
            return f"drive node {bank.label(node)} silent: no heartbeat for {silence:.0f} ms"
        confirmed = drive.fault_reports >= settings.fault_confirmations
        if confirmed and (drive.errors or drive.state != AxisState.CLOSED_LOOP_CONTROL):
            return (
                f"drive node {bank.label(node)} reports {state_name(drive.state)}, "
                f"errors {error_names(drive.errors)}"
            )
        if drive.encoder_at is None or t - drive.encoder_at > stale_after + 1e-9:
            age = math.inf if drive.encoder_at is None else t - drive.encoder_at
            return f"stale encoder data from node {bank.label(node)}: {1000 * age:.0f} ms old"
    verdict = bank.encoder_check.verdict
    if verdict is not None:
        node, why = verdict
        return f"drive node {bank.label(node)}: {why}"
    return None


class Disturbance:
    """The body velocity the scenario's noise has added to the commanded one, as the wheels'
    common departure from their models shows it.

    The noise n on u = (v1', v2', theta'') moves the body's velocity by its integral (v1, v2)
    and the yaw rate by n3 itself (mecanum/noise.py, ``VelocityDisturbance``). The integral is a
    random walk (its spread grows as the square root of time: 0.37 m/s after 8 s for the
    paper's q = 0.4, k = 0.1 sampled at 1 ms), so no bound on the departure holds for a whole
    run; but it moves no faster than n, whose size is bounded by ``NOISE_SIGMAS`` times its
    stationary deviation (0.028 m/s^2 for the paper's). The estimate follows the wheels' common
    departure (its twist, the forward kinematics of the four) no faster than that bound, so a
    wheel that leaves its model at once (held, loose, another control mode) is not followed:
    in the watch's 25 periods the estimate moves 0.035 m/s, 0.7 rad/s at the paper's wheel,
    against the watch's 4 rad/s. n3 is not followed: it is bounded, not integrated (5 sigma:
    0.14 rad/s, 1 rad/s at a wheel of the paper's robot), and counts against the bound. Without
    noise the estimate stays zero and the watch is as before."""

    def __init__(self, scenario: config.Scenario, period: float) -> None:
        noise = scenario.noise
        sigma = 0.0
        if noise is not None:
            sigma = stationary_std(noise.q, noise.k, noise.model, noise.step)
        self.step = NOISE_SIGMAS * sigma * period
        """The most the noise moves the body's velocity in one period [m/s]."""
        self.geometry = scenario.robot.geometry
        self.velocity = (0.0, 0.0)
        """The body velocity (v1, v2) the noise is taken to have added [m/s]."""

    def left(self, offsets: Sequence[float]) -> Sequence[float]:
        """The wheels' departures from their models [rad/s] less what the estimate, moved
        toward their common twist by one period's step, explains."""
        step = self.step
        if step == 0.0:
            return offsets
        d1, d2, _ = forward(self.geometry, *offsets)
        e1, e2 = self.velocity
        e1 += max(-step, min(step, d1 - e1))
        e2 += max(-step, min(step, d2 - e2))
        self.velocity = (e1, e2)
        explained = inverse(self.geometry, e1, e2, 0.0)
        return [o - e for o, e in zip(offsets, explained, strict=True)]


class WheelWatch:
    """Counts, per wheel, the periods in a row its speed stays away from the model's (less the
    departure the scenario's noise explains: :class:`Disturbance`)."""

    def __init__(self, bank: DriveBank) -> None:
        settings = bank.scenario.controller
        self.bank = bank
        self.disturbance = Disturbance(bank.scenario, bank.period)
        self.bound = settings.watch_speed_error
        self.periods = settings.watch_periods
        self.counts = [0] * len(WHEELS)
        self.largest = [0.0] * len(WHEELS)
        """The largest departure each wheel showed [rad/s] (summary: ``wheel_watch``)."""
        self._measured: Sequence[float] = (0.0,) * len(WHEELS)
        self._offsets: Sequence[float] = (0.0,) * len(WHEELS)

    def check(self, measured: Sequence[float], offsets: Sequence[float]) -> str | None:
        """One period: ``measured`` wheel speeds [rad/s] and their departures from the model's
        ``offsets`` [rad/s]; the reason to stop, or None."""
        if self.bound is None:
            return None
        offsets = self.disturbance.left(offsets)
        self._measured, self._offsets = measured, offsets
        for i, offset in enumerate(offsets):
            size = abs(offset)
            if size > self.largest[i]:
                self.largest[i] = size
            self.counts[i] = self.counts[i] + 1 if size > self.bound else 0
        for i, count in enumerate(self.counts):
            if count >= self.periods:
                return self.reason(i, f"for {self.periods} periods")
        return None

    def departing(self) -> int | None:
        """The wheel (index) away from its model for the most periods in a row now, or None:
        the likely cause when another check stops the robot first."""
        longest = max(self.counts)
        return self.counts.index(longest) if longest > 0 else None

    def reason(self, i: int, how_long: str) -> str:
        node, _ = self.bank.targets[i]
        measured, offset = self._measured[i], self._offsets[i]
        return (
            f"drive node {self.bank.label(node)} does not follow its commands: "
            f"{measured:.2f} rad/s measured against {measured - offset:.2f} expected {how_long} "
            "(a drive in another control mode or with other limits, a wheel held or loose, or "
            "another host commanding the drive)"
        )

    def figures(self) -> dict[str, float]:
        """Wheel -> the largest departure from the model seen [rad/s]."""
        return {w.key: round(self.largest[i], 6) for i, w in enumerate(WHEELS)}


class SlipWatch:
    """The distance the encoders disagree by: slip, which the odometry cannot see.

    The wheels of a rigid robot whose rollers grip turn as the inverse kinematics of one twist,
    so FL + FR = RR + RL (the one combination the forward kinematics discards). Rollers that
    slip break it: ``r / 4 |FL + FR - RR - RL|`` [m/s], integrated, is distance the wheels
    slipped, which no odometry from these encoders can account for. More than
    ``controller.slip_limit`` of it within ``controller.slip_window`` stops the robot: slip
    comes in bursts (a held or dragged wheel, a start that asks more than the floor gives),
    while wheels whose radii differ by a little disagree steadily at a rate proportional to
    speed (1 % on one wheel: 2.5 mm/s at 1 m/s), which a limit over the whole run would take
    for slip within seconds. A motor turned against ``robot.directions`` on a robot already
    rolling shows here first: its encoder reads its wheel's speed reversed, the four disagree at
    once, and they agree again with that one speed's sign turned back; the stop then names it.
    """

    def __init__(self, bank: DriveBank) -> None:
        scenario = bank.scenario
        self.bank = bank
        self.limit = scenario.controller.slip_limit
        self.window = scenario.controller.slip_window
        self.scale = scenario.robot.wheel_radius / 4.0
        self.disagreement = 0.0
        """[m] over the run so far."""
        self.worst = 0.0
        """The most [m] within one window so far."""
        self._recent: deque[tuple[float, float]] = deque()
        """(sample time [s], distance [m]) of the samples within the window."""
        self._in_window = 0.0
        self._sampled_at: float | None = None
        self._last_rate = 0.0
        self._last_measured: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.intended: Sequence[float] | None = None
        """The wheel speeds [rad/s] the reference's motion asks for now (the node sets them
        each period), which name a reversed motor's wheel."""

    def check(self, measured: Sequence[float]) -> str | None:
        """One period's measured wheel speeds [rad/s]; the reason to stop, or None.

        Only speeds the four drives sampled at one instant are compared (the drives sample
        together; a lost or late frame leaves one wheel's speed older than the others', which
        is not slip), and each such instant once, over the time since the last one. Slip lasts:
        a rate counts only as far as the sample before showed it too, in the same sense, so a
        single damaged speed that passed the plausibility checks is not taken for slip.
        """
        times = [drive.encoder_at for drive, _ in self.bank.feedback]
        at = times[0]
        if at is None or any(t != at for t in times) or at == self._sampled_at:
            return None
        fl, fr, rr, rl = measured
        rate = self.scale * (fl + fr - rr - rl)
        if self._sampled_at is not None and rate * self._last_rate > 0.0:
            lasting = min(abs(rate), abs(self._last_rate))
            distance = lasting * (at - self._sampled_at)
            self.disagreement += distance
            self._recent.append((at, distance))
            self._in_window += distance
        recent = self._recent
        while recent and recent[0][0] <= at - self.window:
            self._in_window -= recent.popleft()[1]
        if not recent:
            self._in_window = 0.0  # no rounding left over from what was taken out
        self.worst = max(self.worst, self._in_window)
        self._sampled_at, self._last_rate = at, rate
        self._last_measured = tuple(measured)
        if self.limit is not None and self._in_window > self.limit:
            disagree = f"the encoders disagree by {1000 * self._in_window:.0f} mm within "
            disagree += f"{self.window:g} s (controller.slip_limit {1000 * self.limit:g} mm)"
            node = self.reversed_node()
            if node is not None:
                wheel = self.bank.wheel_of[node].key
                return (
                    f"drive node {self.bank.label(node)}: wheel {wheel} turns against "
                    f"robot.directions (a reversed motor?): {disagree}, and agree with its "
                    "speed reversed"
                )
            lost = "the odometry no longer knows where the robot is"
            return f"the wheels slipped: {disagree}: {lost}"
        return None

    def reversed_node(self, share: float = REVERSED_SHARE) -> int | None:
        """The node of the wheel whose speed, reversed in the last measured speeds, leaves at
        most ``share`` of their disagreement and brings them nearer the ``intended`` speeds by
        half at least (the one nearest those when several do); None when none does.

        One reversed speed is not enough: in straight motion all four turn alike, and turning
        back a wheel of the other axle instead also makes the four agree, on a spin or a
        sideways motion nobody asked for. The reference's motion tells them apart (not the
        commands: they answer an odometry the reversed reading has already turned)."""
        measured, intended = self._last_measured, self.intended
        signs = (1.0, 1.0, -1.0, -1.0)  # FL + FR - RR - RL: the combination slip breaks
        disagreement = sum(sign * speed for sign, speed in zip(signs, measured, strict=True))
        if intended is None or disagreement == 0.0:
            return None
        best, best_away = None, REVERSED_NEARER * math.dist(measured, intended)
        for i, speed in enumerate(measured):
            if abs(disagreement - 2.0 * signs[i] * speed) > share * abs(disagreement):
                continue  # turned back, it leaves the four disagreeing
            turned = [-m if j == i else m for j, m in enumerate(measured)]
            if math.dist(turned, intended) <= best_away:
                best, best_away = i, math.dist(turned, intended)
        return None if best is None else self.bank.scenario.robot.node_id(WHEELS[best])
