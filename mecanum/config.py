"""The scenario schema: every key typed, bounded, documented; unknown keys rejected.

Loading errors are :class:`~mecanum.errors.ConfigError` with one line naming the key path and
the bad value, e.g. ``circle.yaml: trajectory.position.radius = -8.0: must be > 0``.
"""

from __future__ import annotations

import difflib
import math
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from mecanum_hil.mecanum.errors import ConfigError
from mecanum_hil.mecanum.kinematics import WHEELS, Geometry, Wheel

Real = Annotated[float, Strict(), AllowInfNan(False)]
"""A finite number; strings such as "1.0" are not coerced (a quoted number is a typo)."""
StrictInt = Annotated[int, Strict()]
Sigma = Annotated[int, Strict(), Field(ge=0, le=1)]
Pair = tuple[Real, Real]


def _field(default: Any = ..., description: str = "", **bounds: Any) -> Any:
    return Field(default, description=description, **bounds)


class Section(BaseModel):
    """Base of every config section: frozen, strict about unknown keys and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Imu(Section):
    """A body IMU on the bus (config/imu.dbc): yaw rate and the specific force in the plane.

    The defaults are a Bosch Sensortec BMI088 (datasheet BST-BMI088-DS001, rev. 1.9: gyroscope
    noise density 0.014 deg/s/sqrt(Hz), bias instability 2 deg/h, zero-rate offset +-1 deg/s;
    accelerometer noise density 175 ug/sqrt(Hz), zero-g offset +-20 mg) on a CAN node of its
    own. The simulated IMU draws its offsets from those; the controller estimates them at rest
    during start-up and checks the wheels against what is left.
    """

    rate_hz: Real = _field(100.0, "Message rate [Hz].", ge=1, le=2000)
    position: Pair = _field(
        (0.0, 0.0), "The sensor's position from the centre of the wheels, body frame [m]."
    )
    yaw: Real = _field(0.0, "The sensor's x axis from the body's, counter-clockwise [rad].")
    gyro_noise_density: Real = _field(
        2.44e-4, "Yaw rate noise density [rad/s/sqrt(Hz)] (0.014 deg/s/sqrt(Hz)).", ge=0, le=1
    )
    gyro_offset: Real = _field(
        0.0175, "Largest zero-rate offset the simulated sensor draws [rad/s] (1 deg/s).", ge=0, le=1
    )
    gyro_instability: Real = _field(
        9.7e-6, "Bias instability [rad/s] (2 deg/h): the offset's random walk per sqrt(s).",
        ge=0, le=1,
    )  # fmt: skip
    accel_noise_density: Real = _field(
        1.72e-3, "Specific force noise density [m/s^2/sqrt(Hz)] (175 ug/sqrt(Hz)).", ge=0, le=1
    )
    accel_offset: Real = _field(
        0.196, "Largest zero-g offset the simulated sensor draws [m/s^2] (20 mg).", ge=0, le=10
    )
    seed: StrictInt = _field(0, "Seed of the simulated sensor's offsets and noise.", ge=0)


class Robot(Section):
    """The vehicle's geometry, limits and drive wiring."""

    wheel_radius: Real = _field(description="Wheel radius r [m].", gt=0, le=1.0)
    half_length: Real = _field(description="Half wheelbase lx [m].", gt=0, le=5.0)
    half_width: Real = _field(description="Half track ly [m].", gt=0, le=5.0)
    max_wheel_speed: Real = _field(
        description="Largest wheel speed ever commanded [rad/s]; larger commands are clipped.",
        gt=0,
        le=1000.0,
    )
    gear_ratio: Real = _field(5.0, "Motor turns per wheel turn [-].", gt=0, le=1000.0)
    directions: dict[Literal["fl", "fr", "rr", "rl"], Literal[1, -1]] = _field(
        {"fl": 1, "fr": -1, "rr": -1, "rl": 1},
        "Per-wheel motor direction (+1 or -1): the motors on the two sides are mirrored.",
    )
    node_ids: dict[Literal["fl", "fr", "rr", "rl"], StrictInt] = _field(
        {"fl": 0, "fr": 1, "rr": 2, "rl": 3}, "CAN node ID of each wheel's drive (0..63)."
    )
    imu: Imu | None = _field(
        None, "The robot's body IMU on the bus (config/imu.dbc); absent: the robot has none."
    )

    @field_validator("directions", "node_ids")
    @classmethod
    def _all_wheels(cls, value: dict[str, int]) -> dict[str, int]:
        missing = [w.key for w in WHEELS if w.key not in value]
        if missing:
            raise ValueError(f"missing wheel(s) {', '.join(missing)}")
        return value

    @field_validator("node_ids")
    @classmethod
    def _node_ids_valid(cls, value: dict[str, int]) -> dict[str, int]:
        for key, node in value.items():
            if not 0 <= node <= 0x3F:
                raise ValueError(f"node ID {node} of {key} outside 0..63")
        if len(set(value.values())) != len(value):
            raise ValueError("node IDs must be distinct")
        return value

    @property
    def geometry(self) -> Geometry:
        """Kinematic geometry: r and k = lx + ly."""
        return Geometry(self.wheel_radius, self.half_length + self.half_width)

    def node_id(self, wheel: Wheel) -> int:
        """The CAN node ID of ``wheel``'s drive."""
        return self.node_ids[wheel.key]  # type: ignore[index]

    def direction(self, wheel: Wheel) -> int:
        """+1 or -1: the sign between wheel and motor rotation."""
        return self.directions[wheel.key]  # type: ignore[index]


class InitialState(Section):
    """The robot's state at t = 0: pose and the dynamic extension (v1, v2)."""

    x: Real = _field(0.0, "x [m].")
    y: Real = _field(0.0, "y [m].")
    theta: Real = _field(0.0, "Heading theta [rad].")
    v1: Real = _field(0.0, "Sagittal velocity v1 [m/s].")
    v2: Real = _field(0.0, "Transversal velocity v2 [m/s].")

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        """(x, y, theta, v1, v2)."""
        return (self.x, self.y, self.theta, self.v1, self.v2)


class CirclePath(Section):
    """p_d(t) = center + radius [sin(omega t), -cos(omega t)] (the paper's Simulation 1)."""

    type: Literal["circle"]
    center: Pair = _field((0.0, 0.0), "Centre [m].")
    radius: Real = _field(description="Radius [m].", gt=0)
    omega: Real = _field(description="Angular rate [rad/s]; negative runs clockwise.")


class LinePath(Section):
    """p_d(t) = start + velocity t (the paper's Simulation 2)."""

    type: Literal["line"]
    start: Pair = _field(description="Position at t = 0 [m].")
    velocity: Pair = _field(description="Constant velocity [m/s].")


class SplinePath(Section):
    """A C2 cubic spline through waypoints at a cruise speed, at rest at both ends."""

    type: Literal["spline"]
    waypoints: list[Pair] = _field(description="At least two points [m].", min_length=2)
    speed: Real = _field(description="Cruise speed along the chords [m/s].", gt=0)
    start_time: Real = _field(0.0, "Time at which the path leaves the first waypoint [s].", ge=0)

    @field_validator("waypoints")
    @classmethod
    def _distinct(cls, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        for i in range(1, len(points)):
            if math.dist(points[i - 1], points[i]) == 0.0:
                raise ValueError(f"waypoints {i - 1} and {i} coincide")
        return points


PositionPath = Annotated[CirclePath | LinePath | SplinePath, Field(discriminator="type")]


class ConstantOrientation(Section):
    """theta_d(t) = value."""

    type: Literal["constant"]
    value: Real = _field(description="Orientation [rad].")


class LinearOrientation(Section):
    """theta_d(t) = offset + rate t."""

    type: Literal["linear"]
    offset: Real = _field(description="Orientation at t = 0 [rad].")
    rate: Real = _field(description="Rate [rad/s].")


OrientationPath = Annotated[ConstantOrientation | LinearOrientation, Field(discriminator="type")]


class Trajectory(Section):
    """Desired outputs: position y1_d(t) and orientation y2_d(t)."""

    position: PositionPath = _field(description="circle, line or spline (key `type`).")
    orientation: OrientationPath = _field(description="constant or linear (key `type`).")


class Gains(Section):
    """Diagonal gains of eq. (control2), error index as corrected in the paper's errata."""

    position_p: Pair = _field(description="L^1_1: weight of the position error [1/s^2].")
    position_d: Pair = _field(description="L^2_1: weight of the velocity error [1/s].")
    orientation: Real = _field(description="L^1_2: orientation error rate [1/s].", gt=0)
    transversal: Real = _field(description="L^1_3: decay rate of v2 [1/s].", gt=0)

    @field_validator("position_p", "position_d")
    @classmethod
    def _positive(cls, pair: tuple[float, float]) -> tuple[float, float]:
        if min(pair) <= 0:
            raise ValueError("both entries must be > 0 for an exponentially stable error")
        return pair


class SigmaSchedule(Section):
    """The requested mode over time: 1 dexterous, 0 energy-saving."""

    initial: Sigma = _field(description="Requested sigma at t = 0 (0 or 1).")
    switches: list[tuple[Real, Sigma]] = _field(
        [], "[time [s], sigma] pairs, times strictly increasing."
    )

    @field_validator("switches")
    @classmethod
    def _increasing(cls, switches: list[tuple[float, int]]) -> list[tuple[float, int]]:
        for i in range(1, len(switches)):
            if switches[i][0] <= switches[i - 1][0]:
                raise ValueError(
                    f"switch times must increase: {switches[i][0]} after {switches[i - 1][0]}"
                )
        if switches and switches[0][0] < 0:
            raise ValueError("switch times must be >= 0")
        return switches


class Noise(Section):
    """Low-pass Gaussian actuation noise added to u (eq. lowpass-noise)."""

    q: Real = _field(description="Intensity q of the white input mu.", ge=0)
    k: Real = _field(description="Filter pole k [1/s].", gt=0)
    seed: StrictInt = _field(0, "Random seed.", ge=0)
    model: Literal["sampled", "continuous"] = _field(
        "continuous",
        "continuous: the OU process, exact (std q/sqrt(2k)); sampled: mu ~ N(0, q^2 I) each step, "
        "n += step (-k n + mu) (std ~ q sqrt(step/2k)).",
    )
    step: Real = _field(
        0.001, "Step at which the noise is drawn, independent of the control rate [s].", gt=0, le=1
    )


class ControllerSettings(Section):
    """The controller's loop and safety bounds."""

    rate_hz: Real = _field(100.0, "Control rate [Hz]; also the trace's row rate.", ge=1, le=5000)
    stale_periods: StrictInt = _field(
        8, "Encoder data older than this many periods stops the robot.", ge=1, le=1000
    )
    heartbeat_timeout: Real = _field(
        0.55, "A drive with no heartbeat for longer is treated as lost [s].", gt=0, le=10
    )
    realtime_priority: StrictInt | None = _field(
        None,
        "SCHED_FIFO priority of real-time runs (needs root or RLIMIT_RTPRIO); absent: normal.",
        ge=1,
        le=99,
    )
    fault_confirmations: StrictInt = _field(
        2,
        "Consecutive heartbeats that must report a drive fault before the robot stops.",
        ge=1,
        le=10,
    )
    startup_timeout: Real = _field(
        2.0, "How long start-up waits for all four heartbeats [s].", gt=0, le=60
    )
    brake_timeout: Real = _field(
        1.0,
        "How long a stop holds zero velocity for the wheels to come to rest before it sets the "
        "drives IDLE (an IDLE ODrive lets its wheel turn free) [s].",
        ge=0,
        le=10,
    )
    rest_speed: Real = _field(
        0.1,
        "Wheel speed under which a stopping wheel counts as at rest [rad/s].",
        gt=0,
        le=100,
    )
    stop_timeout: Real = _field(
        1.0,
        "How long the end of a run waits, once IDLE is sent, for every drive's heartbeat to "
        "report IDLE [s].",
        gt=0,
        le=10,
    )
    confirm_configuration: bool = _field(
        True,
        "Read each drive's control mode, input mode and limits back by SDO (RxSdo / TxSdo) "
        "before commanding it, and configure it again until they are what was sent.",
    )
    endpoints: str | None = _field(
        None,
        "ODrive's flat_endpoints.json of the drives' firmware build, for the read-back; absent: "
        "the built-in table of firmware 0.6.10 on hardware 6.2.0.",
        min_length=1,
    )
    watch_speed_error: Real | None = _field(
        4.0,
        "A wheel whose measured speed departs this far from the drive model's [rad/s] for "
        "watch_periods periods in a row stops the robot; null: no watch.",
        gt=0,
        le=1000,
    )
    slip_limit: Real | None = _field(
        0.01,
        "Distance the wheels may slip working against each other within slip_window before the "
        "robot is stopped, as the encoders' disagreement with one rigid twist measures it (a "
        "wheel held or dragged; a robot sliding as a whole shows little of it) [m]; null: no "
        "limit.",
        gt=0,
        le=1000,
    )
    slip_window: Real = _field(
        1.0,
        "The time slip_limit counts over [s]: wheels whose radii differ a little disagree "
        "steadily, slip comes in bursts.",
        gt=0,
        le=3600,
    )
    commissioning: bool = _field(
        False,
        "Before the run, drive forward slowly, stop, turn slowly (about 7 cm and 0.3 rad) and "
        "check the wheels against robot.imu, or without one the forward acceleration's torque "
        "against the configured robot's (controller.torque_check): a reversed motor or a wrong "
        "wheel radius is found before the robot goes far.",
    )
    delay_tolerance: Real | None = _field(
        0.025,
        "How far the bus's round trip as start-up measures it (an SDO read to its answer, less "
        "one period) may exceed controller.dead_time before a warning says the compensation "
        "assumes too little [s]; null: not checked.",
        gt=0,
        le=10,
    )
    imu_heading_limit: Real | None = _field(
        0.01,
        "With robot.imu: the heading the wheels and the gyroscope may disagree by within 0.5 s "
        "before the robot is stopped [rad]; null: not checked.",
        gt=0,
        le=10,
    )
    imu_slip_limit: Real | None = _field(
        0.05,
        "With robot.imu: how far the body's velocity (the accelerometer's) may depart from the "
        "wheels' twist before the robot is stopped [m/s]; null: not checked.",
        gt=0,
        le=10,
    )
    imu_on_fault: Literal["stop", "warn"] = _field(
        "stop", "What a disagreement between the IMU and the wheels does: stop the robot, or warn."
    )
    watch_periods: StrictInt = _field(
        25, "Periods in a row of departure that stop the robot (the wheel watch).", ge=1, le=10000
    )
    encoder_check: Literal["stop", "warn", "off"] = _field(
        "stop",
        "Each drive's reported position against the integral of its reported velocity, and "
        "frames repeated unchanged while the wheel should move (controller/encoder_check.py): "
        "a drive whose encoder is inconsistent stops the robot, is warned of once, or is not "
        "checked.",
    )
    torque_check: Literal["stop", "warn", "off"] = _field(
        "stop",
        "Each wheel's torque (the drives' Get_Iq, requested by RTR every period where "
        "drive.iq_period is 0) against the torque the configured robot needs for the motion the "
        "odometry reports (controller/torque_check.py): wheels that fight each other (a motor "
        "turning against robot.directions) stop the robot, are warned of once, or are not "
        "checked.",
    )
    encoder_polling: bool = _field(
        False,
        "Request Get_Encoder_Estimates by RTR every period (drives whose cyclic encoder rate is "
        "off or too slow for stale_periods).",
    )
    compensation: bool = _field(
        True, "Predict over the drives' dead time and feed their lag forward (the keys below)."
    )
    drive_lag: Real = _field(
        0.012, "The drives' velocity lag time constant, as measured by identify [s].", ge=0, le=1
    )
    dead_time: Real = _field(
        0.0, "From a velocity command to the drive's response, as measured by identify [s].",
        ge=0, le=0.5,
    )  # fmt: skip
    ramp_rate: Real | None = _field(
        60.0,
        "The drives' VEL_RAMP rate, as measured by identify; the law's yaw rate changes within "
        "it; absent: none [rev/s^2].",
        gt=0,
    )


class Supervisor(Section):
    """Keeps the active sigma off the singularity det A_0 = -v1 = 0 (paper's errata, point 5)."""

    min_sagittal_speed: Real = _field(
        0.4, "Energy-saving mode is activated only once |v1| reaches this [m/s].", gt=0
    )
    fallback_sagittal_speed: Real = _field(
        0.15, "Energy-saving mode falls back to dexterous below this |v1| [m/s].", gt=0
    )
    max_yaw_rate: Real | None = _field(
        None,
        "Energy-saving mode is activated only if its yaw rate stays below [rad/s]; absent: "
        "derived from the robot (controller/limits.py: the yaw rate whose centripetal "
        "acceleration at the reference's top speed the law's grip allows).",
        gt=0,
    )

    @model_validator(mode="after")
    def _hysteresis(self) -> Supervisor:
        if self.fallback_sagittal_speed >= self.min_sagittal_speed:
            raise ValueError(
                "fallback_sagittal_speed must be below min_sagittal_speed (hysteresis)"
            )
        return self


class Limits(Section):
    """What the law may ask of the robot (controller/limits.py): every period the demand (the
    position's acceleration and the yaw rate's change, and the wheel speeds and torques they
    imply) is kept within the floor's grip, the drives' ramp and current limit, and
    ``robot.max_wheel_speed``; a start off the reference is joined along a planned way.

    The robot's mass, yaw inertia, centre of mass, wheel inertia, floor friction and rolling
    resistance are read from ``plant`` (the robot, simulated or real), the current limit, torque
    constant and friction from ``drive``, the ramp from ``controller.ramp_rate``.
    """

    enabled: bool = _field(
        True, "Keep the law's demand within the robot's limits; false: the law as the paper has it."
    )
    grip_margin: Real = _field(
        0.7,
        "Share of the floor's grip (plant.friction_coefficient times each wheel's load) a wheel "
        "may be asked for [-].",
        gt=0,
        le=1,
    )
    current_margin: Real = _field(
        0.8, "Share of the drives' torque at drive.current_limit a wheel may be asked for [-].",
        gt=0, le=1,
    )  # fmt: skip
    join: bool = _field(
        True,
        "Plan the way from where the robot starts (and resumes) onto the reference: the "
        "reference carries an offset that decays to zero within the robot's limits.",
    )
    join_share: Real = _field(
        0.6,
        "Share of the robot's acceleration and yaw acceleration the join plans with (the rest "
        "is the law's feedback's, the noise's and the reference's own) [-].",
        gt=0,
        le=1,
    )
    max_limited_share: Real = _field(
        0.05,
        "A run in which more than this share of the periods after settle_time had its demand "
        "scaled ends 'limited' (exit 1) [-].",
        ge=0,
        le=1,
    )
    max_rms_error: Real | None = _field(
        0.05,
        "A run whose position error (odometry against the reference) after settle_time and "
        "after the join has a larger RMS ends 'limited' (exit 1) [m]; null: no bound.",
        gt=0,
    )


class Energy(Section):
    """Power proxy P = F (|v1| + c_t |v2|) + T |v3| [W]; c_t ~ 2 per the paper's citation."""

    sagittal_force: Real = _field(20.0, "Resistive force of sagittal motion F [N].", ge=0)
    transversal_factor: Real = _field(2.0, "Cost of transversal over sagittal motion c_t.", ge=0)
    yaw_torque: Real = _field(4.0, "Resistive torque of turning T [N m].", ge=0)


class Identification(Section):
    """What ``mecanum-hil identify --energy`` runs (docs/plant.md, "The losses, identified").

    Steady motion forward, sideways, diagonally and spinning, each speed both ways, from where
    the robot stands, within a floor area centred on it; first, unless ``stand`` is false, the
    wheels spun free on a stand.
    """

    area: Pair = _field(
        (3.0, 3.0),
        "The floor area the robot's centre may cross, centred on where it stands: its length "
        "along the robot's forward axis and its width [m].",
    )
    speeds: tuple[Real, ...] = _field(
        (0.25, 0.5, 1.0),
        "Speeds of the steady motions [m/s] (the spin: its wheels' rim speed); 1 to 6 of them.",
        min_length=1,
        max_length=6,
    )
    settle: Real = _field(
        0.4, "From the end of the drives' ramp to the window measured [s].", ge=0.1, le=10
    )
    window: Real = _field(0.6, "Steady motion measured on each leg [s].", ge=0.1, le=60)
    stand: bool = _field(
        True,
        "A phase with the wheels off the floor first (the simulated robot: plant.on_blocks; a "
        "real one: on a stand, the command waits for the operator), which tells the "
        "drivetrain's Coulomb friction from the wheels' rolling resistance; false: their sum "
        "is fitted (as drive.coulomb_friction, plant.rolling_resistance 0).",
    )

    @field_validator("area")
    @classmethod
    def _positive_area(cls, area: tuple[float, float]) -> tuple[float, float]:
        if min(area) <= 0:
            raise ValueError(f"area {list(area)}: both sides must be > 0")
        return area

    @field_validator("speeds")
    @classmethod
    def _positive_speeds(cls, speeds: tuple[float, ...]) -> tuple[float, ...]:
        if any(not 0 < s <= 10 for s in speeds):
            raise ValueError(f"speeds {list(speeds)}: each must be > 0 and <= 10")
        if len(set(speeds)) != len(speeds):
            raise ValueError(f"speeds {list(speeds)}: each at most once")
        return speeds


class Drive(Section):
    """The motor drives (ODrive-like axes, their motors and gearboxes) and their simulation.

    The defaults describe an ODrive with a D6374 150 KV motor behind a 5:1 planetary gearbox
    (docs/plant.md: each value's source).
    """

    vel_gain: Real = _field(
        0.5, "Velocity loop proportional gain [Nm/(rev/s)] (Set_Vel_Gains).", gt=0, le=100
    )
    vel_integrator_gain: Real = _field(
        1.0,
        "Velocity loop integrator gain [Nm/(rev/s s)] (Set_Vel_Gains); the kinematic plant's "
        "ideal loop does not use it.",
        ge=0,
        le=1000,
    )
    input_mode: Literal["vel_ramp", "passthrough"] = _field(
        "vel_ramp", "VEL_RAMP limits the setpoint's rate; PASSTHROUGH follows it at once."
    )
    vel_ramp_rate: Real = _field(
        60.0,
        "Setpoint ramp in VEL_RAMP mode [rev/s^2] (the default: 3.8 m/s^2 at the rim of the "
        "default robot, below what the floor gives).",
        gt=0,
    )
    vel_limit: Real = _field(50.0, "Drive velocity limit, sent with Set_Limits [rev/s].", gt=0)
    current_limit: Real = _field(10.0, "Drive current limit, sent with Set_Limits [A].", gt=0)
    counts_per_rev: StrictInt = _field(8192, "Encoder resolution [counts/rev].", ge=1)
    encoder_period: Real = _field(
        0.01,
        "Period of the cyclic Get_Encoder_Estimates (the drive's encoder_msg_rate_ms) [s]; 0: off.",
        ge=0,
        le=1,
    )
    heartbeat_period: Real = _field(
        0.1, "Period of the cyclic Heartbeat (heartbeat_msg_rate_ms) [s]; 0: off.", ge=0, le=10
    )
    error_period: Real = _field(0.0, "Period of the cyclic Get_Error [s]; 0: off.", ge=0, le=10)
    iq_period: Real = _field(0.0, "Period of the cyclic Get_Iq [s]; 0: off.", ge=0, le=10)
    temperature_period: Real = _field(
        0.0, "Period of the cyclic Get_Temperature [s]; 0: off.", ge=0, le=10
    )
    bus_voltage_period: Real = _field(
        0.0, "Period of the cyclic Get_Bus_Voltage_Current [s]; 0: off.", ge=0, le=10
    )
    torques_period: Real = _field(0.0, "Period of the cyclic Get_Torques [s]; 0: off.", ge=0, le=10)
    powers_period: Real = _field(0.0, "Period of the cyclic Get_Powers [s]; 0: off.", ge=0, le=10)
    watchdog_timeout: Real | None = _field(
        0.2,
        "A drive with no frame for this long disarms (WATCHDOG_TIMER_EXPIRED) [s]; null: off.",
        gt=0,
        le=10,
    )
    bus_voltage: Real = _field(24.0, "DC bus voltage of the simulated drives [V].", gt=0, le=100)
    torque_constant: Real = _field(0.0551, "Motor torque constant Kt [Nm/A].", gt=0, le=10)
    phase_resistance: Real = _field(0.039, "Motor phase resistance [ohm].", ge=0, le=100)
    rotor_inertia: Real = _field(1.7e-4, "The motor rotor's inertia [kg m^2].", gt=0, le=10)
    viscous_friction: Real = _field(
        1e-4, "Viscous friction of motor and gearbox, at the motor shaft [Nm s/rad].", ge=0, le=10
    )
    coulomb_friction: Real = _field(
        0.03, "Coulomb friction of motor and gearbox, at the motor shaft [Nm].", ge=0, le=10
    )
    pos_gain: Real = _field(20.0, "Position loop gain [(rev/s)/rev].", ge=0, le=10000)
    torque_ramp_rate: Real = _field(0.01, "Setpoint ramp in TORQUE_RAMP mode [Nm/s].", gt=0)
    input_filter_bandwidth: Real = _field(
        2.0, "Bandwidth of POS_FILTER input mode [rad/s].", gt=0, le=1000
    )
    calibrated: bool = _field(
        True, "The drives start calibrated (saved calibration); false: they must calibrate first."
    )
    calibration_time: Real = _field(
        0.5, "How long a simulated calibration procedure takes [s].", ge=0, le=60
    )
    homing_time: Real = _field(0.5, "How long simulated homing takes [s].", ge=0, le=60)
    reboot_time: Real = _field(
        0.3, "How long a simulated drive is off the bus after a Reboot [s].", ge=0, le=60
    )
    physics_step: Real = _field(
        0.002,
        "Largest integration step of the simulated axes and plant [s]; the step taken divides "
        "the control period.",
        ge=1e-5,
        le=0.01,
    )


class Plant(Section):
    """The robot the simulated drives move (docs/plant.md: each value's source).

    ``dynamic``: a rigid body on four Mecanum wheels; the rollers roll freely along their
    rolling direction against their bearings and the floor, and grip along their axis through
    Coulomb friction that saturates at mu N. ``kinematic``: the wheels follow their velocity
    setpoints through the ideal loop's lag and move the robot by the forward kinematics (the
    exact model the controller compensates).
    """

    model: Literal["dynamic", "kinematic"] = _field(
        "dynamic", "dynamic: mass, rollers, floor and slip; kinematic: the exact model."
    )
    mass: Real = _field(25.0, "The robot's mass, wheels and load included [kg].", gt=0, le=10000)
    yaw_inertia: Real = _field(
        1.08, "Yaw inertia about the centre of mass [kg m^2].", gt=0, le=100000
    )
    com_offset: Pair = _field(
        (0.0, 0.0),
        "Centre of mass from the centre of the wheels, body frame (forward, left) [m]; it "
        "shares the load among the wheels.",
    )
    wheel_inertia: Real = _field(
        7e-4, "Each wheel's inertia about its axle, rollers included [kg m^2].", ge=0, le=100
    )
    roller_radius: Real = _field(
        0.007, "The rollers' radius where they touch the floor [m].", gt=0, le=1.0
    )
    friction_coefficient: Real = _field(
        0.7, "Roller-floor friction coefficient mu [-].", gt=0, le=3.0
    )
    slip_velocity: Real = _field(
        1e-5,
        "Slip speed at which the regularized Coulomb friction reaches 76 % of mu N [m/s].",
        gt=0,
        le=1.0,
    )
    rolling_resistance: Real = _field(
        0.01, "Rolling resistance of the wheel's turn, per newton of load [-].", ge=0, le=1.0
    )
    roller_rolling_resistance: Real = _field(
        0.027, "Rolling resistance of a roller's turn, per newton of load [-].", ge=0, le=1.0
    )
    roller_bearing_friction: Real = _field(
        0.15, "Friction coefficient of the rollers' plain bearings [-].", ge=0, le=2.0
    )
    roller_pin_radius: Real = _field(
        0.002, "Radius of the pins the rollers turn on [m].", ge=0, le=0.1
    )
    on_blocks: bool = _field(
        False, "The robot stands on blocks: the wheels turn free of the floor (identify)."
    )


class Bus(Section):
    """Where the CAN frames go."""

    interface: Literal["virtual", "socketcan", "remote", "udp_multicast", "slcan"] = _field(
        "virtual", "python-can interface (slcan: a serial-line adapter)."
    )
    channel: str = _field(
        "mecanum-hil",
        "python-can channel (can0 for socketcan; /dev/ttyACM0, DEVICE@BAUD or "
        "socket://HOST:PORT for slcan).",
        min_length=1,
    )
    bitrate: StrictInt = _field(
        1_000_000,
        "Bus bitrate [bit/s]: bus-load figures, can-up, and the S code sent to an slcan adapter.",
        ge=10_000,
        le=1_000_000,
    )

    @field_validator("bitrate")
    @classmethod
    def _slcan_bitrate(cls, value: int, info: ValidationInfo) -> int:
        if info.data.get("interface") == "slcan" and value not in SLCAN_BITRATES:
            rates = ", ".join(map(str, SLCAN_BITRATES))
            raise ValueError(f"an slcan adapter takes one of {rates}")
        return value


SLCAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 750_000, 1_000_000)
"""The bitrates of the SLCAN codes S0..S8 [bit/s]."""


class Operator(Section):
    """The operator command channel (line protocol)."""

    host: str = _field("127.0.0.1", "TCP address to serve on; anything but loopback needs a token.")
    port: StrictInt = _field(7700, "TCP port (0 picks a free one).", ge=0, le=65535)
    token: str | None = _field(
        None, "Shared secret a client presents with AUTH before commands.", min_length=8
    )
    serial_url: str | None = _field(
        None, "pyserial URL of a radio link (e.g. /dev/ttyUSB0, loop://)."
    )
    enabled: bool = _field(True, "Serve the TCP channel during run and controller.")
    max_connections: StrictInt = _field(
        8,
        "Simultaneous TCP clients of the operator's (authenticated, or any without a token); "
        "as many again not yet authenticated.",
        ge=1,
        le=1000,
    )
    idle_timeout: Real = _field(
        10.0,
        "A TCP client that sends no line for this long, or has not authenticated this long "
        "after it connected, is closed [s].",
        gt=0,
        le=3600,
    )

    @model_validator(mode="after")
    def _token_off_loopback(self) -> Operator:
        if self.host not in ("127.0.0.1", "::1", "localhost") and self.token is None:
            raise ValueError(f"host {self.host} is not loopback: a token is required")
        return self


class Recording(Section):
    """What a real-time run does when its recorder process is lost."""

    on_loss: Literal["stop", "continue"] = _field(
        "stop",
        "The recorder process died: stop the run (the drives to zero and IDLE), or continue "
        "unrecorded; either way what was not recorded is counted in recording_lost.",
    )


ROS_NAME = r"^[A-Za-z][A-Za-z0-9_]*$"
ROS_NAMESPACE = r"^(/?[A-Za-z][A-Za-z0-9_]*)*/?$|^$"
Variance = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, le=1e9)]
DEFAULT_POSE_COVARIANCE = (0.001, 0.001, 1e6, 1e6, 1e6, 0.01)
DEFAULT_TWIST_COVARIANCE = (0.001, 0.001, 1e6, 1e6, 1e6, 0.01)


class Ros(Section):
    """The ROS 2 bridge of ``--ros`` (``pip install 'mecanum-hil[ros]'``; docs/ros2.md)."""

    node_name: str = _field(
        "mecanum_hil", "Name of the ROS 2 node.", pattern=ROS_NAME, max_length=64
    )
    namespace: str = _field(
        "",
        "Namespace of the node's topics and services ('' for none, e.g. /robot1).",
        pattern=ROS_NAMESPACE,
        max_length=128,
    )
    odom_frame_id: str = _field(
        "odom",
        "Frame of odom's pose (REP 105), of reference_pose and sim/true_pose.",
        pattern=ROS_NAME,
        max_length=64,
    )
    base_frame_id: str = _field(
        "base_link",
        "odom's child frame: the robot's body (REP 105).",
        pattern=ROS_NAME,
        max_length=64,
    )
    rate_hz: Real | None = _field(
        None,
        "Rate of odom, joint_states, mode, sigma, reference_pose and sim/true_pose [Hz]; "
        "null: every control period. It divides the loop rate (rounded to whole periods).",
        gt=0,
        le=2000,
    )
    diagnostics_rate_hz: Real = _field(
        1.0, "Rate of /diagnostics [Hz] (diagnostic_updater's default).", gt=0, le=100
    )
    pose_covariance_diagonal: tuple[Variance, Variance, Variance, Variance, Variance, Variance] = (
        _field(
            DEFAULT_POSE_COVARIANCE,
            "Diagonal of odom's pose covariance (x, y, z, roll, pitch, yaw) [m^2, rad^2]: a "
            "planar robot's z, roll and pitch are unknown, hence large.",
        )
    )
    twist_covariance_diagonal: tuple[Variance, Variance, Variance, Variance, Variance, Variance] = (
        _field(
            DEFAULT_TWIST_COVARIANCE,
            "Diagonal of odom's twist covariance (vx, vy, vz, wx, wy, wz) [(m/s)^2, (rad/s)^2].",
        )
    )
    realtime_factor: Real = _field(
        1.0,
        "Lockstep runs with --ros: simulated seconds per wall second (1: paced to real time, "
        "as ROS tools expect; 0: as fast as the loop and the publisher go). Stamps and /clock "
        "are simulated time either way; real-time runners ignore it.",
        ge=0,
        le=1000,
    )
    wait_for_subscriber: Real = _field(
        0.0,
        "Before the run starts, wait up to this long for a subscriber of odom [s] (DDS "
        "discovery takes a second or so: a tool started first then sees the run from its "
        "first period); 0: start at once.",
        ge=0,
        le=600,
    )
    twist_timeout: Real = _field(
        0.5,
        "reference_twist: the reference moves by the last twist for this long after it [s]; "
        "no twist for that long, and it holds where it is.",
        gt=0,
        le=10,
    )
    queue_seconds: Real = _field(
        2.0,
        "Periods of records the queue to the publisher holds [s]; a real-time loop drops "
        "what does not fit (ros.dropped in summary.json), a lockstep run waits for room.",
        gt=0,
        le=60,
    )


Probability = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, le=1.0)]


class Burst(Section):
    """Total loss for ``length`` seconds every ``every`` seconds."""

    every: Real = _field(description="Period of the bursts [s].", gt=0)
    length: Real = _field(description="Length of each burst [s].", ge=0)

    @model_validator(mode="after")
    def _shorter(self) -> Burst:
        if self.length >= self.every:
            raise ValueError(f"length {self.length} must be below every {self.every}")
        return self


class Reboot(Section):
    """One drive restarting at a time, as after a brown-out (its supply dipped): off the bus for
    ``drive.reboot_time``, then IDLE, errors cleared, its position counted again from 0."""

    node: StrictInt = _field(
        description="The drive's node ID (one of robot.node_ids).", ge=0, le=63
    )
    at: Real = _field(description="When it restarts [s].", ge=0)


WheelKey = Literal["fl", "fr", "rr", "rl"]


class EncoderFreeze(Section):
    """One drive's Get_Encoder_Estimates frozen from a time on, as a drive whose encoder (or its
    estimator) hangs sends it: ``position``, the position held while the velocity stays live
    (an encoder whose counts stop, the velocity from another source); ``frame``, both values
    held, the same frame repeated."""

    wheel: WheelKey = _field(description="The wheel whose drive's encoder freezes.")
    at: Real = _field(description="From this time on [s].", ge=0)
    what: Literal["position", "frame"] = _field(
        "position", "position: Pos_Estimate held, Vel_Estimate live; frame: both held."
    )


class PlantFaults(Section):
    """The simulated robot built otherwise than its scenario's ``robot`` says, from the start
    (a configuration that lies about the robot): the controller keeps ``robot``'s values."""

    reversed_wheel: WheelKey | None = _field(
        None,
        "This wheel turns the other way from what its motor does (robot.directions is wrong "
        "for it: the motor wired or mounted the other way); absent: none.",
    )
    wheel_radius: Real | None = _field(
        None,
        "The simulated wheels' radius [m] in place of robot.wheel_radius (worn or other "
        "wheels); absent: robot.wheel_radius.",
        gt=0,
        le=1.0,
    )


class ForeignDevice(Section):
    """Another device on the bus: heartbeats (CAN Simple's ID 0x001 of its node) at a rate,
    sent by the simulated drives' process."""

    node: StrictInt = _field(
        description="Its node ID (0..63), none of robot.node_ids.", ge=0, le=63
    )
    rate: Real = _field(200.0, "Heartbeats per second [Hz].", gt=0, le=2000)
    at: Real = _field(0.0, "From this time on [s].", ge=0)


class FrictionPatch(Section):
    """A patch of low friction on the floor (a wet or oily spot): a disc in the world frame
    where the floor's friction coefficient is another, from a time on (dynamic plant only)."""

    center: Pair = _field(description="Centre of the disc, world frame [m].")
    radius: Real = _field(description="Radius of the disc [m].", gt=0, le=1000)
    friction_coefficient: Real = _field(
        description="The floor's mu inside the disc [-] (plant.friction_coefficient outside).",
        gt=0,
        le=3,
    )
    at: Real = _field(0.0, "From this time on [s].", ge=0)


class Push(Section):
    """A push: a constant force on the body at its centre of mass, world frame, for a while
    (someone bumping the robot; dynamic plant only)."""

    at: Real = _field(description="When the push starts [s].", ge=0)
    force: Pair = _field(description="(Fx, Fy), world frame [N].")
    duration: Real = _field(description="How long it lasts [s].", gt=0, le=60)

    @field_validator("force")
    @classmethod
    def _bounded(cls, force: tuple[float, float]) -> tuple[float, float]:
        if math.hypot(*force) > 10000.0:
            raise ValueError("a push of more than 10 kN")
        return force


class Faults(Section):
    """Fault injection on the bus and on the nodes; times [s] on the run clock (with start-up)."""

    seed: StrictInt = _field(0, "Seed of every random fault.", ge=0)
    drop_rate: Probability = _field(0.0, "Each frame lost with this probability.")
    burst: Burst | None = _field(None, "Periodic total loss.")
    delay: Real = _field(0.0, "Latency added to every frame [s].", ge=0, le=1.0)
    duplicate_rate: Probability = _field(0.0, "Each frame sent twice with this probability.")
    reorder_rate: Probability = _field(
        0.0, "Each frame swapped with the next with this probability."
    )
    corrupt_rate: Probability = _field(
        0.0,
        "A random byte flipped with this probability (CAN's CRC would catch it; a bad driver not).",
    )
    send_error_rate: Probability = _field(
        0.0, "A send raises CanOperationError with this probability."
    )
    bus_off_at: Real | None = _field(None, "From this time every send raises (bus-off) [s].", ge=0)
    firmware_stop_at: Real | None = _field(
        None, "The motor-driver simulator stops answering [s].", ge=0
    )
    controller_stop_at: Real | None = _field(None, "The controller stops sending [s].", ge=0)
    direction: Literal["both", "to_drives", "to_host"] = _field(
        "both", "Which frames the bus faults hit: host -> drives, drives -> host, or both."
    )
    until: Real | None = _field(
        None,
        "The bus faults (drops, bursts, delay, duplicates, reordering, corruption, send errors) "
        "act only before this time [s]; absent: the whole run.",
        ge=0,
    )
    reboot: Reboot | None = _field(None, "One drive restarting at a time (a brown-out).")
    encoder_freeze: EncoderFreeze | None = _field(
        None, "One drive's encoder position, or its whole frame, frozen from a time on."
    )
    plant: PlantFaults | None = _field(
        None, "The simulated robot otherwise than robot says (a reversed motor, a wheel radius)."
    )
    foreign: ForeignDevice | None = _field(None, "Another device's heartbeats on the bus.")
    patch: FrictionPatch | None = _field(None, "A patch of low friction on the floor.")
    push: Push | None = _field(None, "A force on the body for a while.")


class Scenario(Section):
    """A complete scenario: robot, initial state, references, gains, mode schedule, noise."""

    duration: Real = _field(description="Simulated time [s].", gt=0, le=86400)
    settle_time: Real = _field(0.0, "Metrics are taken after this time [s].", ge=0)
    robot: Robot = _field(description="Geometry, limits and drive wiring.")
    initial_state: InitialState = _field(InitialState(), "State at t = 0.")
    trajectory: Trajectory = _field(description="Desired position and orientation.")
    gains: Gains = _field(description="Gains of eq. (control2).")
    sigma: SigmaSchedule = _field(description="The scripted requested mode.")
    noise: Noise | None = _field(None, "Actuation noise; absent means none.")
    controller: ControllerSettings = _field(ControllerSettings(), "Loop rate and safety bounds.")
    supervisor: Supervisor = _field(Supervisor(), "When energy-saving mode may be active.")
    limits: Limits = _field(Limits(), "What the law may ask of the robot.")
    energy: Energy = _field(Energy(), "The power proxy of the energy figures.")
    identification: Identification = _field(
        Identification(), "The experiment of identify --energy."
    )
    drive: Drive = _field(Drive(), "The motor drives and their simulation.")
    plant: Plant = _field(Plant(), "The robot the simulated drives move.")
    bus: Bus = _field(Bus(), "The CAN interface.")
    operator: Operator = _field(Operator(), "The operator command channel.")
    recording: Recording = _field(Recording(), "The recorder of real-time runs.")
    ros: Ros = _field(Ros(), "The ROS 2 bridge (--ros).")
    faults: Faults | None = _field(None, "Fault injection; absent means none.")

    @model_validator(mode="after")
    def _times_within_run(self) -> Scenario:
        if self.settle_time >= self.duration:
            raise ValueError(
                f"settle_time {self.settle_time} must be below duration {self.duration}"
            )
        for time, _ in self.sigma.switches:
            if time > self.duration:
                raise ValueError(
                    f"sigma.switches: switch at {time} s is after duration {self.duration}"
                )
        return self

    @model_validator(mode="after")
    def _reboot_of_a_drive(self) -> Scenario:
        reboot = self.faults.reboot if self.faults is not None else None
        if reboot is not None and reboot.node not in self.robot.node_ids.values():
            raise ValueError(
                f"faults.reboot.node {reboot.node} is none of the robot's drives (robot.node_ids)"
            )
        return self

    @model_validator(mode="after")
    def _commissioning_has_a_witness(self) -> Scenario:
        settings = self.controller
        if settings.commissioning and self.robot.imu is None and settings.torque_check == "off":
            raise ValueError(
                "controller.commissioning checks the wheels against the robot's IMU or their "
                "torques: set robot.imu, or controller.torque_check to stop or warn"
            )
        return self

    @model_validator(mode="after")
    def _faults_fit_the_robot(self) -> Scenario:
        faults = self.faults
        if faults is None:
            return self
        foreign = faults.foreign
        if foreign is not None and foreign.node in self.robot.node_ids.values():
            raise ValueError(
                f"faults.foreign.node {foreign.node} is a drive of the robot's "
                "(robot.node_ids): a foreign device needs another node ID"
            )
        for key in ("patch", "push"):
            if getattr(faults, key) is not None and self.plant.model != "dynamic":
                raise ValueError(
                    f"faults.{key} acts on forces: it needs plant.model dynamic "
                    f"(not {self.plant.model})"
                )
        return self

    @model_validator(mode="after")
    def _com_inside_wheels(self) -> Scenario:
        cx, cy = self.plant.com_offset
        if abs(cx) / self.robot.half_length + abs(cy) / self.robot.half_width >= 0.99:
            raise ValueError(
                f"plant.com_offset {list(self.plant.com_offset)}: a wheel would lift, "
                "|x| / robot.half_length + |y| / robot.half_width must stay below 0.99"
            )
        return self

    @property
    def period(self) -> float:
        """Control period [s]."""
        return 1.0 / self.controller.rate_hz

    @property
    def physics_step(self) -> float:
        """The simulated drives' integration step [s]: the largest not above
        ``drive.physics_step`` that divides the control period, so that every command meets the
        plant at the same point of a step (a 5 ms period on 2 ms steps alternates 2 and 3 steps
        a command, and a lockstep run at 200 Hz tracked to 1.5 mm instead of 0.45 mm)."""
        period = self.period
        return period / math.ceil(period / self.drive.physics_step - 1e-9)


MAX_FILE_SIZE = 1 << 20
"""The largest scenario file read [bytes]: a real one is a few kilobytes."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe loader that refuses duplicate keys (PyYAML silently keeps the last)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    mapping: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node)
        if key in mapping:
            raise ConfigError(f"duplicate key {key!r} at line {key_node.start_mark.line + 1}")
        mapping[key] = loader.construct_object(value_node, deep=True)
    return mapping


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _key_path(data: Any, loc: tuple[Any, ...]) -> str:
    """Join a pydantic error location into a key path, dropping union tags."""
    parts: list[str] = []
    node = data
    for element in loc:
        if isinstance(node, dict) and element not in node and node.get("type") == element:
            continue  # a discriminated union's tag, not a key of the file
        if isinstance(element, int):
            parts.append(f"[{element}]")
        else:
            parts.append(("." if parts else "") + str(element))
        try:
            node = node[element]
        except (KeyError, IndexError, TypeError):
            node = None
    return "".join(parts) or "(top level)"


def _describe(error: Any, data: Any) -> str:
    path = _key_path(data, tuple(error["loc"]))
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "missing":
        return f"{path}: required key is missing"
    if error["type"] == "extra_forbidden":
        return f"{path}: unknown key"
    if isinstance(error["input"], dict):  # a check across keys: the message names them
        return message if not error["loc"] else f"{path}: {message}"
    return f"{path} = {error['input']!r}: {message}"


ModelT = TypeVar("ModelT", bound=BaseModel)


def validate_model(
    model: type[ModelT], data: Any, source: str, describe: Callable[[Any], str]
) -> ModelT:
    """Validate a parsed mapping into ``model``, or raise a one-line ConfigError whose text
    ``describe`` makes from the first of pydantic's errors (the others are counted).

    A required key missing beside an unknown key is most often one misspelled key: both are
    named, the unknown first; an unknown key is given the closest key it may have meant."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of keys at the top level")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        named = _named_errors(errors)
        text = "; ".join(describe(e) + _did_you_mean(model, e, errors) for e in named)
        more = len(errors) - len(named)
        raise ConfigError(f"{source}: {text}" + (f" (and {more} more)" if more else "")) from None


def _named_errors(errors: list[Any]) -> list[Any]:
    """The errors a message names: the first; when it is a missing key and a key is unknown
    (beside it if one is), that unknown key before it."""
    first = errors[0]
    unknown = [e for e in errors if e["type"] == "extra_forbidden"]
    if first["type"] != "missing" or not unknown:
        return [first]
    beside = [e for e in unknown if e["loc"][:-1] == first["loc"][:-1]]
    return [(beside or unknown)[0], first]


def _did_you_mean(model: type[BaseModel], error: Any, errors: list[Any]) -> str:
    """`` (did you mean KEY?)`` for an unknown key close to a key of its section (difflib)."""
    if error["type"] != "extra_forbidden":
        return ""
    parent, key = tuple(error["loc"][:-1]), str(error["loc"][-1])
    missing = [
        str(e["loc"][-1]) for e in errors if e["type"] == "missing" and e["loc"][:-1] == parent
    ]
    close = difflib.get_close_matches(key, [*missing, *_keys_at(model, parent)], n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _keys_at(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """The keys of the section at ``loc`` in ``model``; none where the schema there is not
    one section (a union of sections, a list, a mapping of free keys)."""
    section: Any = model
    for element in loc:
        field = section.model_fields.get(element) if isinstance(element, str) else None
        if field is None:
            return []
        kinds = [field.annotation, *typing.get_args(field.annotation)]
        sections = {k for k in kinds if isinstance(k, type) and issubclass(k, BaseModel)}
        if len(sections) != 1:
            return []
        section = sections.pop()
    return list(section.model_fields)


def validate(data: Any, source: str = "config") -> Scenario:
    """Validate parsed YAML data into a :class:`Scenario`, or raise a one-line ConfigError."""
    if data is None:
        raise ConfigError(f"{source}: the file is empty")
    return validate_model(Scenario, data, source, lambda error: _describe(error, data))


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    return validate(read_yaml(path), path.name)


def override(scenario: Scenario, changes: Mapping[str, Any], source: str = "override") -> Scenario:
    """``scenario`` with ``changes``, validated as a scenario file is (a ConfigError named
    ``source`` otherwise). Every edit of a scenario the stack makes is made here.

    ``changes``: values by dotted key (``"controller.rate_hz"``, ``"operator.enabled"``); a
    key's value replaces the whole of it (a section given as a mapping replaces that section),
    and a section that is null is made from its given keys."""
    data = scenario.model_dump(mode="python")
    for dotted, value in changes.items():
        *path, key = dotted.split(".")
        section = data
        for name in path:
            if section.get(name) is None:
                section[name] = {}
            section = section[name]
        section[key] = value
    return validate(data, source)


def shortened(scenario: Scenario, seconds: float, *, longer: bool = False) -> Scenario:
    """``scenario`` ending after ``seconds`` [s]: its settle_time at most half of them, the
    sigma switches after them dropped. Every run of the stack cut to a length is made here
    (``--duration``, the bench's, the kill matrix's).

    ``longer``: ``seconds`` may also exceed the scenario's duration (its references go on: the
    bench's runs of a fixed length); otherwise that is a ConfigError, as ``seconds <= 0`` is.
    """
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"{seconds:g} s: a run lasts more than 0 s")
    if seconds > scenario.duration and not longer:
        raise ConfigError(f"{seconds:g} s is longer than the scenario ({scenario.duration:g} s)")
    changes = {
        "duration": seconds,
        "settle_time": min(scenario.settle_time, seconds / 2),
        "sigma.switches": [s for s in scenario.sigma.model_dump()["switches"] if s[0] <= seconds],
    }
    return override(scenario, changes, f"shortened to {seconds:g} s")


def read_yaml(path: Path) -> Any:
    """The parsed YAML of a file (duplicate keys refused), or a one-line ConfigError."""
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a directory, not a scenario file")
        size = path.stat().st_size
        if size > MAX_FILE_SIZE:
            raise ConfigError(
                f"{path}: {size} bytes is too large for a scenario file (at most {MAX_FILE_SIZE})"
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        ) from None
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text file (it holds NUL bytes)")
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path.name}: not valid YAML{where}") from None
    return data
