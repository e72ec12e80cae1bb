"""The dynamic plant against physics: roller geometry, loads, steady-state losses, slip, the
velocity loop, and its energy account (firmware_sim/mechanics/)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.firmware_sim.axis import Axis, AxisParams
from mecanum_hil.firmware_sim.mechanics import build
from mecanum_hil.firmware_sim.mechanics.contact import (
    GRAVITY,
    contacts,
    normal_loads,
    wheel_position,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, forward, inverse
from mecanum_hil.mecanum.noise import VelocityDisturbance, noise_process
from mecanum_hil.mecanum.protocol import ControlMode, InputMode, WheelScaling
from tests.conftest import BASE, CONFIG, scenario_data

MODELS = ("dynamic", "kinematic")
BASE_LAG = BASE["controller"]["drive_lag"]
"""The kinematic plant's lag on the default robot (J / vel_gain)."""


def dynamic(**sections):
    data = scenario_data(**sections)
    data["plant"]["model"] = "dynamic"
    data["initial_state"].update(v1=0.0, v2=0.0)  # the rig's axes start at rest
    return config.validate(data)


class Rig:
    """Four armed axes in velocity control on a drivetrain, no bus: the physics alone."""

    def __init__(self, scenario, input_mode=InputMode.VEL_RAMP):
        self.scenario = scenario
        self.plant = build(scenario)
        integrates = scenario.plant.model == "dynamic"
        params = AxisParams.of(scenario.drive)
        self.axes = [Axis(i, params, self.plant.motor_inertia, integrates) for i in range(4)]
        self.scaling = WheelScaling.of(scenario.robot)
        self.t = 0.0
        self.noise = None
        for axis in self.axes:
            axis.request_state(8, 0.0)
            axis.control.control_mode = ControlMode.VELOCITY_CONTROL
            axis.control.input_mode = input_mode
            axis.update_mode()

    def command(self, vx, vy, wz):
        """Every wheel at the inverse kinematics of the twist [m/s, m/s, rad/s]."""
        for axis, wheel, speed in zip(
            self.axes, WHEELS, inverse(self.scenario.robot.geometry, vx, vy, wz), strict=True
        ):
            axis.set_input_vel(self.scaling.to_motor(wheel, speed), 0.0)

    def wheel_speeds(self):
        """[rad/s] FL, FR, RR, RL."""
        return [
            self.scaling.to_wheel(w, a.velocity) for w, a in zip(WHEELS, self.axes, strict=True)
        ]

    def run(self, seconds, dt=0.002):
        plant = self.plant
        for _ in range(round(seconds / dt)):
            self.t += dt
            if self.noise is not None:
                plant.disturb(self.noise, self.t)
            laws = []
            for axis in self.axes:
                axis.last_frame = self.t
                laws.append(axis.law(self.t, dt))
            plant.step(laws, dt)
            for i, axis in enumerate(self.axes):
                axis.settle(
                    plant.motor_speed[i], plant.motor_angle[i], plant.motor_torque[i],
                    plant.mean_speed[i], dt,
                )  # fmt: skip


@given(
    vx=st.floats(-2, 2), vy=st.floats(-2, 2), wz=st.floats(-3, 3),
)  # fmt: skip
@settings(max_examples=200, deadline=None)
def test_the_rollers_grip_where_the_inverse_kinematics_turns_the_wheels(vx, vy, wz):
    scenario = dynamic()
    r = scenario.robot.wheel_radius
    wheels = inverse(scenario.robot.geometry, vx, vy, wz)
    for contact, omega in zip(contacts(scenario), wheels, strict=True):
        a0, a1, a2 = contact.alpha
        slip = a0 * vx + a1 * vy + a2 * wz - r * contact.ax * omega
        assert slip == pytest.approx(0.0, abs=1e-9)


def test_the_rollers_spin_only_when_the_robot_goes_sideways():
    scenario = dynamic()
    r = scenario.robot.wheel_radius
    for (vx, vy), expected in (((1.0, 0.0), 0.0), ((0.0, 1.0), math.sqrt(2.0))):
        wheels = inverse(scenario.robot.geometry, vx, vy, 0.0)
        for contact, omega in zip(contacts(scenario), wheels, strict=True):
            b0, b1, _ = contact.beta
            rho = b0 * vx + b1 * vy - r * contact.bx * omega
            assert abs(rho) == pytest.approx(expected, abs=1e-12)


@given(cx=st.floats(-0.19, 0.19), cy=st.floats(-0.14, 0.14), mass=st.floats(1.0, 200.0))
@settings(max_examples=200, deadline=None)
def test_the_wheel_loads_carry_the_weight_and_its_moments(cx, cy, mass):
    if abs(cx) / 0.2 + abs(cy) / 0.15 >= 0.99:
        with pytest.raises(config.ConfigError, match=r"plant\.com_offset"):
            dynamic(plant={"com_offset": [cx, cy], "mass": mass})
        return
    scenario = dynamic(plant={"com_offset": [cx, cy], "mass": mass})
    loads = normal_loads(scenario)
    weight = mass * GRAVITY
    positions = [wheel_position(scenario.robot, w) for w in WHEELS]
    assert sum(loads) == pytest.approx(weight, rel=1e-12)
    assert sum(n * x for n, (x, _) in zip(loads, positions, strict=True)) == pytest.approx(
        weight * cx, abs=1e-9 * weight
    )
    assert sum(n * y for n, (_, y) in zip(loads, positions, strict=True)) == pytest.approx(
        weight * cy, abs=1e-9 * weight
    )
    assert min(loads) > 0


def steady_losses(scenario, vx, vy):
    """The electrical power [W] that steady motion at (vx, vy) takes, from the parameters."""
    robot, plant, drive = scenario.robot, scenario.plant, scenario.drive
    gear, r = robot.gear_ratio, robot.wheel_radius
    bearing = plant.roller_bearing_friction * plant.roller_pin_radius / plant.roller_radius
    c_w, c_r = plant.rolling_resistance, plant.roller_rolling_resistance
    power = 0.0
    for load, omega in zip(
        normal_loads(scenario), inverse(robot.geometry, vx, vy, 0.0), strict=True
    ):
        motor = gear * abs(omega)  # [rad/s]
        friction = drive.viscous_friction * motor + drive.coulomb_friction * math.tanh(motor / 0.5)
        spin = abs(vy) * math.sqrt(2.0)  # the roller's rolling speed
        # The rolling resistances as one vector over the wheel's and the roller's rolling
        # speeds; the bearing carries the contact's force: the load and, sideways, as much
        # along the roller's axis as along its rolling direction (each wheel's share of the
        # body's balance), f_b = bearing |(N, f_b, f_b)| + the roller's rolling part.
        rolling = load * math.hypot(c_w * r * abs(omega), c_r * spin)
        share = c_r * c_r * spin / math.hypot(c_w * r * abs(omega), c_r * spin) if spin else 0.0
        f_b = 0.0
        for _ in range(20):
            f_b = bearing * math.sqrt(load * load + 2.0 * f_b * f_b) + share * load
        bearing_power = (f_b - share * load) * spin
        mechanical = gear * friction * abs(omega) + rolling + bearing_power
        torque = mechanical / motor  # what the motor makes [Nm]
        power += mechanical + 1.5 * drive.phase_resistance * (torque / drive.torque_constant) ** 2
    return power


@pytest.mark.parametrize("vx, vy", [(0.5, 0.0), (0.0, 0.5), (1.0, 0.0), (0.0, 0.25)])
def test_steady_motion_draws_the_sum_of_its_losses(vx, vy):
    rig = Rig(dynamic())
    rig.command(vx, vy, 0.0)
    rig.run(4.0)
    before = rig.plant.account()
    rig.run(1.0)
    after = rig.plant.account()
    drawn = after["electrical"] - before["electrical"]
    assert drawn == pytest.approx(steady_losses(rig.scenario, vx, vy), rel=0.005)
    u, v, w = rig.plant.twist
    assert (u, v, w) == pytest.approx((vx, vy, 0.0), abs=1e-4)


def test_the_account_closes_with_slip_noise_and_braking():
    # a slippery floor, no ramp: the wheels spin up faster than the floor lets the body follow
    scenario = dynamic(
        plant={"friction_coefficient": 0.2},
        drive={"current_limit": 30.0},
    )
    rig = Rig(scenario, InputMode.PASSTHROUGH)
    rig.noise = VelocityDisturbance(noise_process("continuous", 0.4, 0.1, 0.001, seed=3))
    rig.command(1.0, 0.3, 0.5)
    rig.run(1.0)
    rig.command(0.0, 0.0, 0.0)
    rig.run(1.0)
    account = rig.plant.account()
    assert account["slip"] > 1.0 and abs(account["disturbance"]) > 0.1
    assert abs(account["residual"]) < 1e-3 * account["electrical"]


def test_more_than_the_floor_gives_slips_and_the_encoders_overstate_the_distance():
    scenario = dynamic(plant={"friction_coefficient": 0.2}, drive={"current_limit": 30.0})
    rig = Rig(scenario, InputMode.PASSTHROUGH)
    rig.command(1.0, 0.0, 0.0)
    rig.run(0.2)
    u0 = rig.plant.twist[0]
    rig.run(0.2)
    # the wheels spin ahead of the body, which the floor accelerates at its limit: the
    # contact slides backward along the roller's axis; the floor's force lies on its friction
    # circle, mu N shared between the grip along the axis and the roller's resistance along its
    # rolling direction, whose bearing carries the whole contact force |(N, mu N)|
    assert min(abs(s) for s in rig.plant.slip) > 0.1
    plant = scenario.plant
    # (the forces as the step applied them: its secant, the slip 2 % slower at its end)
    for c, (f_a, f_b) in zip(contacts(scenario), rig.plant.contact_force, strict=True):
        assert 0.97 * c.grip <= math.hypot(f_a, f_b) <= c.grip
        assert abs(f_b) >= 0.97 * c.bearing * c.load * math.hypot(1.0, plant.friction_coefficient)
    # each pushes forward by 1 / sqrt(2): the resistance's share c between the bearing's
    # (c_0) and that plus the roller's rolling resistance
    mu = plant.friction_coefficient
    bearing = plant.roller_bearing_friction * plant.roller_pin_radius / plant.roller_radius
    c_0 = bearing * math.hypot(1.0, mu)
    bounds = [
        (math.sqrt(mu * mu - c * c) + c) * GRAVITY / math.sqrt(2)
        for c in (c_0, c_0 + plant.roller_rolling_resistance)
    ]
    acceleration = (rig.plant.twist[0] - u0) / 0.2
    assert min(bounds) * 0.999 <= acceleration <= max(bounds) * 1.001
    rig.run(1.0)
    angle = [
        rig.scaling.to_wheel(w, 1.0) * a for w, a in zip(WHEELS, rig.plant.motor_angle, strict=True)
    ]
    odometry, _, _ = forward(scenario.robot.geometry, *angle)
    assert odometry - (rig.plant.pose[0] - scenario.initial_state.x) > 0.1


def test_on_blocks_the_wheels_turn_and_the_robot_stays():
    rig = Rig(dynamic(plant={"on_blocks": True}))
    rig.command(1.0, 0.5, 0.2)
    rig.run(2.0)
    expected = inverse(rig.scenario.robot.geometry, 1.0, 0.5, 0.2)
    assert rig.wheel_speeds() == pytest.approx(expected, rel=1e-3)
    start = rig.scenario.initial_state
    assert rig.plant.pose == (start.x, start.y, start.theta)


def test_the_loops_integrator_holds_the_speed_against_friction():
    held, drooping = Rig(dynamic()), Rig(dynamic(drive={"vel_integrator_gain": 0.0}))
    for rig in (held, drooping):
        rig.command(0.5, 0.0, 0.0)
        rig.run(5.0)
    target = inverse(held.scenario.robot.geometry, 0.5, 0.0, 0.0)[0]
    assert held.wheel_speeds()[0] == pytest.approx(target, rel=1e-4)
    # without it the speed droops by the load torque over the gain: tau = vel_gain * error
    droop = target - drooping.wheel_speeds()[0]
    load = drooping.axes[0].torque  # [Nm] at the motor
    gear = drooping.scenario.robot.gear_ratio
    error_rev = drooping.axes[0].control.vel_setpoint - drooping.axes[0].velocity
    assert load == pytest.approx(drooping.scenario.drive.vel_gain * error_rev, rel=1e-3)
    assert droop == pytest.approx(abs(error_rev) * 2 * math.pi / gear, rel=1e-3) and droop > 0.01


def test_the_current_limit_bounds_the_torque():
    scenario = dynamic(drive={"current_limit": 2.0})
    rig = Rig(scenario, InputMode.PASSTHROUGH)
    rig.command(1.0, 0.0, 0.0)
    bound = 2.0 * scenario.drive.torque_constant
    seen = 0.0
    for _ in range(50):
        rig.run(0.01)
        seen = max(seen, max(abs(a.torque) for a in rig.axes))
    assert seen == pytest.approx(bound, rel=1e-9)
    assert rig.plant.twist[0] < 0.5  # 0.11 Nm at the motor moves 25 kg slowly


def lockstep(data):
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    run = InProcessRun(config.validate(data), None, noise=False, operator=False)
    summary = run.run()
    return summary, np.array(run.rows)


def circle(model, **sections):
    """Simulation 1 (config/circle.yaml) on ``model``, with the lag identify finds on it."""
    data = config.load(CONFIG / "circle.yaml").model_dump(mode="json")
    data["plant"]["model"] = model
    if model == "kinematic":
        data["controller"]["drive_lag"] = BASE_LAG
    for key, value in sections.items():
        data[key] = value
    return data


def test_under_gentle_motion_the_dynamic_plant_goes_where_the_kinematic_plant_goes():
    # Simulation 1's circle in energy-saving mode (no obstacle): nothing near the floor's or
    # the loops' limits once the start is behind
    schedule = {"initial": 0, "switches": []}
    data = {model: circle(model, sigma=schedule, duration=40.0) for model in MODELS}
    runs = {model: lockstep(d) for model, d in data.items()}
    columns = [HIL_COLUMNS.index(c) for c in ("x_true", "y_true")]
    (dyn_summary, dyn), (_, kin) = runs["dynamic"], runs["kinematic"]
    n = min(len(dyn), len(kin))
    t = dyn[:n, HIL_COLUMNS.index("t")]
    apart = np.hypot(*(dyn[:n, columns] - kin[:n, columns]).T)[t >= data["dynamic"]["settle_time"]]
    assert apart.size > 1000 and np.max(apart) < 0.001
    assert dyn_summary["odometry_drift"]["max"] < 0.0005 and dyn_summary["peak_slip"] < 1e-4


def test_the_energy_the_drives_report_is_what_the_plant_accounts_for():
    schedule = {"initial": 0, "switches": [[10.0, 1], [16.0, 0]]}
    data = circle("dynamic", duration=20.0, settle_time=10.0, sigma=schedule)
    summary, _ = lockstep(data)
    account = summary["energy_account"]
    assert abs(account["residual"]) < 0.001 * account["electrical"]
    sinks = sum(account[k] for k in ("copper", "motor_friction", "rolling", "roller", "slip"))
    assert sinks + account["kinetic"] == pytest.approx(account["electrical"], rel=0.005)
    # what the controller integrated from Get_Powers at 20 Hz, over the wire
    assert summary["energy_measured"] == pytest.approx(account["electrical"], rel=0.005)
    assert account["roller"] > 0 and account["rolling"] > 0 and account["copper"] > 0


def _slippery(ramp_rate: float | None) -> dict:
    data = config.load(CONFIG / "slippery.yaml").model_dump(mode="json")
    data.update(duration=20.0, settle_time=10.0)
    data["sigma"]["switches"] = [s for s in data["sigma"]["switches"] if s[0] < 20.0]
    data["controller"]["ramp_rate"] = ramp_rate
    # Not told the ramp, the law as the paper has it: no limits, no join
    data["limits"] = {"enabled": ramp_rate is not None}
    return data


def test_a_floor_that_gives_less_than_the_law_asks_slips_drifts_and_ends_at_rest(tmp_path):
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.deploy.runs.lockstep import InProcessRun
    from tests.wire import assert_stopped_on_the_wire

    # A controller not told the drives' ramp steps its yaw rate at the switches.
    out = RunDirectory(tmp_path)
    out.begin()
    run = InProcessRun(config.validate(_slippery(None)), out, noise=False, operator=False)
    summary = run.run()
    assert summary["stop_reason"] is None and summary["all_idle"] is True
    assert summary["shaped_commands"] == 0
    assert summary["peak_slip"] > 0.01 and summary["odometry_drift"]["max"] > 0.05
    # the odometry tracks its own pose; the true one is off by what slip cost the encoders
    columns, rows = HIL_COLUMNS, np.array(run.rows)
    odometry_error = np.hypot(
        rows[:, columns.index("x_d")] - rows[:, columns.index("x")],
        rows[:, columns.index("y_d")] - rows[:, columns.index("y")],
    )[rows[:, columns.index("t")] >= 10.0]
    assert np.sqrt(np.mean(odometry_error**2)) < 0.5 * summary["rms_position_error"]
    assert run.firmware.plant.kinetic_energy() < 1e-3  # the stop braked the robot, no slide
    assert summary["energy_account"]["slip"] > 0.1
    assert_stopped_on_the_wire(tmp_path / "can.log")


def test_a_yaw_rate_kept_within_the_drives_ramp_keeps_the_floors_grip():
    from mecanum_hil.deploy.runs.lockstep import InProcessRun

    figures = {}
    for ramp_rate in (None, 30.1):  # as slippery.yaml: what identify measures of its drives
        data = _slippery(ramp_rate)
        data["settle_time"] = 14.0  # after the join onto the circle (12.7 s on this floor)
        run = InProcessRun(config.validate(data), None, noise=False, operator=False)
        figures[ramp_rate] = run.run()
    stepped, shaped = figures[None], figures[30.1]
    assert shaped["stop_reason"] is None and shaped["shaped_commands"] > 0
    assert shaped["peak_slip"] < 0.25 * stepped["peak_slip"]
    assert shaped["odometry_drift"]["max"] < 0.2 * stepped["odometry_drift"]["max"]
    assert shaped["rms_position_error"] < 0.2 * stepped["rms_position_error"]
    assert shaped["max_v2_jump"] <= stepped["max_v2_jump"] + 1e-3  # v2 still without a jump
