"""The end of every run, on the wire: zero velocity until the wheels rest, then IDLE, confirmed.

Zero velocity is sent every period until every wheel still in closed loop reports a fresh speed
under ``controller.rest_speed`` (at most ``controller.brake_timeout``: an IDLE ODrive lets its
wheel turn free, and a robot with mass would roll on), then IDLE; the heartbeats that report
IDLE after that confirm each drive, and both frames go again every STOP_RESEND to a drive that
has not (at most ``controller.stop_timeout`` from the IDLE).

A stop begun with drives that disarmed themselves while the robot still moves brakes first
(controller/brake.py): the drives whose watchdog alone expired are armed again and every wheel
slows the measured twist to zero within the robot's limits. Whatever the stop did, its end says
the robot's last measured speed (``speed_at_end`` [m/s]) and whether it was left rolling (a
wheel still over ``controller.rest_speed``), and why.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from mecanum_hil.controller.brake import Brake, BrakePlan, moving, plan
from mecanum_hil.controller.drive_bank import DriveBank
from mecanum_hil.mecanum.kinematics import forward
from mecanum_hil.mecanum.protocol import AxisState

log = logging.getLogger(__name__)

STOP_RESEND = 0.25
"""Seconds after which a stop sends zero velocity and IDLE again to drives not yet IDLE."""
COMPLETED = "completed"
"""How a run that reached the scenario's duration ended."""
SHUTDOWN_KEYS = (
    "ended_by", "stop_commanded_at", "idle_commanded_at", "idle_confirmed", "all_idle",
    "idle_latency", "speed_at_end", "left_rolling", "rolling_reason", "brake",
)  # fmt: skip
"""The summary keys of :meth:`Shutdown.figures`."""
_IDLE = AxisState.IDLE
_CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL


class Shutdown:
    """One stop of a drive bank; ``step(t)`` each period until it returns True."""

    def __init__(self, bank: DriveBank) -> None:
        self.bank = bank
        self.stop_reason: str | None = None
        """Why a stop cut the run short; None when it ran to its end."""
        self.stop_time: float | None = None
        """When zero velocity was first sent [s]."""
        self.ended_by: str | None = None
        """The stop's reason, or COMPLETED."""
        self.idle_sent_at: float | None = None
        """When IDLE was first sent, once the wheels rested [s]."""
        self.idle_confirmed: dict[int, float] = {}
        """Node ID -> time of the first heartbeat after IDLE was sent that reported IDLE [s]."""
        self.done = False
        self._sent_at = 0.0
        self.braking: BrakePlan | None = None
        """The brake's plan, when the stop began with disarmed drives and a moving robot."""
        self.brake: Brake | None = None
        """The brake under way or done, when drives were armed again for it."""
        self._zero_from = 0.0
        """When zero velocity began to be held: the stop's start, or the brake's end [s]."""
        self.speed_at_end: float | None = None
        """The robot's last measured speed when the stop ended [m/s]."""
        self.rolling_reason: str | None = None
        """'the robot was left rolling at ... m/s: why', or None when every wheel rested."""

    @property
    def begun(self) -> bool:
        return self.stop_time is not None

    def begin(self, reason: str | None, t: float, announce: bool = True) -> bool:
        """Start the stop at time t [s] (``reason`` None: the run's normal end); False when a
        stop was under way already (its first reason is kept). ``announce``: log the reason
        (not when the caller reports it itself, an error raised on)."""
        if self.begun:
            return False
        if reason is not None:
            if announce:  # INFO: the command that ran the node reports the reason once, at its end
                log.info("safety stop at t=%.3f: %s", t, reason)
            self.stop_reason = reason
        self.ended_by = reason or COMPLETED
        self.stop_time = self._zero_from = t
        if not self.bank.commanded:
            # Nothing was armed by this host: a stop would only disturb drives that another
            # host (or nobody) commands.
            self._finish()
            return True
        self.braking = plan(self.bank, t)
        if self.braking is not None and self.braking.rearm:
            self.brake = Brake(self.bank, self.braking, t)
        else:
            self.bank.send_zero(self.bank.drives, t)
        return True

    def _at_rest(self) -> bool:
        """Whether every wheel still driven has come to rest since the stop: its drive reports
        another state than closed loop (nothing to brake), or a fresh encoder speed under
        ``controller.rest_speed``."""
        stop_time = self.stop_time
        assert stop_time is not None
        rest = self.bank.scenario.controller.rest_speed
        for drive, factor in self.bank.feedback:
            if drive.state != _CLOSED_LOOP:
                continue
            fresh = drive.encoder_at is not None and drive.encoder_at > stop_time
            if not fresh or abs(drive.velocity * factor) > rest:
                return False
        return True

    def step(self, t: float) -> bool:
        """Brake, then IDLE, then collect the drives' IDLE reports; True once the stop is done
        (every drive confirmed, or the wait ran out)."""
        if self.done:
            return True
        bank, settings = self.bank, self.bank.scenario.controller
        stop_time = self.stop_time
        assert stop_time is not None
        if self.idle_sent_at is None:
            brake = self.brake
            if brake is not None and brake.ended_at is None:
                if not brake.step(t):
                    return False
                self._zero_from = t
            if t - self._zero_from < settings.brake_timeout - 1e-9 and not self._at_rest():
                bank.send_zero(bank.drives, t)
                return False
            self.idle_sent_at = self._sent_at = t
            bank.send_zero(bank.drives, t)
            bank.send_idle(bank.drives, t)
            return False
        waiting = []
        for node, drive in bank.drives.items():
            if node in self.idle_confirmed:
                continue
            heard = drive.heartbeat_at
            if heard is not None and heard > self.idle_sent_at and drive.state == _IDLE:
                self.idle_confirmed[node] = heard
            else:
                waiting.append(node)
        if not waiting or t - self.idle_sent_at >= settings.stop_timeout - 1e-9:
            self._finish()
            # A drive never heard from (a failed start-up names it) cannot have armed.
            known = [n for n in waiting if bank.drives[n].heartbeat_at is not None]
            if known:  # summary.json's idle_confirmed and the command's last line say it too
                names = ", ".join(bank.label(n) for n in known)
                log.info("no IDLE heartbeat from node ID(s) %s after the stop", names)
            return True
        if t - self._sent_at >= STOP_RESEND - 1e-9:
            self._sent_at = t
            bank.send_zero(waiting, t)
            bank.send_idle(waiting, t)
        return False

    def _finish(self) -> None:
        """The stop is over: the robot's last measured speed, and whether it was left rolling."""
        self.done = True
        bank = self.bank
        vx, vy, _ = forward(bank.scenario.robot.geometry, *bank.wheel_speeds())
        self.speed_at_end = math.hypot(vx, vy)
        if not moving(bank):
            return
        braking, brake = self.braking, self.brake
        if brake is not None and brake.failed is not None:
            why = brake.failed
        elif braking is not None and braking.refused is not None:
            why = braking.refused
        elif any(d.state != AxisState.CLOSED_LOOP_CONTROL for d in bank.drives.values()):
            why = "drives disarmed, their wheels free"
        else:
            why = "wheels still turning when IDLE was sent"
        self.rolling_reason = f"the robot was left rolling at {self.speed_at_end:.2f} m/s: {why}"
        log.info("%s", self.rolling_reason)

    def figures(self) -> dict[str, Any]:
        """How the run ended, on the wire: which drives reported IDLE after the stop, when."""
        bank, stop_time = self.bank, self.stop_time
        confirmed = {bank.wheel_of[node].key: self.idle_confirmed.get(node) for node in bank.drives}
        everyone = stop_time is not None and len(self.idle_confirmed) == len(bank.drives)
        latency = None
        if everyone and stop_time is not None:
            latency = max(self.idle_confirmed.values()) - stop_time
        return {
            "ended_by": self.ended_by,
            "stop_commanded_at": stop_time,
            "idle_commanded_at": self.idle_sent_at,
            "idle_confirmed": confirmed,
            "all_idle": everyone,
            "idle_latency": latency,
            "speed_at_end": self.speed_at_end,
            "left_rolling": self.rolling_reason is not None,
            "rolling_reason": self.rolling_reason,
            "brake": self.brake.figures() if self.brake is not None else None,
        }
