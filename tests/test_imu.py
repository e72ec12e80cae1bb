"""The body IMU on the bus (config/imu.dbc, mecanum/imu.py, firmware_sim/imu.py) and the
wheels checked against it (controller/witness.py)."""

from __future__ import annotations

import math
import statistics

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.firmware_sim.imu import SimulatedImu
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ProtocolError
from mecanum_hil.mecanum.imu import ImuCodec, ImuSample
from mecanum_hil.mecanum.protocol import MAX_NODE, make_id
from tests.conftest import CONFIG
from tests.test_starts import CASES, merge

CODEC = ImuCodec()
COLUMN = {name: i for i, name in enumerate(HIL_COLUMNS)}


def test_the_imus_id_is_29_bit_and_no_drive_can_produce_it():
    assert CODEC.can_id == 0x18210001 and CODEC.message.is_extended_frame
    ids = {make_id(node, command) for node in range(MAX_NODE + 1) for command in range(32)}
    assert max(ids) < 0x800  # every CAN Simple ID is 11-bit: a standard frame
    assert CODEC.encode(ImuSample(0, 0, 0, 0, 0, 0.0)).is_extended_id


def test_a_golden_frame():
    frame = CODEC.encode(ImuSample(0.1, -1.0, 2.0, 3, 0, 0.0))
    assert bytes(frame.data) == bytes.fromhex("900118fcd0070300")


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-8.19, 8.19), st.floats(-32.7, 32.7), st.floats(-32.7, 32.7),
    st.integers(0, 255), st.integers(0, 255),
)  # fmt: skip
def test_encode_decode_round_trip_to_the_resolution(rate, ax, ay, counter, status):
    back = CODEC.decode(CODEC.encode(ImuSample(rate, ax, ay, counter, status, 1.0)))
    assert back.yaw_rate == pytest.approx(rate, abs=0.000125 + 1e-12)
    assert (back.accel_x, back.accel_y) == pytest.approx((ax, ay), abs=0.0005 + 1e-12)
    assert (back.counter, back.status) == (counter, status)


def test_a_malformed_imu_frame_is_refused():
    good = CODEC.encode(ImuSample(0.0, 0.0, 0.0, 0, 0, 0.0))
    short = can.Message(arbitration_id=CODEC.can_id, is_extended_id=True, data=good.data[:6])
    with pytest.raises(ProtocolError) as raised:
        CODEC.decode(short)
    assert raised.value.kind == "wrong_length"
    with pytest.raises(ProtocolError):
        CODEC.decode(can.Message(arbitration_id=0x10, is_extended_id=False, data=good.data))


def sensor(**settings_):
    sent: list[can.Message] = []
    return SimulatedImu(config.Imu(**settings_), (0.0, 0.0, 0.0), sent.append), sent


def test_the_simulated_sensors_noise_is_its_datasheets_density_over_its_band():
    imu, sent = sensor(seed=4)
    for k in range(1, 40_001):  # 80 s at rest, 2 ms steps
        imu.step(k * 0.002, (0.0, 0.0, 0.0))
    samples = [CODEC.decode(m) for m in sent]
    rates = [s.yaw_rate for s in samples]
    band = math.sqrt(imu.settings.rate_hz / 2.0)
    assert statistics.stdev(rates) == pytest.approx(2.44e-4 * band, rel=0.1)
    assert statistics.mean(rates) == pytest.approx(imu.gyro_bias, abs=5e-4)
    assert abs(imu.gyro_bias) <= imu.settings.gyro_offset + 0.01
    forces = [s.accel_x for s in samples]
    assert statistics.stdev(forces) == pytest.approx(1.72e-3 * band, rel=0.15)


def test_on_a_circle_the_specific_force_is_the_centripetal_acceleration():
    """At speed v on radius R, heading along the path: v^2 / R toward the centre, the body's
    left (+y); a sensor turned by 90 degrees reads it on its -x axis."""
    quiet = {"gyro_noise_density": 0.0, "accel_noise_density": 0.0, "gyro_offset": 0.0,
             "accel_offset": 0.0, "gyro_instability": 0.0}  # fmt: skip
    radius, speed = 4.0, 1.2
    for yaw, want in ((0.0, (0.0, speed**2 / radius)), (math.pi / 2, (speed**2 / radius, 0.0))):
        imu, sent = sensor(yaw=yaw, **quiet)
        for k in range(1, 2001):
            t = k * 0.002
            phi = speed / radius * t
            imu.step(t, (radius * math.sin(phi), radius - radius * math.cos(phi), phi))
        last = CODEC.decode(sent[-1])
        assert last.yaw_rate == pytest.approx(speed / radius, rel=1e-6)
        assert (last.accel_x, last.accel_y) == pytest.approx(want, abs=2e-3)


def shipped(name, model, seed, noise):
    data = config.load(CONFIG / f"{name}.yaml").model_dump(mode="json")
    data["robot"]["imu"] = {"seed": seed}
    data["plant"]["model"] = model
    if data.get("noise"):
        data["noise"]["seed"] = seed
    scenario = config.shortened(config.validate(data), 10.0)
    return InProcessRun(scenario, None, noise=noise, operator=False).run()


@pytest.mark.parametrize("name", ["circle", "line"])
def test_no_false_alarm_on_the_shipped_scenarios_with_their_noise(name):
    for seed in range(6):
        summary = shipped(name, "dynamic", seed, noise=True)
        assert summary["ended_by"] == "completed", (seed, summary["stop_reason"])
        imu = summary["imu"]
        assert imu["calibrated"] and imu["received"] > 1000 and imu["lost"] == 0
        assert imu["heading_disagreement"] < 0.5 * 0.01


def test_no_false_alarm_on_the_kinematic_plant():
    for seed in range(3):
        summary = shipped("circle", "kinematic", seed, noise=False)
        assert summary["ended_by"] == "completed", (seed, summary["stop_reason"])


def test_a_slip_the_wheels_share_is_named_within_half_a_second():
    """The paper's law without its limits, from a start off the path: the rollers slip."""
    for seed in range(10):
        data = merge(
            CASES["at rest"], limits={"enabled": False}, duration=6.0, settle_time=2.0,
            sigma={"initial": 0, "switches": []},
        )  # fmt: skip
        data["robot"] = {**data["robot"], "imu": {"seed": seed}}
        data["controller"] = {"slip_limit": None}  # the encoders' own guard off
        run = InProcessRun(config.validate(data), None, noise=False, operator=False)
        summary = run.run()
        rows = np.array(run.rows)
        slip = np.max(np.abs(rows[:, COLUMN["slip_fl"] : COLUMN["slip_rl"] + 1]), axis=1)
        first = rows[np.argmax(slip > 0.01), COLUMN["t"]]
        assert "the IMU and the wheels disagree" in summary["stop_reason"]
        assert rows[-1, COLUMN["t"]] - first <= 0.5
        assert summary["all_idle"] is True


def test_a_low_friction_patch_mid_run_is_named_slip_not_a_wrong_radius():
    """On the circle started on its path, a patch (mu 0.05) at 4 s: the wheels' turn jumps from
    about the gyroscope's to 1.3 times it within the fast window, which was named 'a wrong
    robot.wheel_radius or robot.gear_ratio?' (4 of 5 seeds) until the seconds before were asked:
    a wrong radius turns the wheels alike from the first motion."""
    from mecanum_hil.deploy.tools.fault_table import on_the_path

    scenario = on_the_path(config.shortened(config.load(CONFIG / "circle.yaml"), 8.0))
    patch = {"center": [4.517, -6.603], "radius": 1.0, "friction_coefficient": 0.05}  # at 4 s
    for seed in range(5):
        changes = {"operator.enabled": False, "noise.seed": seed, "robot.imu": {"seed": seed}}
        changes["faults"] = {"seed": seed, "patch": patch}
        run = InProcessRun(config.override(scenario, changes, "test"), None, operator=False)
        summary = run.run()
        reason = summary["stop_reason"]
        assert reason is not None and "slip" in reason and "wheel_radius" not in reason, reason
        assert summary["all_idle"] is True


def lying(faults, seed, commissioning):
    """config/circle.yaml on a robot its configuration lies about, with an IMU."""
    data = config.shortened(config.load(CONFIG / "circle.yaml"), 12.0).model_dump(mode="json")
    data["faults"] = faults
    data["robot"]["imu"] = {"seed": seed}
    data["controller"]["commissioning"] = commissioning
    data["controller"]["torque_check"] = "off"  # the IMU's checks alone (the torques stop first)
    run = InProcessRun(config.validate(data), None, noise=False, operator=False)
    summary = run.run()
    rows = np.array(run.rows)
    if not len(rows):
        return summary, 0.0
    off = np.hypot(
        rows[:, COLUMN["x_true"]] - rows[:, COLUMN["x"]],
        rows[:, COLUMN["y_true"]] - rows[:, COLUMN["y"]],
    )
    return summary, float(np.max(off))


LIES = {
    "reversed motor": ({"plant": {"reversed_wheel": "fr"}}, "wheel fr turns against"),
    "wheel radius 10 % larger": ({"plant": {"wheel_radius": 0.055}}, "robot.wheel_radius"),
    "wheel radius halved": ({"plant": {"wheel_radius": 0.025}}, "robot.wheel_radius"),
}


@pytest.mark.parametrize("lie", list(LIES))
def test_a_configuration_that_lies_about_the_robot_is_stopped_near_the_start(lie):
    """Without the IMU these completed metres off (the reversed motor stopped late as a slip);
    with it the run stops within its first seconds, the odometry a few centimetres off."""
    faults, named = LIES[lie]
    for seed in range(5):
        summary, off = lying(faults, seed, commissioning=False)
        assert summary["stop_reason"] is not None and "IMU" in summary["stop_reason"], seed
        assert named in summary["stop_reason"], summary["stop_reason"]
        assert summary["stop_time"] < 3.0 and off < 0.1 and summary["all_idle"] is True


@pytest.mark.parametrize("lie", ["wheel radius 10 % larger", "wheel radius halved"])
def test_commissioning_finds_a_wrong_radius_before_the_run(lie):
    faults, named = LIES[lie]
    for seed in range(5):
        summary, off = lying(faults, seed, commissioning=True)
        reason = summary["stop_reason"]
        assert reason.startswith("commissioning: turning, the gyroscope measured"), reason
        assert named in reason and off < 0.01 and summary["duration"] == 0.0


def test_commissioning_passes_a_robot_as_configured():
    summary, _ = lying(None, 3, commissioning=True)
    assert summary["ended_by"] == "completed"


def test_an_imu_never_calibrated_at_rest_allows_for_its_largest_offsets_and_no_more():
    """Started rolling (never at rest), the offsets are learnt on the move: the velocity's
    difference and the tracked accelerometer offset answer an offset as a second-order loop,
    peaking near 0.83 s times it at 2.7 s, later than the first-order decay the slack had
    assumed (the circle started on its path stopped at 2.39 s on seed 2, fault-free), and the
    gyroscope's offset, tracked out with TRACK, turns the velocity by its share. Both at the
    datasheet's largest (the accelerometer's on both axes) raise no alarm in a minute, and the
    difference they make reaches the bound's 99 %: the bound is the loop's, not a margin."""
    from mecanum_hil.controller.witness import Witness
    from mecanum_hil.mecanum.kinematics import inverse

    scenario = config.shortened(config.load(CONFIG / "circle.yaml"), 8.0)
    scenario = config.override(scenario, {"robot.imu": {"seed": 0}}, "test")
    imu = scenario.robot.imu
    witness = Witness(scenario, scenario.robot.geometry)
    h, speed = scenario.period, 1.0
    speeds = inverse(scenario.robot.geometry, speed, 0.0, 0.0)  # straight on: no acceleration
    offset = imu.accel_offset
    widest = 0.0
    for n in range(round(60.0 / h)):
        t = n * h
        witness.view.receive(ImuSample(imu.gyro_offset, offset, offset, n % 256, 0, t), t)
        assert witness.check(t, speeds) is None, t
        e1, e2 = witness._velocity
        accel, turned = witness._offset_response(t)
        bound = math.sqrt(2.0) * offset * accel + imu.gyro_offset * speed * turned
        if t > 0.1:  # past the first periods' discretization (LAG's allowance)
            widest = max(widest, math.hypot(e1 - speed, e2) / bound)
    assert witness.worst_velocity == 0.0
    assert 0.99 < widest <= 1.0


def test_each_sample_is_integrated_once_however_its_frames_fall_in_the_periods():
    """A jolt (+1 then -1 m/s^2, one sample each) changes the body's velocity by nothing.
    Two samples in one period and none in the next, as a real bus brings them a quarter of the
    time: each is integrated over its own interval, the lost one's over two. Counting the last
    sample for a period had left -0.02 m/s here; in real time it made the velocity check stop
    config/circle.yaml at 50 mm/s apart, fault-free."""
    from mecanum_hil.controller.witness import Witness

    scenario = config.shortened(config.load(CONFIG / "circle.yaml"), 8.0)
    scenario = config.override(scenario, {"robot.imu": {"seed": 0}}, "test")
    witness = Witness(scenario, scenario.robot.geometry)
    view, h = witness.view, scenario.period
    rest = (0.0, 0.0, 0.0, 0.0)
    forces = {0: 0.0, 1: 1.0, 2: -1.0, 3: 0.0, 5: 0.0, 6: 0.0}  # sample 4 lost on the bus
    arrivals = {0: [0], 1: [1, 2], 2: [], 3: [3], 4: [5], 5: [6]}  # period -> samples
    for period, counters in arrivals.items():
        t = period * h
        for counter in counters:
            view.receive(ImuSample(0.0, forces[counter], 0.0, counter, 0, t), t)
        assert witness.check(t, rest) is None
        assert witness._velocity == pytest.approx((0.0, 0.0), abs=1e-12), period
    assert view.lost == 1 and view.received == 6
