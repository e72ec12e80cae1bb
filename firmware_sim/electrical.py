"""The motor's currents, powers and temperatures from the torque it makes.

Motor side, SI: torque [Nm], speed [rad/s]. The motor's and gearbox's friction at its shaft is
b omega + c tanh(omega / omega_c). The current is Iq = tau / Kt; the copper loss of the three
phases is 3/2 R Iq^2 (amplitude-invariant dq currents, as ODrive reports them); the bus
supplies the mechanical power and the loss: P_el = tau omega + 3/2 R Iq^2 = V_bus I_bus.
Negative power is regeneration into the bus. Temperatures follow first-order thermal models of
the loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_hil.mecanum import config

TWO_PI = 2.0 * math.pi
COULOMB_SMOOTHING = 0.5
"""Speed below which Coulomb friction fades to zero [rad/s] (tanh), so torque control has no
chatter at rest."""
AMBIENT = 25.0  # [degC]
MOTOR_THERMAL_RESISTANCE = 2.0  # [K/W]
MOTOR_THERMAL_TIME = 300.0  # [s]
FET_THERMAL_RESISTANCE = 1.0  # [K/W]
FET_THERMAL_TIME = 60.0  # [s]
FET_LOSS_SHARE = 0.2
"""The inverter's conduction loss as a share of the motor's copper loss."""


@dataclass(frozen=True)
class MotorModel:
    """Kt [Nm/A], R [ohm], V_bus [V], b [Nm s/rad], c [Nm] (motor side)."""

    torque_constant: float
    phase_resistance: float
    bus_voltage: float
    viscous_friction: float
    coulomb_friction: float

    @classmethod
    def of(cls, drive: config.Drive) -> MotorModel:
        return cls(
            drive.torque_constant,
            drive.phase_resistance,
            drive.bus_voltage,
            drive.viscous_friction,
            drive.coulomb_friction,
        )

    def friction(self, omega: float) -> float:
        """Friction torque at motor speed omega [rad/s] -> [Nm]."""
        coulomb = self.coulomb_friction * math.tanh(omega / COULOMB_SMOOTHING)
        return self.viscous_friction * omega + coulomb

    def copper_loss(self, iq: float) -> float:
        """[W] at quadrature current iq [A]."""
        return 1.5 * self.phase_resistance * iq * iq


@dataclass(frozen=True)
class Readings:
    """What the drive measures at one instant (motor side)."""

    torque: float  # [Nm]
    iq: float  # [A]
    mechanical_power: float  # [W]
    electrical_power: float  # [W]
    bus_voltage: float  # [V]
    bus_current: float  # [A]


def readings(model: MotorModel, torque: float, speed_rev: float) -> Readings:
    """The electrical state for ``torque`` [Nm] at motor speed ``speed_rev`` [rev/s]."""
    iq = torque / model.torque_constant
    mechanical = torque * speed_rev * TWO_PI
    electrical = mechanical + model.copper_loss(iq)
    return Readings(
        torque,
        iq,
        mechanical,
        electrical,
        model.bus_voltage,
        electrical / model.bus_voltage,
    )


class Thermal:
    """Motor and FET temperatures [degC], first order in the copper loss."""

    def __init__(self) -> None:
        self.motor = AMBIENT
        self.fet = AMBIENT

    def advance(self, copper_loss: float, dt: float) -> None:
        """Hold ``copper_loss`` [W] for dt [s] (exact for a constant loss)."""
        motor_target = AMBIENT + MOTOR_THERMAL_RESISTANCE * copper_loss
        fet_target = AMBIENT + FET_THERMAL_RESISTANCE * FET_LOSS_SHARE * copper_loss
        self.motor = motor_target + (self.motor - motor_target) * math.exp(-dt / MOTOR_THERMAL_TIME)
        self.fet = fet_target + (self.fet - fet_target) * math.exp(-dt / FET_THERMAL_TIME)
