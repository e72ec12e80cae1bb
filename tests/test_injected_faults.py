"""The faults the simulated drives and robot carry (firmware_sim/faults.py), each over ten
seeds of the scenario's noise, and the encoder check that names a frozen encoder
(controller/encoder_check.py), with no false alarm on the shipped scenarios."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.firmware_sim.faults import EncoderFreeze, FloorAndPush, ForeignHeartbeats
from mecanum_hil.firmware_sim.mechanics import TorqueLaw
from mecanum_hil.firmware_sim.mechanics.vehicle import Vehicle
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError
from tests.conftest import CONFIG, scenario_data

SEEDS = range(10)
FAULT_AT = 3.0
"""[s] on the run clock: the robot is on its way by then."""


def lockstep(
    name: str,
    seconds: float,
    faults: dict[str, Any] | None,
    seed: int | None,
    model: str,
    torque_check: str = "stop",
) -> InProcessRun:
    """A shipped scenario cut to ``seconds``, on ``model``, its noise seeded, run in lockstep."""
    data = config.shortened(config.load(CONFIG / f"{name}.yaml"), seconds).model_dump()
    data["controller"]["torque_check"] = torque_check
    data["plant"]["model"] = model
    data["operator"]["enabled"] = False
    if data["noise"] is not None and seed is not None:
        data["noise"]["seed"] = seed
    data["faults"] = faults
    run = InProcessRun(config.validate(data), None, operator=False)
    run.run()
    return run


def column(run: InProcessRun, name: str) -> np.ndarray:
    return run.recorded()[:, HIL_COLUMNS.index(name)]


def odometry_off(run: InProcessRun) -> float:
    """The most the odometry's position was from the true one [m]."""
    return float(
        np.max(
            np.hypot(
                column(run, "x") - column(run, "x_true"), column(run, "y") - column(run, "y_true")
            )
        )
    )


# -- the keys ------------------------------------------------------------------------------
def test_the_keys_are_checked_against_the_robot_and_the_plant() -> None:
    data = scenario_data(faults={"foreign": {"node": 2}})
    with pytest.raises(ConfigError, match=r"faults.foreign.node 2 is a drive of the robot's"):
        config.validate(data)
    data = scenario_data(faults={"push": {"at": 1.0, "force": [1.0, 0.0], "duration": 0.1}})
    data["plant"] = {"model": "kinematic"}
    with pytest.raises(ConfigError, match=r"faults.push acts on forces: it needs plant.model"):
        config.validate(data)
    data = scenario_data(faults={"encoder_freeze": {"wheel": "fx", "at": 1.0}})
    with pytest.raises(ConfigError, match=r"faults.encoder_freeze.wheel"):
        config.validate(data)
    data = scenario_data(faults={"plant": {"wheel_radius": -0.05}})
    with pytest.raises(ConfigError, match=r"faults.plant.wheel_radius"):
        config.validate(data)


def test_a_frozen_encoder_holds_the_values_of_its_first_frame_at_its_time() -> None:
    for what, velocity in (("position", 2.5), ("frame", 1.0)):
        freeze = EncoderFreeze(config.EncoderFreeze(wheel="fr", at=1.0, what=what), node=1)
        live = {"Pos_Estimate": 3.0, "Vel_Estimate": 1.0}
        assert freeze.signals(1, live, 0.99) == live  # before its time
        assert freeze.signals(0, live, 1.5) == live  # another drive
        assert freeze.signals(1, live, 1.0) == live  # the last live frame
        later = freeze.signals(1, {"Pos_Estimate": 3.1, "Vel_Estimate": 2.5}, 1.01)
        assert later == {"Pos_Estimate": 3.0, "Vel_Estimate": velocity}


def test_the_foreign_device_sends_at_its_rate_from_its_time() -> None:
    device = ForeignHeartbeats(config.ForeignDevice(node=10, rate=200.0, at=0.5))
    sent = sum(device.due(k * 0.002) for k in range(1, 1001))  # 2 ms steps to 2 s
    assert sent == 301  # 0.5 s to 2 s at 200 Hz, both ends included


# -- each fault as injected, over ten seeds ----------------------------------------------
@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("seed", SEEDS)
def test_a_frozen_position_stops_the_run_naming_the_drive_and_the_cause(
    seed: int, model: str
) -> None:
    faults = {"encoder_freeze": {"wheel": "fr", "at": FAULT_AT, "what": "position"}}
    run = lockstep("circle", 5.0, faults, seed, model)
    controller = run.controller
    assert controller.stop_reason is not None
    assert controller.stop_reason.startswith(
        "drive node 1 (fr): encoder position frozen while its velocity is live"
    )
    assert controller.stop_time is not None and FAULT_AT < controller.stop_time <= FAULT_AT + 0.5
    assert controller.shutdown.figures()["all_idle"]


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("seed", SEEDS)
def test_a_frozen_frame_is_named_as_such(seed: int, model: str) -> None:
    faults = {"encoder_freeze": {"wheel": "rl", "at": FAULT_AT, "what": "frame"}}
    run = lockstep("line", 5.0, faults, seed, model)
    controller = run.controller
    assert controller.stop_reason is not None
    assert controller.stop_reason.startswith(
        "drive node 3 (rl): its Get_Encoder_Estimates frame frozen"
    )
    assert controller.stop_time is not None and FAULT_AT < controller.stop_time <= FAULT_AT + 0.5


@pytest.mark.parametrize("seed", SEEDS)
def test_a_reversed_motor_turns_the_wheel_the_other_way(seed: int) -> None:
    """Without the torque check (tests/test_torque_check.py stops it) the dynamic plant's run
    completes with the robot metres off while its odometry follows the circle."""
    faults = {"plant": {"reversed_wheel": "fr"}}
    run = lockstep("circle", 5.0, faults, seed, "dynamic", torque_check="off")
    assert run.controller.stop_reason is None
    assert odometry_off(run) > 1.0
    # The plant's wheel turns against its motor: the true wheel speed is minus what the drive's
    # encoder, read through robot.directions, says.
    fr = 1
    truth = run.firmware.wheel_speeds()[fr]
    read = run.controller.bank.wheel_speeds()[fr]
    assert truth == pytest.approx(-read, abs=0.05)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_larger_wheel_radius_moves_the_robot_farther_by_its_ratio(seed: int) -> None:
    """Detection is the IMU's and the drive model's (issue 27): today the run completes."""
    run = lockstep("circle", 5.0, {"plant": {"wheel_radius": 0.055}}, seed, "kinematic")
    assert run.controller.stop_reason is None

    def length(x: str, y: str) -> float:
        return float(np.sum(np.hypot(np.diff(column(run, x)), np.diff(column(run, y)))))

    # The kinematic plant's wheels do not slip: the true path is 0.055 / 0.05 the odometry's.
    assert length("x_true", "y_true") / length("x", "y") == pytest.approx(1.1, rel=2e-3)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_foreign_device_on_the_bus_changes_nothing_the_controller_does(seed: int) -> None:
    faults = {"foreign": {"node": 10, "rate": 200.0}}
    run = lockstep("line", 4.0, faults, seed, "dynamic")
    alone = lockstep("line", 4.0, None, seed, "dynamic")
    assert run.firmware.foreign is not None
    assert run.firmware.foreign.sent == pytest.approx(200.0 * run.clock, abs=2)
    assert run.controller.stop_reason is None
    assert np.array_equal(run.recorded(), alone.recorded())


@pytest.mark.parametrize("seed", SEEDS)
def test_a_low_friction_patch_makes_the_wheels_slip_where_it_is(seed: int) -> None:
    """A shared slip: the encoders do not see it (today the run completes), the odometry
    drifts from the true pose; detection is the IMU's (issue 27)."""
    patch = {"center": [1.0, -6.5], "radius": 3.0, "friction_coefficient": 0.05}
    run = lockstep("circle", 4.0, {"patch": patch}, seed, "dynamic")
    plain = lockstep("circle", 4.0, None, seed, "dynamic")
    assert run.controller.stop_reason is None
    assert odometry_off(plain) < 0.01
    assert odometry_off(run) > 0.2
    slips = [np.max(np.abs(column(r, "slip_fr"))) for r in (run, plain)]
    assert slips[0] > 100 * slips[1]


@pytest.mark.parametrize("seed", SEEDS)
def test_a_push_moves_the_robot_off_the_run_without_it(seed: int) -> None:
    push = {"at": FAULT_AT, "force": [100.0, 0.0], "duration": 0.3}
    run = lockstep("circle", 5.0, {"push": push}, seed, "dynamic")
    plain = lockstep("circle", 5.0, None, seed, "dynamic")
    t = column(run, "t_node")
    before = t < FAULT_AT
    apart = np.hypot(
        column(run, "x_true") - column(plain, "x_true"),
        column(run, "y_true") - column(plain, "y_true"),
    )
    assert np.max(apart[before]) == 0.0
    assert np.max(apart) > 1e-3
    assert run.controller.stop_reason is None


def test_a_push_does_its_work_on_the_body_and_the_account_balances() -> None:
    """On unpowered wheels: the body gains momentum along the push, no more than its
    impulse, and the push's work is the disturbance's in the energy account."""
    data = scenario_data(plant={"model": "dynamic"}, initial_state={"theta": 0.5})
    data["faults"] = {"push": {"at": 0.1, "force": [0.0, 60.0], "duration": 0.2}}
    scenario = config.validate(data)
    vehicle = Vehicle(scenario)
    forces = FloorAndPush(scenario, vehicle)
    laws = [TorqueLaw() for _ in range(4)]
    for k in range(1, 251):  # 0.5 s in 2 ms steps
        forces.apply(k * 0.002)
        vehicle.step(laws, 0.002)
    c, s = math.cos(vehicle.theta), math.sin(vehicle.theta)
    vx, vy = c * vehicle.u - s * vehicle.v, s * vehicle.u + c * vehicle.v
    assert vy > 0.0 and scenario.plant.mass * math.hypot(vx, vy) < 60.0 * 0.2
    account = vehicle.account()
    assert account["disturbance"] > 0.1 and abs(account["residual"]) < 1e-9


def test_the_patch_sets_the_grip_of_the_wheels_on_it() -> None:
    data = scenario_data(plant={"model": "dynamic", "friction_coefficient": 0.8})
    data["initial_state"] = {"x": 0.0, "y": 0.0, "theta": 0.0}
    robot = config.validate(data).robot
    under_fr = [robot.half_length, -robot.half_width]
    data["faults"] = {"patch": {"center": under_fr, "radius": 0.05, "friction_coefficient": 0.2}}
    scenario = config.validate(data)
    vehicle = Vehicle(scenario)
    forces = FloorAndPush(scenario, vehicle)
    plain = vehicle.grips()
    forces.apply(0.0)
    assert vehicle.grips() == pytest.approx([plain[0], 0.25 * plain[1], plain[2], plain[3]])
    vehicle.x = 1.0  # the robot moved off the patch
    forces.apply(0.002)
    assert vehicle.grips() == plain


# -- no false alarm --------------------------------------------------------------------------
FALSE_ALARM_CASES = [
    (name, model, seed)
    for name in ("circle", "line")
    for model in ("dynamic", "kinematic")
    for seed in range(20)
] + [("slippery", model, None) for model in ("dynamic", "kinematic")]
"""circle and line with their noise over 20 seeds; slippery has none: one run a plant."""


@pytest.mark.parametrize(("name", "model", "seed"), FALSE_ALARM_CASES)
def test_the_encoder_check_stays_quiet_on_the_shipped_scenarios(
    name: str, model: str, seed: int | None
) -> None:
    run = lockstep(name, 4.0, None, seed, model)
    check = run.controller.bank.encoder_check
    assert check.verdict is None and run.controller.stop_reason is None
    assert 0.0 < check.worst < 0.5  # of the lag allowed, at most


def test_a_frame_repeated_at_rest_is_frozen_only_once_the_command_had_time_to_act() -> None:
    """At rest, the frames repeat until the wheel answers its command. A command that crossed
    COMMAND_SPAN at the last frame (on a loaded host, 0 to 0.513 rev/s over 25 frames, the round
    trip 73 ms) had named the frame frozen at once; it is named REPEATS frames and the round trip
    later, where the frames still repeat."""
    from mecanum_hil.controller.encoder_check import REPEATS, EncoderCheck

    scenario = config.validate(scenario_data())
    check = EncoderCheck(scenario)
    trip = 0.073
    commands = [0.02 * n for n in range(26)] + [0.6] * 20  # the span passes 0.5 rev/s at 26
    named_at = None
    for n, command in enumerate(commands):
        check.sample(0, n * 0.023, 0.0825, 0.0, command, trip)  # frames 23 ms apart
        if check.verdict is not None and named_at is None:
            named_at = n
    crossed = 26
    assert named_at is not None and named_at >= crossed + REPEATS
    assert (named_at - crossed) * 0.023 >= trip
    assert "frame frozen" in check.verdict[1]
    # the wheel answers in time: no verdict
    quiet = EncoderCheck(scenario)
    for n, command in enumerate(commands[: crossed + 3]):
        quiet.sample(0, n * 0.023, 0.0825 + (0.001 * n if n > crossed else 0.0), 0.0, command, trip)
    assert quiet.verdict is None
