"""No check fires where nothing is wrong: the shipped scenarios with their noise, seeded, on
both plants, with and without ``robot.imu``, in lockstep (deploy/tools/false_alarms.py); the
wheel watch's allowance for the noise (controller/monitor.py, ``Disturbance``) follows a
common drift, not one wheel; and the detection table's judgement of issue 27's target 8
(deploy/tools/fault_table.py)."""

from __future__ import annotations

import pytest

from mecanum_hil.controller.monitor import NOISE_SIGMAS, Disturbance
from mecanum_hil.deploy.tools import fault_table
from mecanum_hil.deploy.tools.false_alarms import quiet_run, scenario_for
from mecanum_hil.deploy.tools.fault_table import (
    Detection,
    detection_cases,
    on_the_path,
    target_misses,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import inverse
from mecanum_hil.mecanum.noise import stationary_std
from tests.conftest import CONFIG

SECONDS = 12.0
"""[s]: past the 8.4 s at which the kinematic plant's noise (its integral a random walk of the
wheels' speeds) had the wheel watch stop the paper's circle."""
CASES = [
    (name, model, seed, seed % 2 == 1)
    for name in ("circle", "line")
    for model in ("kinematic", "dynamic")
    for seed in range(3)
]
"""Three seeds of each scenario and plant, the IMU on every other; the sweep over 20 seeds and
the whole duration is ``mecanum-hil false-alarms``'s."""


@pytest.mark.parametrize(("name", "model", "seed", "imu"), CASES)
def test_no_check_fires_on_a_shipped_scenario_with_its_noise(
    name: str, model: str, seed: int, imu: bool
) -> None:
    scenario = scenario_for(config.load(CONFIG / f"{name}.yaml"), model, seed, imu, SECONDS)
    run = quiet_run(scenario)
    assert run.stop_reason is None and not run.warnings, (run.stop_reason, run.warnings)
    # each check stays well inside its bound: a margin, not luck
    assert max(run.margins.values()) < 0.5, run.margins
    if imu:
        assert {"imu_heading", "imu_velocity"} <= set(run.margins)


def paper() -> config.Scenario:
    return config.load(CONFIG / "circle.yaml")


def test_the_allowance_follows_a_common_drift_at_the_noises_rate() -> None:
    scenario = paper()
    noise = scenario.noise
    assert noise is not None
    sigma = stationary_std(noise.q, noise.k, noise.model, noise.step)
    period = scenario.period
    allowance = Disturbance(scenario, period)
    assert allowance.step == pytest.approx(NOISE_SIGMAS * sigma * period)
    geometry = scenario.robot.geometry
    # a drift of the body's velocity at the noise's bound rate is followed to the period's step
    rate = NOISE_SIGMAS * sigma
    for k in range(1, 1001):
        drift = inverse(geometry, rate * k * period, -0.5 * rate * k * period, 0.0)
        left = allowance.left(drift)
    assert max(abs(x) for x in left) < 1e-9 + allowance.step / geometry.wheel_radius * 2


def test_one_wheel_leaving_its_model_is_followed_by_the_noises_rate_alone() -> None:
    scenario = paper()
    allowance = Disturbance(scenario, scenario.period)
    bound = scenario.controller.watch_speed_error
    periods = scenario.controller.watch_periods
    assert bound is not None
    held = [2.0 * bound, 0.0, 0.0, 0.0]  # one wheel twice the watch's bound off its model
    for _ in range(periods):
        left = allowance.left(held)
    assert abs(left[0]) > bound  # still beyond the bound when the watch has counted its periods


def test_without_noise_the_watch_counts_the_departures_as_they_are() -> None:
    data = paper().model_dump(mode="python")
    data["noise"] = None
    scenario = config.validate(data)
    allowance = Disturbance(scenario, scenario.period)
    offsets = [1.0, -2.0, 3.0, 0.5]
    assert allowance.step == 0.0 and list(allowance.left(offsets)) == offsets


# -- the detection table (deploy/tools/fault_table.py) --------------------------------------
def detection(**figures: object) -> Detection:
    values: dict[str, object] = {
        "seed": 0, "ended_by": "completed", "action": "-", "reason": None, "right": None,
        "delay": None, "off_path": 0.005, "off_path_free": 0.004, "after_stop": 0.0,
        "speed_at_end": 1.2,
    }  # fmt: skip
    values.update(figures)
    return Detection(**values)  # type: ignore[arg-type]


def test_target_8_is_missed_by_a_wrong_stop_a_late_one_off_bound_and_a_drift_unstopped() -> None:
    assert target_misses("f", [detection()]) == []
    assert target_misses("f", [detection(off_path=0.017)]) == []  # 2 x 4 mm + 1 cm = 18 mm
    assert len(target_misses("f", [detection(off_path=0.019)])) == 1
    assert len(target_misses("f", [detection(action="warn", off_path=0.05)])) == 1
    stopped = {"ended_by": "stopped", "action": "stop", "reason": "x", "off_path": 0.3}
    assert target_misses("f", [detection(**stopped, right=True, delay=0.4)]) == []
    assert len(target_misses("f", [detection(**stopped, right=True, delay=0.6)])) == 1
    # late, but the run had tracked within its bound until the stop
    tracked = {**stopped, "off_path": 0.017}
    assert target_misses("f", [detection(**tracked, right=True, delay=0.9)]) == []
    assert len(target_misses("f", [detection(**tracked, right=False, delay=0.9)])) == 1
    assert len(target_misses("f", [detection(**stopped, right=False, delay=0.1)])) == 1


def test_a_frozen_encoder_on_the_path_is_detected_at_once_and_named() -> None:
    scenario = on_the_path(config.shortened(paper(), 4.0))
    case = detection_cases(scenario)["fr encoder position frozen at 2 s"]
    _, free, _ = fault_table._trace(fault_table._with_faults(scenario, None, 1, False))
    run = fault_table.detect(scenario, case, 1, False, free)
    assert run.action == "stop" and run.right, run.reason
    assert run.delay is not None and run.delay < 0.5
    assert run.off_path < 2 * run.off_path_free + 0.01
