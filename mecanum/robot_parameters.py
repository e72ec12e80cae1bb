"""The default simulated robot's parameters: each one's value, range and where both come from.

One record per row of docs/plant.md's table of the default robot (written from here by
docs/generate.py), and the ranges ``mecanum-hil energy --ranges`` carries into the
sideways/forward ratio and the modes' saving (deploy/tools/energy_ranges.py). A value with no
range is a choice (the paper's geometry, a setting of the drives) or numerical, and its row
says so.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """Where one key's true value plausibly lies, in SI."""

    key: str
    """The scenario's dotted key (``plant.mass``)."""
    low: float
    high: float
    unit: str = ""
    """The table's unit, after ``scale``."""
    scale: float = 1.0
    """The table's number per SI unit (1e3: millimetres)."""
    energy: bool = True
    """Carried into the ratio and the saving; False where steady motion does not depend on it
    (the inertias; the floor's grip, which no roller exhausts there) or its range moves the
    energy by under 0.2 % (the torque constant's, through the copper loss; the bus voltage,
    which the energy drawn does not depend on)."""

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.low * self.scale:g} to {self.high * self.scale:g}{unit}"


@dataclass(frozen=True)
class Parameter:
    """One row of the plant table."""

    name: str
    keys: str
    """The keys as the table names them."""
    value: str
    """The default, as the table shows it (config.py holds the number)."""
    source: str
    ranges: tuple[Range, ...] = ()
    range_source: str = ""
    """Why the range is what it is; for a value without one, why it has none."""


PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "mass", "`plant.mass`", "25 kg",
        "a KUKA youBot-class base: the youBot's platform is about 20 kg on 100 mm Mecanum "
        "wheels (its driver's `youbot-base.cfg`: wheel radius 0.0475 m, wheelbase 0.47 m, "
        "track 0.30 m), with 5 kg of load",
        (Range("plant.mass", 20.0, 30.0, "kg"),),
        "the platform alone to 10 kg of load",
    ),
    Parameter(
        "yaw inertia", "`plant.yaw_inertia`", "1.08 kg m^2",
        "derived: a uniform 0.6 x 0.4 m plate of 25 kg, m (a^2 + b^2) / 12",
        (Range("plant.yaw_inertia", 0.87, 1.30, "kg m^2", energy=False),),
        "the same plate over the mass's range",
    ),
    Parameter(
        "centre of mass", "`plant.com_offset`", "(0, 0) m",
        "chosen: centred (offsets move the load between wheels; one that would lift a wheel is "
        "refused)",
        (),
        "none: a choice of the scenario",
    ),
    Parameter(
        "wheel radius, half wheelbase, half track", "`robot.*`", "0.05, 0.20, 0.15 m",
        "the paper's notes (r = 0.05 m, lx + ly = 0.35 m), close to the youBot's",
        (),
        "none: the paper's robot (the controller is told the same values)",
    ),
    Parameter(
        "wheel inertia", "`plant.wheel_inertia`", "7e-4 kg m^2",
        "estimate: a 0.45 kg aluminium 100 mm Mecanum wheel, its rollers at the rim: about "
        "0.6 m r^2",
        (Range("plant.wheel_inertia", 5e-4, 1e-3, "kg m^2", energy=False),),
        "0.35 to 0.6 kg wheels, 0.55 to 0.65 m r^2",
    ),
    Parameter(
        "roller contact radius", "`plant.roller_radius`", "7 mm",
        "AndyMark's 8 in Mecanum wheel has 1 to 1.25 in rollers, 1/8 to 1/6.4 of its "
        "diameter: 6.3 to 7.8 mm on a 100 mm wheel; the middle",
        (Range("plant.roller_radius", 0.0063, 0.0078, "mm", 1e3),),
        "the same proportions; the contact's radius falls toward a roller's ends, which the "
        "lower end covers",
    ),
    Parameter(
        "roller-floor friction", "`plant.friction_coefficient`", "0.7",
        "AndyMark's published coefficient for its Mecanum wheels' rubber rollers",
        (Range("plant.friction_coefficient", 0.5, 0.9, energy=False),),
        "rubber on other dry hard floors (config/slippery.yaml is the wet floor, 0.3)",
    ),
    Parameter(
        "rolling resistance of the wheel's turn", "`plant.rolling_resistance`", "0.01",
        "hard rubber on a hard floor (tabulated 0.01 to 0.015 for tyres on concrete)",
        (Range("plant.rolling_resistance", 0.01, 0.015),),
        "the tabulated span",
    ),
    Parameter(
        "rolling resistance of a roller's turn", "`plant.roller_rolling_resistance`", "0.027",
        "the wheel's, scaled by sqrt(r / r_roller) (for an elastic contact the coefficient "
        "grows as the square root of the curvature): 0.01 sqrt(50 / 7)",
        (Range("plant.roller_rolling_resistance", 0.025, 0.042),),
        "the same scaling over the wheel's coefficient's and the roller radius's ranges",
    ),
    Parameter(
        "roller bearing", "`plant.roller_bearing_friction`, `plant.roller_pin_radius`",
        "0.15, 2 mm",
        "plain bushings (AndyMark's rollers turn on a brass tube over a steel screw): brass on "
        "steel, greased; a 4 mm pin",
        (
            Range("plant.roller_bearing_friction", 0.075, 0.3),
            Range("plant.roller_pin_radius", 0.0015, 0.003, "mm", 1e3),
        ),
        "a factor 2 either way on the coefficient (greased to dry; no measurement of these "
        "rollers at hand); 3 to 6 mm pins",
    ),
    Parameter(
        "slip regularization", "`plant.slip_velocity`", "1e-5 m/s",
        "numerical: the floor holds a roller within 10 um/s of sticking (Drake's default "
        "stiction tolerance is 1e-4; here the odometry drifts by 0.08 mm over Simulation 1)",
        (),
        "none: numerical",
    ),
    Parameter(
        "gear", "`robot.gear_ratio`", "5",
        "a 5:1 planetary on an ODrive D6374 (as on a published D6374 bench, which also used a "
        "5:1 gearbox)",
        (),
        "none: the robot's design (the controller is told it)",
    ),
    Parameter(
        "torque constant", "`drive.torque_constant`", "0.0551 Nm/A",
        "ODrive's Kt = 8.27 / KV for the D6374 150 KV; a bench measured 0.0551 and 0.0558 Nm/A",
        (Range("drive.torque_constant", 0.0551, 0.0558, "Nm/A", energy=False),),
        "the bench's two figures",
    ),
    Parameter(
        "phase resistance", "`drive.phase_resistance`", "0.039 ohm",
        "within the 0.015 to 0.040 ohm that motor detection gives for 6374 motors",
        (Range("drive.phase_resistance", 0.015, 0.040, "ohm"),),
        "motor detection's span",
    ),
    Parameter(
        "rotor inertia", "`drive.rotor_inertia`", "1.7e-4 kg m^2",
        "the D6374 bench's spin-up and coast-down measurement (170 to 175, printed as g mm^2; "
        "kg mm^2 is the scale of a 63 mm rotor)",
        (Range("drive.rotor_inertia", 1.7e-4, 1.75e-4, "kg m^2", energy=False),),
        "the bench's two figures",
    ),
    Parameter(
        "motor and gearbox friction", "`drive.coulomb_friction`, `drive.viscous_friction`",
        "0.03 Nm, 1e-4 Nm s/rad at the motor",
        "estimate: the no-load drag of the motor's bearings and a planetary stage (no published "
        "figure at hand)",
        (
            Range("drive.coulomb_friction", 0.015, 0.06, "Nm"),
            Range("drive.viscous_friction", 5e-5, 2e-4, "Nm s/rad"),
        ),
        "a factor 2 either way: an estimate without a measurement",
    ),
    Parameter(
        "velocity loop", "`drive.vel_gain`, `drive.vel_integrator_gain`",
        "0.5 Nm/(rev/s), 1.0 Nm/(rev/s s)",
        "tuned as ODrive's guide says: the gain raised from the firmware's 1/6 (with it, and "
        "what identify then measures: a 34 ms lag, Simulation 1 tracked to 4.3 mm RMS), the "
        "integrator 0.5 x bandwidth x gain for a 4 rad/s integrator",
        (),
        "none: settings of the drives",
    ),
    Parameter(
        "limits", "`drive.current_limit`, `drive.vel_limit`", "10 A, 50 rev/s",
        "0.55 Nm at the motor (55 N at the rim); the robot's 50 rad/s wheel limit is 40 rev/s "
        "at the motor",
        (),
        "none: settings of the drives",
    ),
    Parameter(
        "VEL_RAMP", "`drive.vel_ramp_rate`", "60 rev/s^2",
        "3.8 m/s^2 at the rim, under the floor's mu g / sqrt(2) = 4.9 m/s^2 along the wheels: "
        "the ramp, not the floor, limits a stop",
        (),
        "none: a setting of the drives",
    ),
    Parameter(
        "bus voltage", "`drive.bus_voltage`", "24 V", "a 6S battery",
        (Range("drive.bus_voltage", 21.0, 25.2, "V", energy=False),),
        "a 6S battery from nearly empty to full (the energy drawn does not depend on it)",
    ),
)  # fmt: skip


def ranges() -> tuple[Range, ...]:
    """Every key's range, in the table's order."""
    return tuple(r for parameter in PARAMETERS for r in parameter.ranges)


def table() -> str:
    """docs/plant.md's table of the default robot (markdown)."""
    lines = [
        "| parameter | key | value | range | source |",
        "|---|---|---|---|---|",
    ]
    for p in PARAMETERS:
        span = "; ".join(r.text() for r in p.ranges)
        why = f"{span} ({p.range_source})" if span else p.range_source
        lines.append(f"| {p.name} | {p.keys} | {p.value} | {why} | {p.source} |")
    return "\n".join(lines)
