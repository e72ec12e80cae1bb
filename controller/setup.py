"""Build the law, model and supervisor a scenario describes (shared by every runner)."""

from __future__ import annotations

from mecanum_hil.controller.form import ModelForm
from mecanum_hil.controller.law import OutputGains, UnifiedLaw
from mecanum_hil.controller.limits import RobotLimits
from mecanum_hil.controller.models import MecanumModel
from mecanum_hil.controller.supervisor import ModeSupervisor
from mecanum_hil.controller.trajectories import Reference
from mecanum_hil.mecanum import config

GATE_STEP = 0.05
"""The step the reference's top speed is looked for at [s]."""


def mecanum_gains(gains: config.Gains) -> OutputGains:
    """Map the scenario's gains onto eq. (control2): y1 = (x, y), y2 = theta, y3 = v2."""
    return OutputGains(
        y1=tuple((gains.position_p[k], gains.position_d[k]) for k in range(2)),
        y2=((gains.orientation,),),
        y3=((gains.transversal,),),
    )


def build_law(scenario: config.Scenario, model: ModelForm | None = None) -> UnifiedLaw:
    """The unified law on the closed-form Mecanum model (or ``model``)."""
    return UnifiedLaw(model or MecanumModel(), mecanum_gains(scenario.gains))


def build_supervisor(scenario: config.Scenario) -> ModeSupervisor:
    return ModeSupervisor(
        scenario.supervisor,
        scenario.robot.geometry,
        scenario.robot.max_wheel_speed,
        gate_yaw_rate(scenario),
    )


def gate_yaw_rate(scenario: config.Scenario) -> float:
    """``supervisor.max_yaw_rate``, or where absent the robot's own (RobotLimits.gate_yaw_rate)
    on the reference's top speed over the run [rad/s]."""
    if scenario.supervisor.max_yaw_rate is not None:
        return scenario.supervisor.max_yaw_rate
    reference = Reference(scenario.trajectory)
    steps = int(scenario.duration / GATE_STEP) + 1
    top = max(reference(k * GATE_STEP).speed for k in range(steps))
    return float(f"{RobotLimits.of(scenario).gate_yaw_rate(top):.3g}")
