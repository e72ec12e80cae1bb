"""The drivetrain's losses in steady motion, and their least-squares fit (identify --energy).

In steady motion the four drives' mechanical power (Get_Powers' Mechanical_Power: torque times
speed at the motor) is what the robot loses, the plant's model of it (firmware_sim/mechanics)
term by term, per wheel i with motor speed w_i [rad/s], wheel speed Omega_i [rad/s], normal load
N_i [N] and roller rolling speed rho_i [m/s]:

    P = b sum w_i^2 + c sum |w_i| + c_w r sum N_i |Omega_i| + c_b sum N_i |rho_i|

b and c the motor's and gearbox's viscous and Coulomb friction (``drive.viscous_friction``,
``drive.coulomb_friction``), c_w the wheel's rolling resistance (``plant.rolling_resistance``),
c_b the rollers' resistance per newton of load: their rolling resistance and their bearings'
friction together (``plant.roller_rolling_resistance`` + ``plant.roller_bearing_friction`` x
``plant.roller_pin_radius`` / ``plant.roller_radius``), which steady motion cannot tell apart.
The body's twist comes from the encoders (no slip: the forward kinematics), and with it each
roller's rolling speed, sqrt(2) |v + w x_i| (the contact's lateral speed over the roller's
45 degrees). The loads are the static ones of the scenario's mass and centre of mass.

On the floor with equal loads c and c_w r N / G multiply the same sum: a phase with the wheels
off the floor (N = 0) separates them; without one their sum is fitted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from mecanum import config
from mecanum.errors import SafetyError
from mecanum.kinematics import WHEELS, forward
from mecanum.loads import static_loads, wheel_position

PARAMETERS = ("viscous_friction", "coulomb_friction", "rolling_resistance", "roller_loss")
"""The loss model's parameters, in the order of :func:`regressors`."""
UNITS = {
    "viscous_friction": "Nm s/rad",
    "coulomb_friction": "Nm",
    "rolling_resistance": "-",
    "roller_loss": "-",
}
CONFIDENCE = 0.95
"""Of the intervals reported (Student's t on the fit's residual variance)."""


def regressors(
    scenario: config.Scenario, motor_speeds: Sequence[float], on_stand: bool
) -> tuple[float, float, float, float]:
    """The four sums of the model at these motor speeds [rev/s, the drives' own sign] (wheel
    order): sum w^2 [rad^2/s^2], sum |w| [rad/s], r sum N |Omega| [N m/s], sum N |rho| [N m/s]."""
    robot = scenario.robot
    w = [2.0 * math.pi * s for s in motor_speeds]
    wheel = [robot.direction(k) * wi / robot.gear_ratio for k, wi in zip(WHEELS, w, strict=True)]
    viscous = sum(x * x for x in w)
    coulomb = sum(abs(x) for x in w)
    if on_stand:
        return viscous, coulomb, 0.0, 0.0
    loads = static_loads(robot, scenario.plant)
    _, v, yaw = forward(robot.geometry, *wheel)
    rolling = robot.wheel_radius * sum(n * abs(om) for n, om in zip(loads, wheel, strict=True))
    roller = 0.0
    for k, n in zip(WHEELS, loads, strict=True):
        x, _ = wheel_position(robot, k)
        roller += n * math.sqrt(2.0) * abs(v + yaw * x)
    return viscous, coulomb, rolling, roller


def kinetic_energy(
    scenario: config.Scenario, motor_speeds: Sequence[float], on_stand: bool
) -> float:
    """The robot's kinetic energy at these motor speeds [rev/s] (no slip) [J]: the wheels with
    their rotors reflected through the gear, and on the floor the body (the scenario's mass,
    centre of mass and yaw inertia), which a window still settling gains or gives back."""
    robot, plant = scenario.robot, scenario.plant
    gear = robot.gear_ratio
    wheel = [
        robot.direction(k) * 2.0 * math.pi * s / gear
        for k, s in zip(WHEELS, motor_speeds, strict=True)
    ]
    spin = plant.wheel_inertia + gear * gear * scenario.drive.rotor_inertia
    energy = 0.5 * spin * sum(om * om for om in wheel)
    if on_stand:
        return energy
    u, v, w = forward(robot.geometry, *wheel)
    cx, cy = plant.com_offset
    vx, vy = u - w * cy, v + w * cx
    return energy + 0.5 * plant.mass * (vx * vx + vy * vy) + 0.5 * plant.yaw_inertia * w * w


@dataclass(frozen=True)
class Leg:
    """One leg's window of steady motion: its means."""

    motion: str
    """forward, sideways, diagonal, spin, or stand (the wheels free)."""
    speed: float
    """Commanded [m/s], signed (the spin: its rim speed; on the stand: the rim speed)."""
    mechanical: float
    """The four drives' Mechanical_Power, summed, less the kinetic energy the window gained
    over its length [W]."""
    electrical: float
    """Their Electrical_Power, summed, less the same [W]."""
    regressors: tuple[float, float, float, float]
    """:func:`regressors`, averaged over the window."""
    samples: int
    """Power reports averaged (all drives)."""


@dataclass(frozen=True)
class Estimate:
    """One parameter: value, half-width of its CONFIDENCE interval, standard error."""

    value: float
    half_width: float
    std: float


@dataclass(frozen=True)
class LossFit:
    """The fitted parameters (PARAMETERS; ``rolling_resistance`` None when lumped into
    ``coulomb_friction``), the fit's RMS relative residual, and the legs it used."""

    estimates: dict[str, Estimate | None]
    separated: bool
    """False: no stand phase; coulomb_friction carries the wheels' rolling resistance too."""
    rms_relative: float
    legs: tuple[Leg, ...]

    def value(self, name: str) -> float:
        estimate = self.estimates[name]
        return 0.0 if estimate is None else estimate.value

    def predict(self, leg: Leg) -> float:
        """The model's mechanical power on ``leg`` [W]."""
        return sum(self.value(n) * x for n, x in zip(PARAMETERS, leg.regressors, strict=True))


def fit(legs: Sequence[Leg]) -> LossFit:
    """Weighted least squares of the legs' mechanical power on the model, weights 1 / P (each
    leg's relative error counts alike); the covariance from the weighted residual variance."""
    separated = any(leg.motion == "stand" for leg in legs)
    columns = [0, 1, 2, 3] if separated else [0, 1, 3]
    x = np.array([[leg.regressors[c] for c in columns] for leg in legs])
    y = np.array([leg.mechanical for leg in legs])
    if len(legs) <= len(columns):
        raise SafetyError(f"identify --energy: {len(legs)} legs, too few to fit {len(columns)}")
    if np.any(y <= 0):
        raise SafetyError("identify --energy: a leg drew no mechanical power (drives not moving?)")
    weight = 1.0 / y
    xw, yw = x * weight[:, None], y * weight
    theta, *_ = np.linalg.lstsq(xw, yw, rcond=None)
    residual = yw - xw @ theta
    dof = len(legs) - len(columns)
    variance = float(residual @ residual) / dof
    covariance = variance * np.linalg.pinv(xw.T @ xw)
    t = float(stats.t.ppf(0.5 + CONFIDENCE / 2.0, dof))
    estimates: dict[str, Estimate | None] = dict.fromkeys(PARAMETERS)
    for i, c in enumerate(columns):
        std = math.sqrt(max(float(covariance[i, i]), 0.0))
        estimates[PARAMETERS[c]] = Estimate(float(theta[i]), t * std, std)
    rms = math.sqrt(float(np.mean(residual**2)))
    return LossFit(estimates, separated, rms, tuple(legs))


@dataclass(frozen=True)
class Proxy:
    """The controller's power proxy (config.Energy) fitted to the model's electrical power."""

    sagittal_force: float
    transversal_factor: float
    yaw_torque: float


def proxy(result: LossFit, scenario: config.Scenario) -> Proxy:
    """P = F (|v1| + c_t |v2|) + T |u3| through zero, least squares over the legs: F from the
    forward legs, c_t F from the sideways ones, T from the spins (yaw rate: rim speed / k);
    each leg's power the fitted mechanical power plus the copper loss the drives reported."""

    def slope(motion: str, scale: float) -> float:
        rows = [leg for leg in result.legs if leg.motion == motion]
        if not rows:
            return math.nan
        speeds = np.array([abs(leg.speed) / scale for leg in rows])
        power = np.array([result.predict(leg) + leg.electrical - leg.mechanical for leg in rows])
        return float(speeds @ power / (speeds @ speeds))

    force = slope("forward", 1.0)
    return Proxy(force, slope("sideways", 1.0) / force, slope("spin", scenario.robot.geometry.k))


def roller_keys(scenario: config.Scenario, roller_loss: float) -> dict[str, float]:
    """The plant keys that carry a lumped roller coefficient: the rolling resistance kept, the
    bearing friction what the rest needs; the rolling resistance alone when the lump is below
    it (or the rollers have no pin)."""
    plant = scenario.plant
    rest = roller_loss - plant.roller_rolling_resistance
    if rest < 0.0 or plant.roller_pin_radius <= 0.0:
        return {"roller_rolling_resistance": max(roller_loss, 0.0), "roller_bearing_friction": 0.0}
    return {
        "roller_rolling_resistance": plant.roller_rolling_resistance,
        "roller_bearing_friction": rest * plant.roller_radius / plant.roller_pin_radius,
    }


def true_roller_loss(plant: config.Plant) -> float:
    """The plant's lumped roller coefficient c_b [-] (firmware_sim/mechanics/contact.py)."""
    return plant.roller_rolling_resistance + (
        plant.roller_bearing_friction * plant.roller_pin_radius / plant.roller_radius
    )
