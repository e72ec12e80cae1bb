"""Each drive's encoder against itself: its position must follow the integral of its velocity.

A drive's Get_Encoder_Estimates carries two figures of one wheel, its position and its velocity.
Its cyclic frames are at least T = ``drive.encoder_period`` apart on the drive's clock (more
where frames were lost), so between two frames the position moves at least the trapezoid of
their velocities over T, to within

    allowed lag = 3 counts + 1/2 |v_mean| T + 1/2 T |v1 - v0|   [rev]

the encoder's quantization at both ends with a count to spare, half a frame's travel, and the
trapezoid's error where the acceleration changes within the interval (|a| T ~ |v1 - v0|). The
host's arrival times are not used: on a loaded host frames arrive late and together, and the
travel they imply is not the drive's. An encoder whose position stops while its velocity stays
live (its counts frozen, the velocity from another source) lags by a whole frame's travel.

An interval that lags beyond it once or twice is a damaged or duplicated frame (a value
corrupted within the plausible takes two intervals); ``CONFIRMATIONS`` intervals in a row stop
the robot (``controller.encoder_check``). A frame repeated unchanged, position and velocity,
while the wheel should move (its velocity says so, or a command that moved by more than
``COMMAND_SPAN`` with ``REPEATS`` frames and the drive's round trip since: time for the command to
reach it and for the frames it changes to come back) is a frozen frame: an encoder moving at any
speed gives another float every frame.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from mecanum_hil.mecanum import config

log = logging.getLogger(__name__)

CONFIRMATIONS = 3
"""Intervals in a row whose position misses its velocity's integral before a drive is named."""
REPEATS = 3
"""Frames in a row repeated unchanged, while the wheel should move, that name a frozen frame."""
COMMAND_SPAN = 0.5
"""How far the commanded speed must move while frames repeat, at rest, to name a frozen frame
[rev/s]: a wheel at rest (held by its friction under a small command) repeats its frames too."""
QUANTIZATION_COUNTS = 3.0
"""The position's tolerance at rest [counts]: a count at each end and one to spare."""


@dataclass
class EncoderTrack:
    """What the check holds of one drive (host times [s], motor units [rev], [rev/s])."""

    at: float | None = None
    position: float = 0.0
    velocity: float = 0.0
    misses: int = 0
    """Intervals in a row whose position missed the integral."""
    moved: float = 0.0
    """How far the position moved over those intervals [rev]."""
    integral: float = 0.0
    """How far the velocity's integral says it should have [rev]."""
    repeats: int = 0
    """Frames in a row identical to the one before."""
    repeated_for: float = 0.0
    """How long they span [s]."""
    command_low: float = 0.0
    command_high: float = 0.0
    """The smallest and largest speed commanded while they repeat [rev/s]."""
    commanded_repeats: int = 0
    commanded_for: float | None = None
    """Frames repeated, and for how long [s], since the command first moved by COMMAND_SPAN
    while they repeat (None: it has not)."""
    response: float = 0.0
    """The drive's measured round trip [s]: a command reaches it half of it after it is sent,
    and the frame it changes reaches the host the other half later."""
    warned: bool = False


class EncoderCheck:
    """Fed every encoder frame the host accepts; says which drive's encoder is inconsistent."""

    def __init__(self, scenario: config.Scenario, label: Callable[[int], str] = str) -> None:
        """``label``: how a drive is named in a warning (its node ID and wheel)."""
        self.label = label
        self.mode = scenario.controller.encoder_check
        self.count = 1.0 / scenario.drive.counts_per_rev
        """One encoder count [rev]."""
        drive, settings = scenario.drive, scenario.controller
        self.frame_period = 0.0 if settings.encoder_polling else drive.encoder_period
        """The least time between two of a drive's frames, on its clock [s]: its cyclic rate's
        (drive.encoder_period); frames polled by RTR come at any time (0: the position is not
        checked, the repeated frames are)."""
        self.tracks: dict[int, EncoderTrack] = {}
        self.verdict: tuple[int, str] | None = None
        """(node, why) of the first drive found inconsistent, while the mode stops."""
        self.worst = 0.0
        """The largest share of its tolerance an interval's miss reached [-]."""

    def sample(
        self,
        node: int,
        t: float,
        position: float,
        velocity: float,
        command: float,
        response: float | None = None,
    ) -> None:
        """One frame of ``node`` received at t [s]: Pos_Estimate [rev], Vel_Estimate [rev/s];
        ``command``: the speed last commanded to it [rev/s]; ``response``: its measured round
        trip [s], if known."""
        if self.mode == "off":
            return
        track = self.tracks.setdefault(node, EncoderTrack())
        track.response = response or 0.0
        if track.at is None or t <= track.at:
            # The first frame, or one that arrived with the one before in the same read: the
            # interval runs from the frame before them.
            if track.at is None:
                track.at = t
            track.position, track.velocity = position, velocity
            return
        dt = t - track.at
        v0, p0 = track.velocity, track.position
        self._repeats(track, position == p0 and velocity == v0, dt, command)
        frame = self.frame_period
        mean = 0.5 * (v0 + velocity)
        travel = mean * frame  # the least the position moves between two frames
        moved = position - p0
        allowed = (
            QUANTIZATION_COUNTS * self.count + 0.5 * abs(travel) + 0.5 * frame * abs(velocity - v0)
        )
        lag = abs(travel) - math.copysign(1.0, travel) * moved if travel else 0.0
        share = lag / allowed
        self.worst = max(self.worst, share)
        if share > 1.0:
            track.misses += 1
            track.moved += moved
            track.integral += 0.5 * (v0 + velocity) * dt
        else:
            track.misses = 0
            track.moved = track.integral = 0.0
        track.at, track.position, track.velocity = t, position, velocity
        why = self._why(track, velocity)
        if why is not None:
            self._found(node, track, why)

    def _repeats(self, track: EncoderTrack, same: bool, dt: float, command: float) -> None:
        if not same:
            track.repeats = 0
            track.repeated_for = 0.0
            track.commanded_repeats, track.commanded_for = 0, None
            return
        if track.repeats == 0:
            track.command_low = track.command_high = command
        track.repeats += 1
        track.repeated_for += dt
        track.command_low = min(track.command_low, command)
        track.command_high = max(track.command_high, command)
        if track.commanded_for is not None:
            track.commanded_repeats += 1
            track.commanded_for += dt
        elif track.command_high - track.command_low > COMMAND_SPAN:
            track.commanded_for = 0.0

    def _why(self, track: EncoderTrack, velocity: float) -> str | None:
        """The likely cause of what the track shows, or None while it is consistent."""
        count = self.count
        if track.repeats >= REPEATS:
            span = track.repeated_for
            moving = abs(velocity) * self.frame_period * track.repeats > QUANTIZATION_COUNTS * count
            # the wheel must have had the command that moved by COMMAND_SPAN, and the frames
            # that answer it: REPEATS frames and the round trip since
            commanded = (
                track.commanded_for is not None
                and track.commanded_repeats >= REPEATS
                and track.commanded_for >= track.response
            )
            if moving or commanded:
                return (
                    f"its Get_Encoder_Estimates frame frozen: the same position "
                    f"({track.position:.4f} rev) and velocity ({velocity:.3f} rev/s) repeated "
                    f"for {track.repeats} frames ({1000 * span:.0f} ms) while its commanded "
                    f"speed went {track.command_low:.3f} to {track.command_high:.3f} rev/s"
                )
        if track.misses >= CONFIRMATIONS and track.repeats < track.misses:
            moved, integral = track.moved, track.integral
            if abs(moved) <= QUANTIZATION_COUNTS * count:
                return (
                    f"encoder position frozen while its velocity is live: the position moved "
                    f"{moved:.4f} rev in {track.misses} frames, its velocity says {integral:.4f}"
                )
            return (
                f"encoder position lags its velocity: it moved {moved:.4f} rev in "
                f"{track.misses} frames, its velocity says {integral:.4f} (an encoder slipping "
                "on its shaft, or losing counts)"
            )
        return None

    def _found(self, node: int, track: EncoderTrack, why: str) -> None:
        if self.mode == "stop":
            if self.verdict is None:
                self.verdict = (node, why)
        elif not track.warned:
            track.warned = True
            log.warning("drive node %s: %s (controller.encoder_check: warn)", self.label(node), why)
