"""The drivetrain the four axes drive: what their torques do to the wheels and to the robot.

An axis computes, each physics step, the torque law its controller applies (:class:`TorqueLaw`);
a drivetrain advances the four wheels and the robot over the step under the four laws together,
and the axes read their motor's speed and angle back from it (the encoders measure the wheels,
never the body). Two models, chosen by ``plant.model``:

- ``kinematic`` (:mod:`.kinematic`): each wheel follows its loop's target through the ideal
  loop's lag, and the robot moves by the forward kinematics of the wheels: the exact model the
  controller compensates;
- ``dynamic`` (:mod:`.vehicle`): a rigid body on four Mecanum wheels whose rollers grip the
  floor through Coulomb friction (:mod:`.contact`): the lag, the slip and the energy follow.

Motor units at this interface: [rev], [rev/s], [Nm]; SI inside the models.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.noise import VelocityDisturbance

TWO_PI = 2.0 * math.pi


@dataclass(slots=True)
class TorqueLaw:
    """What one axis's controller does over a step.

    Powered: the motor makes ``tau = clamp(offset + gain * w, -limit, limit)`` [Nm], w its speed
    at the end of the step [rev/s] (``gain`` [Nm/(rev/s)] <= 0: a velocity loop; 0: torque
    control). ``target`` [rev/s] is the speed the velocity loop holds, which the kinematic
    plant's ideal loop reaches through the lag of its gain. Unpowered (IDLE), the motor makes
    no torque: the dynamic plant's wheel turns free, the kinematic plant's comes to rest with
    the lag of ``gain``.
    """

    powered: bool = False
    offset: float = 0.0
    gain: float = 0.0
    limit: float = math.inf
    target: float = 0.0


ACCOUNT_KEYS = (
    "electrical", "copper", "motor_friction", "rolling", "roller", "slip", "kinetic",
    "disturbance", "residual",
)  # fmt: skip
"""The plant's energy account [J]: what the drives drew from their bus (electrical) and where it
went: the motors' copper loss, motor and gearbox friction, the wheels' and the rollers' rolling
resistance and the rollers' bearings (roller), friction work of slip, the kinetic energy gained,
the work of the disturbance (the noise) on the robot, and what the sum leaves (residual)."""


class Drivetrain(Protocol):
    """The model behind the four axes, in wheel order (FL, FR, RR, RL)."""

    motor_speed: list[float]
    """[rev/s] at the end of the last step."""
    motor_angle: list[float]
    """[rev] (the shaft's, not the encoder's estimate: offsets are the axis's)."""
    motor_torque: list[float]
    """The torque each motor made over the last step [Nm]."""
    mean_speed: list[float]
    """Each motor's mean speed over the last step [rev/s]."""
    motor_inertia: float
    """The inertia one motor drives, reflected to its shaft [kg m^2] (for the host's
    feed-forward, Set_Traj_Inertia)."""

    def step(self, laws: Sequence[TorqueLaw], dt: float) -> None:
        """Advance by dt [s] under the four axes' laws."""

    def disturb(self, noise: VelocityDisturbance, t: float) -> None:
        """Apply the paper's noise (eq. lowpass-noise) up to time t [s]."""

    @property
    def pose(self) -> tuple[float, float, float]:
        """The robot's true pose (x [m], y [m], theta [rad])."""

    def telemetry(self) -> tuple[float, ...]:
        """TELEMETRY_COLUMNS' values now."""

    def account(self) -> dict[str, float]:
        """The energy account so far (ACCOUNT_KEYS) [J]."""


TELEMETRY_COLUMNS: tuple[str, ...] = (
    *(f"slip_{w.key}" for w in WHEELS),
    *(f"roller_{w.key}" for w in WHEELS),
    *(f"power_{w.key}" for w in WHEELS),
)
"""Per wheel: slip speed of the rollers along their axis [m/s], roller spin [rad/s], the
motor's electrical power [W] (zero slip and roller spin in the kinematic model)."""


def build(scenario: config.Scenario) -> Drivetrain:
    """The drivetrain of ``scenario.plant.model``, at the scenario's initial pose, built as the
    robot ``faults.plant`` says it is (firmware_sim/faults.py) where it says so."""
    from mecanum_hil.firmware_sim.faults import simulated_robot

    scenario = simulated_robot(scenario)
    if scenario.plant.model == "kinematic":
        from mecanum_hil.firmware_sim.mechanics.kinematic import KinematicDrivetrain

        return KinematicDrivetrain(scenario)
    from mecanum_hil.firmware_sim.mechanics.vehicle import Vehicle

    return Vehicle(scenario)


def balance(account: dict[str, float]) -> dict[str, float]:
    """``account`` with its residual: electrical + disturbance - every sink - kinetic [J]."""
    sinks = ("copper", "motor_friction", "rolling", "roller", "slip", "kinetic")
    residual = account["electrical"] + account["disturbance"] - sum(account[k] for k in sinks)
    return {**account, "residual": residual}
