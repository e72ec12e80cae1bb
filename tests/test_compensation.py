"""The drive model, the compensation built on it, and its effect over the bus (lockstep)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecanum_hil.controller.compensation import Compensation, predicted_pose
from mecanum_hil.controller.drive_model import DriveModel, DriveParams, ramp_follower, respond
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import Geometry
from mecanum_hil.mecanum.noise import noise_process
from tests.conftest import scenario_data


def euler(w, setpoint, target, params, s, steps=200_000):
    dt, area = s / steps, 0.0
    for _ in range(steps):
        change = target - setpoint
        setpoint += math.copysign(min(abs(change), params.ramp * dt), change)
        w_next = w + (setpoint - w) * dt / params.lag
        area += 0.5 * (w + w_next) * dt
        w = w_next
    return w, setpoint, area


@pytest.mark.parametrize(
    ("w", "setpoint", "target", "s"),
    [(0.0, 0.0, 10.0, 0.01), (3.0, 2.0, -5.0, 0.05), (1.0, 1.0, 1.2, 0.02)],
)
def test_closed_form_response_matches_a_fine_integration(w, setpoint, target, s):
    params = DriveParams(lag=0.02, dead_time=0.0, ramp=300.0)
    exact = respond(w, setpoint, target, params, s)
    assert exact == pytest.approx(euler(w, setpoint, target, params, s), rel=1e-4, abs=1e-6)


def test_dead_time_delays_the_response_exactly():
    model = DriveModel(DriveParams(lag=0.01, dead_time=0.025))
    model.send(0.0, 1.0)
    model.advance_to(0.025)
    assert model.speed == 0.0
    model.advance_to(0.045)
    assert model.speed == pytest.approx(1.0 - math.exp(-2.0), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    lag=st.one_of(st.just(0.0), st.floats(0.0005, 0.2)),
    period=st.floats(0.001, 0.05),
    w0=st.floats(-50, 50),
    slope=st.floats(-500, 500),
    other=st.floats(-50, 50),
)
def test_a_lagging_wheel_covers_the_ramps_angle_a_constant_delay_behind_it(
    lag, period, w0, slope, other
):
    follower = ramp_follower(lag, period)
    delay = period - follower.lead
    assert -1e-12 <= delay <= 0.5 * period + 1e-12  # h / 2 without lag
    params = DriveParams(lag, 0.0)
    # a wheel `delay` behind the ramp w0 + slope s, held at the command for one period, covers
    # the ramp's angle and ends the period the same delay behind it
    speed = w0 - slope * delay
    end, _, angle = respond(speed, speed, follower.command(w0, slope, speed), params, period)
    assert angle == pytest.approx(w0 * period + 0.5 * slope * period**2, rel=1e-9, abs=1e-8)
    assert end == pytest.approx(w0 + slope * follower.lead, rel=1e-9, abs=1e-8)
    # from any speed, it ends the period there
    end, _, _ = respond(other, other, follower.command(w0, slope, other), params, period)
    assert end == pytest.approx(w0 + slope * follower.lead, rel=1e-9, abs=1e-7)


def test_prediction_carries_the_wheels_over_the_dead_time():
    params = [DriveParams(lag=0.02, dead_time=0.03)] * 4
    compensation = Compensation(params, 0.01)
    compensation.reset(0.0, [0.0] * 4)
    for k in range(10):  # 4 rad/s on every wheel from t = 0
        compensation.sent(0.01 * k, [4.0] * 4)
    compensation.advance_to(0.1)
    # the wheels measured at 0.1 s turn at the model's speed: no offset
    model_speed = compensation.models[0].speed
    shifts, offsets = compensation.predict(0.1, [model_speed] * 4, [0.1] * 4)
    twin = DriveModel(params[0])
    for k in range(10):
        twin.advance_to(0.01 * k)
        twin.send(0.01 * k, 4.0)
    twin.advance_to(0.1)
    start = twin.angle
    twin.advance_to(0.13)
    assert offsets == [0.0] * 4
    assert shifts == pytest.approx([twin.angle - start] * 4, rel=1e-12)
    # a wheel measured 0.5 rad/s faster than the model is predicted 0.5 rad/s faster
    shifts_fast, offsets_fast = compensation.predict(0.1, [model_speed + 0.5] * 4, [0.1] * 4)
    assert offsets_fast == pytest.approx([0.5] * 4)
    assert np.subtract(shifts_fast, shifts) == pytest.approx([0.5 * 0.03] * 4)


def test_predicted_pose_moves_straight_ahead_by_the_wheel_increments():
    geometry = Geometry(0.05, 0.35)
    pose = predicted_pose(geometry, (1.0, 2.0, math.pi / 2), [2.0] * 4)
    assert pose == pytest.approx((1.0, 2.1, math.pi / 2))


def lockstep_rms(data, noise=False):
    run = InProcessRun(config.validate(data), None, noise=noise, operator=False)
    summary = run.run()
    return summary, np.array(run.rows)


def short_data(**controller):
    data = scenario_data(
        duration=24.0, settle_time=14.0, sigma={"initial": 0, "switches": [[14.0, 1], [18.0, 0]]}
    )
    data["controller"].update(controller)
    return data


def test_compensation_cuts_the_error_over_the_bus():
    # the window after settle holds two switches: the hardest 10 s of the schedule
    with_it, rows = lockstep_rms(short_data())
    without, _ = lockstep_rms(short_data(compensation=False))
    assert with_it["stop_reason"] is None and without["stop_reason"] is None
    assert with_it["rms_position_error"] < 0.001
    assert without["rms_position_error"] > 8 * with_it["rms_position_error"]
    assert with_it["clipped_commands"] <= 0.01 * len(rows)


def test_the_dead_time_is_predicted_over():
    data = short_data(dead_time=0.02)
    data["faults"] = {"delay": 0.015, "direction": "to_drives"}  # 20 ms in 10 ms lockstep
    predicted, _ = lockstep_rms(data)
    data["controller"]["dead_time"] = 0.0
    ignored, _ = lockstep_rms(data)
    assert predicted["rms_position_error"] < 0.001
    assert ignored["rms_position_error"] > 8 * predicted["rms_position_error"]


def test_the_paper_noise_over_the_bus_is_corrected_from_the_encoders():
    # on the kinematic plant the noise turns the wheels themselves, away from what the drives
    # are told: the wheel watch would take that for a wheel that does not follow its commands
    data = short_data(watch_speed_error=None)
    data["noise"] = {"model": "sampled", "q": 0.4, "k": 0.1, "seed": 2}
    summary, rows = lockstep_rms(data, noise=True)
    noise = rows[:, [HIL_COLUMNS.index(n) for n in ("n1", "n2", "n3")]]
    assert np.all(np.std(noise, axis=0) > 0.005) and np.all(np.abs(noise) < 0.2)
    # the trace carries the realisation the drives added: the process drawn each 1 ms
    process = noise_process("sampled", 0.4, 0.1, 0.001, seed=2)
    t_node = rows[:, HIL_COLUMNS.index("t_node")]
    expected = np.array([process.advance_to(t).copy() for t in t_node])
    assert np.array_equal(noise, expected)
    assert summary["rms_position_error"] < 0.1
    assert summary["clipped_commands"] <= 0.01 * len(rows)
