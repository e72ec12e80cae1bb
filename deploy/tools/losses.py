"""The drivetrain's losses in steady motion, and their least-squares fit (identify --energy).

In steady motion the four drives' mechanical power (Get_Powers' Mechanical_Power: torque times
speed at the motor) is what the robot loses, the plant's model of it (firmware_sim/mechanics/
contact.py and vehicle.py) term by term, per wheel i with motor speed w_i [rad/s], wheel speed
Omega_i [rad/s], normal load N_i [N], the roller's rolling speed rho_i [m/s] and the floor's
force on the roller F_i [N]:

    P = sum (b w_i^2 + c |w_i| + N_i |(c_w r Omega_i, c_r rho_i)| + c_b |F_i| |rho_i|)

b and c the motor's and gearbox's viscous and Coulomb friction (``drive.viscous_friction``,
``drive.coulomb_friction``); the wheel's and the roller's rolling resistances c_w and c_r
(``plant.rolling_resistance``, ``plant.roller_rolling_resistance``), the one rubber contact
rolling two ways, whose power is the length of one vector; c_b the roller bearing's friction at
the contact per newton of the force it carries (``plant.roller_bearing_friction`` x
``plant.roller_pin_radius`` / ``plant.roller_radius``), loaded by the contact's whole force
|F_i| = |(N_i, F_a, F_b)|: the load, the roller's resistance along its rolling direction
(F_b = c_b |F_i| + N_i c_r^2 rho_i / |(c_w r Omega_i, c_r rho_i)|) and the grip along its axis
that balances the body against those (F_a: the body's equilibrium, shared among the wheels in
proportion to their grip, as the floor's stiff slip shares it).

The model is linear in (b, c) and homogeneous of degree one in (c_w, c_r, c_b): its power is
theta . X(theta), the regressors X the terms' derivatives, which depend on the parameters only
through the ratio of the rolling resistances and the bearing's load. The fit iterates weighted
least squares on X at the last estimate to its fixed point. The body's twist comes from the
encoders (no slip: the forward kinematics), and with it each roller's rolling speed; the loads
are the static ones of the scenario's mass and centre of mass.

Steady motion tells the roller's rolling resistance from its bearing's friction only through
the vector sum's curvature (both resist its spin): fitted too, on the tests' robots their 95 %
intervals were 4 to 10 % of their values. The fit keeps the roller's rolling resistance the
scenario gives and fits the bearing (``roller_bearing``). On the floor with equal loads c and
c_w r N / G multiply the same sum going forward: a phase with the wheels off the floor (N = 0)
separates them; without one their sum is fitted (c_w held at 0), and the bearing then also
carries what the sum overstates where the rollers spin (sideways, |(c_w, sqrt(2) c_r)| is less
than c_w + sqrt(2) c_r).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import SafetyError
from mecanum_hil.mecanum.kinematics import WHEELS, Wheel, forward
from mecanum_hil.mecanum.loads import static_loads, wheel_position

PARAMETERS = ("viscous_friction", "coulomb_friction", "rolling_resistance", "roller_bearing")
"""The loss model's fitted parameters (:class:`Losses` less the roller's rolling resistance)."""
UNITS = {
    "viscous_friction": "Nm s/rad",
    "coulomb_friction": "Nm",
    "rolling_resistance": "-",
    "roller_bearing": "-",
}
CONFIDENCE = 0.95
"""Of the intervals reported (Student's t on the fit's residual variance)."""
ITERATIONS = 50
"""Most fixed-point steps of the fit (it converges in a few)."""
TOLERANCE = 1e-12
"""Relative change of the parameters at which the fit has converged."""

_H = 1.0 / math.sqrt(2.0)
ROLLER_AXES: dict[Wheel, tuple[float, float]] = {
    Wheel.FL: (_H, -_H),
    Wheel.FR: (_H, _H),
    Wheel.RR: (_H, -_H),
    Wheel.RL: (_H, _H),
}
"""a_i, the axis of the roller on the floor (body frame), as the plant's contact has it."""


@dataclass(frozen=True)
class Losses:
    """The model's parameters: b [Nm s/rad], c [Nm], c_w, c_r, c_b [-]."""

    viscous_friction: float
    coulomb_friction: float
    rolling_resistance: float
    roller_rolling_resistance: float
    roller_bearing: float

    @classmethod
    def of(cls, scenario: config.Scenario) -> Losses:
        """The scenario's own losses."""
        drive, plant = scenario.drive, scenario.plant
        return cls(
            drive.viscous_friction, drive.coulomb_friction, plant.rolling_resistance,
            plant.roller_rolling_resistance, true_bearing(plant),
        )  # fmt: skip


def terms(
    scenario: config.Scenario, motor_speeds: Sequence[float], on_stand: bool, losses: Losses
) -> tuple[float, float, float, float, float]:
    """The power's five terms per unit of each parameter (:class:`Losses`' order), whose dot
    product with the parameters is the model's power [W]."""
    robot = scenario.robot
    w = [2.0 * math.pi * s for s in motor_speeds]
    viscous = sum(x * x for x in w)
    coulomb = sum(abs(x) for x in w)
    if on_stand:
        return viscous, coulomb, 0.0, 0.0, 0.0
    r = robot.wheel_radius
    wheel = [robot.direction(k) * wi / robot.gear_ratio for k, wi in zip(WHEELS, w, strict=True)]
    u, v, yaw = forward(robot.geometry, *wheel)
    loads = static_loads(robot, scenario.plant)
    c_w, c_r = losses.rolling_resistance, losses.roller_rolling_resistance
    c_b = losses.roller_bearing
    axes, rolls, q, rho = [], [], [], []
    for k, om in zip(WHEELS, wheel, strict=True):
        px, py = wheel_position(robot, k)
        ax, ay = ROLLER_AXES[k]
        bx, by = -ay, ax
        axes.append((ax, ay, -ax * py + ay * px))
        rolls.append((bx, by, -bx * py + by * px))
        q.append(r * om)
        rho.append(bx * (u - yaw * py - r * om) + by * (v + yaw * px))
    # The roller's resistance along its rolling direction, its bearing loaded by the contact's
    # force (a fixed point: the bearing's friction is a small part of the force)
    rolling, roller_rolling, roller = [], [], []
    for n, qi, ri in zip(loads, q, rho, strict=True):
        # d/dc of N |(c_w q, c_r rho)|: N c q^2 / |.|, and N |q| where the other is nought
        h = math.hypot(c_w * qi, c_r * ri)
        rolling.append(n * abs(qi) if c_r * ri == 0.0 else n * c_w * qi * qi / h)
        roller_rolling.append(n * abs(ri) if c_w * qi == 0.0 else n * c_r * ri * ri / h)
        roller.append(c_r * roller_rolling[-1] / abs(ri) if ri != 0.0 else 0.0)
    force = list(loads)
    for _ in range(ITERATIONS):
        fb = [math.copysign(c_b * f + d, ri) for f, d, ri in zip(force, roller, rho, strict=True)]
        fa = _grip(scenario, axes, rolls, fb, loads, (u, v, yaw))
        new = [math.sqrt(n * n + a * a + b * b) for n, a, b in zip(loads, fa, fb, strict=True)]
        done = max(abs(a - b) for a, b in zip(new, force, strict=True)) <= TOLERANCE * max(loads)
        force = new
        if done:
            break
    bearing = sum(f * abs(ri) for f, ri in zip(force, rho, strict=True))
    return viscous, coulomb, sum(rolling), sum(roller_rolling), bearing


def _grip(
    scenario: config.Scenario,
    axes: Sequence[tuple[float, float, float]],
    rolls: Sequence[tuple[float, float, float]],
    fb: Sequence[float],
    loads: Sequence[float],
    twist: tuple[float, float, float],
) -> list[float]:
    """The floor's grip along each roller's axis [N] that holds the body in steady motion
    against the rollers' resistances and the body's centripetal force: the least of sum
    F_a^2 / (mu N) that balances them (the floor's stiff, linear slip shares it so)."""
    plant = scenario.plant
    m, (cx, cy) = plant.mass, plant.com_offset
    u, v, w = twist
    gyro = np.array(
        [m * w * v + m * w * w * cx, -m * w * u + m * w * w * cy, -m * w * (cx * u + cy * v)]
    )
    a = np.array(axes)
    need = -(np.array(rolls).T @ np.array(fb) + gyro)
    k = np.array(loads) * plant.friction_coefficient
    ka = a * k[:, None]
    return [float(x) for x in ka @ np.linalg.solve(a.T @ ka, need)]


def power(
    scenario: config.Scenario, motor_speeds: Sequence[float], on_stand: bool, losses: Losses
) -> float:
    """The model's mechanical power at these motor speeds [rev/s] [W]."""
    x = terms(scenario, motor_speeds, on_stand, losses)
    values = (
        losses.viscous_friction, losses.coulomb_friction, losses.rolling_resistance,
        losses.roller_rolling_resistance, losses.roller_bearing,
    )  # fmt: skip
    return sum(t * xi for t, xi in zip(values, x, strict=True))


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
    motor_speeds: tuple[float, float, float, float]
    """The encoders' speeds averaged over the window [rev/s, the drives' own sign]."""
    samples: int
    """Power reports averaged (all drives)."""

    @property
    def on_stand(self) -> bool:
        return self.motion == "stand"


@dataclass(frozen=True)
class Estimate:
    """One parameter: value, half-width of its CONFIDENCE interval, standard error."""

    value: float
    half_width: float
    std: float


@dataclass(frozen=True)
class LossFit:
    """The fitted parameters (PARAMETERS; ``rolling_resistance`` None when lumped into
    ``coulomb_friction``), the losses they make (the roller's rolling resistance held), the
    fit's RMS relative residual, and the legs it used with the model's power on each."""

    estimates: dict[str, Estimate | None]
    separated: bool
    """False: no stand phase; coulomb_friction carries the wheels' rolling resistance too."""
    losses: Losses
    rms_relative: float
    legs: tuple[Leg, ...]
    predicted: tuple[float, ...]
    """The model's mechanical power on each leg [W]."""
    iterations: int
    """Fixed-point steps taken."""

    def value(self, name: str) -> float:
        estimate = self.estimates[name]
        return 0.0 if estimate is None else estimate.value


def fit(legs: Sequence[Leg], scenario: config.Scenario) -> LossFit:
    """Weighted least squares of the legs' mechanical power on the model, weights 1 / P (each
    leg's relative error counts alike), iterated on the regressors at the last estimate to its
    fixed point; the covariance from the weighted residual variance at the fixed point. The
    roller's rolling resistance is the scenario's; without a stand leg the wheels' rolling
    resistance is held at 0 (its forward part in the Coulomb friction)."""
    separated = any(leg.on_stand for leg in legs)
    columns = [0, 1, 2, 3] if separated else [0, 1, 3]
    y = np.array([leg.mechanical for leg in legs])
    if len(legs) <= len(columns):
        raise SafetyError(f"identify --energy: {len(legs)} legs, too few to fit {len(columns)}")
    if np.any(y <= 0):
        raise SafetyError("identify --energy: a leg drew no mechanical power (drives not moving?)")
    losses = Losses.of(scenario)
    if not separated:
        losses = Losses(losses.viscous_friction, losses.coulomb_friction, 0.0,
                        losses.roller_rolling_resistance, losses.roller_bearing)  # fmt: skip
    held = losses.roller_rolling_resistance
    weight = 1.0 / y
    theta = np.zeros(len(columns))
    iterations, converged = 0, False
    while not converged and iterations < ITERATIONS:
        iterations += 1
        xw, yw = _weighted(legs, scenario, losses, columns, weight)
        new, *_ = np.linalg.lstsq(xw, yw, rcond=None)
        converged = bool(np.all(np.abs(new - theta) <= TOLERANCE * np.abs(new)))
        theta = new
        values = dict(zip(columns, (float(t) for t in theta), strict=True))
        losses = Losses(values[0], values[1], values.get(2, 0.0), held, max(values[3], 0.0))
    xw, yw = _weighted(legs, scenario, losses, columns, weight)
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
    predicted = tuple(float(p) for p in y - residual / weight)
    return LossFit(estimates, separated, losses, rms, tuple(legs), predicted, iterations)


def _weighted(
    legs: Sequence[Leg],
    scenario: config.Scenario,
    losses: Losses,
    columns: Sequence[int],
    weight: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The weighted regressors of the fitted parameters at ``losses`` and the weighted power
    less the held roller rolling resistance's part."""
    x = np.array([terms(scenario, leg.motor_speeds, leg.on_stand, losses) for leg in legs])
    free = x[:, [c if c < 3 else 4 for c in columns]]
    held = losses.roller_rolling_resistance * x[:, 3]
    y = np.array([leg.mechanical for leg in legs])
    return free * weight[:, None], (y - held) * weight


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
        rows = [
            (leg, p) for leg, p in zip(result.legs, result.predicted, strict=True)
            if leg.motion == motion
        ]  # fmt: skip
        if not rows:
            return math.nan
        speeds = np.array([abs(leg.speed) / scale for leg, _ in rows])
        power = np.array([p + leg.electrical - leg.mechanical for leg, p in rows])
        return float(speeds @ power / (speeds @ speeds))

    force = slope("forward", 1.0)
    return Proxy(force, slope("sideways", 1.0) / force, slope("spin", scenario.robot.geometry.k))


def roller_keys(scenario: config.Scenario, bearing: float) -> dict[str, float]:
    """The plant keys that carry the fitted bearing coefficient at the contact [-]: the
    rolling resistance kept, the bearing's friction coefficient at its pin; where the rollers
    have no pin, the rolling resistance carries it too."""
    plant = scenario.plant
    if plant.roller_pin_radius <= 0.0:
        return {
            "roller_rolling_resistance": plant.roller_rolling_resistance + max(bearing, 0.0),
            "roller_bearing_friction": 0.0,
        }
    friction = max(bearing, 0.0) * plant.roller_radius / plant.roller_pin_radius
    return {
        "roller_rolling_resistance": plant.roller_rolling_resistance,
        "roller_bearing_friction": friction,
    }


def true_bearing(plant: config.Plant) -> float:
    """The plant's bearing friction at the contact per newton of its force, c_b [-]
    (firmware_sim/mechanics/contact.py)."""
    return plant.roller_bearing_friction * plant.roller_pin_radius / plant.roller_radius
