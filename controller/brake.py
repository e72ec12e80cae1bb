"""The stop's brake for drives that disarmed while the robot still moves.

A drive whose watchdog expired (the bus stalled for longer than ``drive.watchdog_timeout``)
disarms itself: IDLE, its motor free, and a robot with mass rolls on (a circle at 1.1 m/s
coasted 0.74 m with all four drives so). ODrive 0.6 arms such a drive again on Clear_Errors then
Set_Axis_State CLOSED_LOOP_CONTROL, the velocity setpoint taken from its encoder's speed, and
its control and input modes and limits kept (only a reboot loses them). The brake does that for
every disarmed drive whose sole error is WATCHDOG_TIMER_EXPIRED, and commands every wheel the
rigid twist the four measured wheel speeds fit best (the forward kinematics, then the inverse),
scaled as a whole from 1 to 0 over

    T = |v| / a + |w| / alpha    [s]

with a and alpha the body and yaw accelerations the floor's grip, the drives' ramp and their
torque give from :class:`~controller.limits.RobotLimits` (their sum: a twist that both
translates and turns asks the grip for both). The wheels so keep the robot's direction of
motion while they slow down together, as one rigid body.

A drive that reports another error (an overspeed, a motor or encoder fault: perhaps the very
encoder the twist is measured from), or one that does not report closed loop within
``controller.heartbeat_timeout`` of the request, is not braked with: the robot's deceleration
would be asked of the grip of the others' wheels alone. The stop then goes on as every stop,
and says that the robot was left rolling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.controller.drive_bank import DriveBank
from mecanum_hil.controller.limits import RobotLimits
from mecanum_hil.mecanum.kinematics import forward, inverse
from mecanum_hil.mecanum.protocol import AxisError, AxisState, Command, error_names

WATCHDOG = int(AxisError.WATCHDOG_TIMER_EXPIRED)
REARM_RESEND = 0.1
"""Seconds after which Clear_Errors and CLOSED_LOOP_CONTROL go again to a drive whose heartbeat
has not reported closed loop since the brake began (a frame lost to the stall's end)."""
_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL


@dataclass(frozen=True)
class BrakePlan:
    """What a stop begun with disarmed drives and a moving robot does about them."""

    rearm: tuple[int, ...]
    """The drives armed again (node IDs); empty when the brake was refused."""
    twist: tuple[float, float, float]
    """The measured twist braked from (vx [m/s], vy [m/s], wz [rad/s])."""
    duration: float
    """T [s]: how long the twist takes to zero."""
    refused: str | None
    """Why the robot is not braked (a drive with another error), or None."""

    @property
    def speed(self) -> float:
        """The robot's speed when the stop began [m/s]."""
        return math.hypot(self.twist[0], self.twist[1])


def moving(bank: DriveBank) -> bool:
    """Whether any wheel's last measured speed is above ``controller.rest_speed`` [rad/s]."""
    rest = bank.scenario.controller.rest_speed
    return any(abs(speed) > rest for speed in bank.wheel_speeds())


def plan(bank: DriveBank, t: float) -> BrakePlan | None:
    """The brake for a stop begun at t [s]; None when every drive is armed (the stop's zero
    velocity brakes), or the robot rests, or its speed is unknown (stale encoder data)."""
    settings = bank.scenario.controller
    disarmed = [n for n, d in bank.drives.items() if d.state != _CLOSED_LOOP]
    if not disarmed or not moving(bank):
        return None
    stale_after = settings.stale_periods * bank.period
    for drive, _ in bank.feedback:
        if drive.encoder_at is None or t - drive.encoder_at > stale_after + 1e-9:
            return None
    geometry = bank.scenario.robot.geometry
    twist = forward(geometry, *bank.wheel_speeds())
    others = [n for n in disarmed if bank.drives[n].errors != WATCHDOG]
    if others:
        named = ", ".join(
            f"node {bank.label(n)} reports errors {error_names(bank.drives[n].errors)}"
            for n in others
        )
        return BrakePlan((), twist, 0.0, f"{named}: not armed again to brake")
    limits = RobotLimits.of(bank.scenario)
    duration = math.hypot(twist[0], twist[1]) / limits.acceleration()
    duration += abs(twist[2]) / limits.yaw_acceleration()
    return BrakePlan(tuple(disarmed), twist, duration, None)


class Brake:
    """Arms the watchdog-disarmed drives again and slows the measured twist to zero."""

    def __init__(self, bank: DriveBank, braking: BrakePlan, t: float) -> None:
        self.bank = bank
        self.plan = braking
        self.started = t
        """When the drives were asked to arm again [s]."""
        self.failed: str | None = None
        """Why the brake gave up (a drive that did not arm again), or None."""
        self.ended_at: float | None = None
        """When the twist reached zero, or the brake gave up [s]."""
        self._armed_at = t
        self._arm(braking.rearm)
        self._command(t)

    def _arm(self, nodes: tuple[int, ...] | list[int]) -> None:
        """Clear_Errors, then Set_Axis_State CLOSED_LOOP_CONTROL, to each of ``nodes``."""
        self.bank.send_each(nodes, Command.CLEAR_ERRORS, {"Identify": 0})
        state = {"Axis_Requested_State": int(_CLOSED_LOOP)}
        self.bank.send_each(nodes, Command.SET_AXIS_STATE, state)

    def _command(self, t: float) -> None:
        """Every wheel the twist scaled to t [s] (zero from T on)."""
        duration = self.plan.duration
        scale = 0.0 if duration <= 0.0 else max(0.0, 1.0 - (t - self.started) / duration)
        vx, vy, wz = self.plan.twist
        wheels = inverse(self.bank.scenario.robot.geometry, scale * vx, scale * vy, scale * wz)
        self.bank.send_wheels_each(wheels, t)

    def step(self, t: float) -> bool:
        """One period of braking; True once it is over: the twist at zero with every drive
        reporting closed loop since it was asked to, or a drive that did not within
        ``controller.heartbeat_timeout`` (the brake gives up)."""
        if self.ended_at is not None:
            return True
        bank, started = self.bank, self.started
        late = [
            n
            for n in self.plan.rearm
            if bank.drives[n].state != _CLOSED_LOOP
            or (bank.drives[n].heartbeat_at or -math.inf) <= started
        ]
        if late and t - self._armed_at >= REARM_RESEND - 1e-9:
            self._armed_at = t
            self._arm(late)
        self._command(t)
        wait = bank.scenario.controller.heartbeat_timeout
        if late and t - started >= wait - 1e-9:
            names = ", ".join(bank.label(n) for n in late)
            self.failed = f"node {names} did not arm again within {wait:g} s"
        elif late or t - started < self.plan.duration - 1e-9:
            return False
        self.ended_at = t
        return True

    def figures(self) -> dict[str, object]:
        """summary.json's ``brake``: which wheels were armed again, from what speed, how long."""
        braking = self.plan
        return {
            "rearmed": [self.bank.wheel_of[n].key for n in braking.rearm],
            "from_speed": round(braking.speed, 6),
            "from_yaw_rate": round(braking.twist[2], 6),
            "duration": round(braking.duration, 6),
            "ended_at": self.ended_at,
            "failed": self.failed,
        }
