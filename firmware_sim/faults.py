"""The faults the simulated drives and robot carry, as they would arrive on a real robot.

From the scenario's ``faults`` section (mecanum/config.py):

- ``plant``: the robot the drives move is built otherwise than ``robot`` says (a wheel turning
  the other way from its motor, another wheel radius): :func:`simulated_robot`;
- ``encoder_freeze``: one drive's Get_Encoder_Estimates position (or its whole frame) held
  from a time on: :class:`EncoderFreeze`;
- ``foreign``: another device's heartbeats on the bus: :class:`ForeignHeartbeats`;
- ``patch`` and ``push``: the floor's friction lower inside a disc, a force on the body:
  :class:`FloorAndPush` (the dynamic plant's forces).

Nothing here acts where the section does not ask for it: the plant's figures are unchanged.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.loads import wheel_position
from mecanum_hil.mecanum.protocol import AxisState

if TYPE_CHECKING:
    from mecanum_hil.firmware_sim.mechanics.vehicle import Vehicle


def simulated_robot(scenario: config.Scenario) -> config.Scenario:
    """The scenario whose ``robot`` is the one the plant is built as: ``faults.plant``'s
    reversed wheel and wheel radius in place of the scenario's (``scenario`` itself without)."""
    faults = scenario.faults
    plant = faults.plant if faults is not None else None
    if plant is None or (plant.reversed_wheel is None and plant.wheel_radius is None):
        return scenario
    robot = scenario.robot
    update: dict[str, object] = {}
    if plant.wheel_radius is not None:
        update["wheel_radius"] = plant.wheel_radius
    if plant.reversed_wheel is not None:
        directions = dict(robot.directions)
        directions[plant.reversed_wheel] = -directions[plant.reversed_wheel]
        update["directions"] = directions
    return scenario.model_copy(update={"robot": robot.model_copy(update=update)})


class EncoderFreeze:
    """``faults.encoder_freeze``: the values of the first frame the drive sends at or after
    ``at`` are held in every later one (the position alone, or the whole frame)."""

    def __init__(self, spec: config.EncoderFreeze, node: int) -> None:
        self.spec = spec
        self.node = node
        self.held: dict[str, float] | None = None
        """The frame's signals as they froze (None before)."""
        self.frozen_frames = 0
        """Frames sent with frozen values."""

    def signals(self, node: int, signals: dict[str, float], t: float) -> dict[str, float]:
        """The Get_Encoder_Estimates signals ``node`` sends at t [s]."""
        if node != self.node or t < self.spec.at - 1e-12:
            return signals
        if self.held is None:
            self.held = dict(signals)
            return signals
        self.frozen_frames += 1
        if self.spec.what == "frame":
            return dict(self.held)
        return {**signals, "Pos_Estimate": self.held["Pos_Estimate"]}


HEARTBEAT_SIGNALS = {
    "Axis_Error": 0,
    "Axis_State": int(AxisState.IDLE),
    "Procedure_Result": 0,
    "Trajectory_Done_Flag": 0,
}
"""What the foreign device's heartbeat says: an idle axis without errors."""


class ForeignHeartbeats:
    """``faults.foreign``: heartbeats of a node not the robot's, ``rate`` a second from ``at``
    on, each sent at the first physics step at or after its time."""

    def __init__(self, spec: config.ForeignDevice) -> None:
        self.spec = spec
        self.sent = 0

    def due(self, t: float) -> int:
        """How many heartbeats are to go out at t [s] (the ones whose time has come)."""
        spec = self.spec
        if t < spec.at - 1e-12:
            return 0
        total = math.floor((t - spec.at) * spec.rate + 1e-9) + 1
        count = total - self.sent
        self.sent = total
        return count


class FloorAndPush:
    """``faults.patch`` and ``faults.push`` on the dynamic plant: each step, each wheel's grip
    is mu N of the floor under its contact, and the push's force is on the body while it
    lasts."""

    def __init__(self, scenario: config.Scenario, vehicle: Vehicle) -> None:
        faults = scenario.faults
        assert faults is not None
        self.patch = faults.patch
        self.push = faults.push
        self.vehicle = vehicle
        robot = simulated_robot(scenario).robot
        self.offsets = [wheel_position(robot, w) for w in WHEELS]
        """Each contact from the centre of the wheels, body frame [m]."""
        self.nominal = vehicle.grips()
        """mu N of each wheel on the plain floor [N]."""
        mu = scenario.plant.friction_coefficient
        patch = self.patch
        self.patched = (
            [] if patch is None else [g * patch.friction_coefficient / mu for g in self.nominal]
        )
        """mu N of each wheel on the patch [N]."""
        self.on_patch = [False] * len(WHEELS)
        self.pushed = False

    def apply(self, t: float) -> None:
        """Set the vehicle's grips and push for the step that ends at t [s]."""
        vehicle, patch, push = self.vehicle, self.patch, self.push
        if patch is not None and t >= patch.at - 1e-12:
            x, y, theta = vehicle.pose
            c, s = math.cos(theta), math.sin(theta)
            cx, cy = patch.center
            for i, (bx, by) in enumerate(self.offsets):
                wx, wy = x + c * bx - s * by, y + s * bx + c * by
                inside = math.hypot(wx - cx, wy - cy) <= patch.radius
                if inside != self.on_patch[i]:
                    self.on_patch[i] = inside
                    vehicle.set_grip(i, self.patched[i] if inside else self.nominal[i])
        if push is not None:
            active = push.at - 1e-12 <= t < push.at + push.duration - 1e-12
            if active != self.pushed:
                self.pushed = active
                vehicle.push = push.force if active else None
