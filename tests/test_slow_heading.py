"""The slow heading check (controller/witness.py, LONG_WINDOW): a wheel radius 5 % off, on a
slow turn, drifts the wheels' heading from the gyroscope's by under 4 mrad per half second,
which the half second's limit (10 mrad) never sees; over 5 s it is stopped and named by its
ratio. Ten seeds, both plants."""

from __future__ import annotations

import re

import pytest

from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import CONFIG


@pytest.mark.parametrize("seed", range(10))
def test_a_radius_a_little_off_drifts_the_heading_and_is_named(seed: int) -> None:
    radius = (0.0525, 0.0475)[seed % 2]
    data = config.load(CONFIG / "circle.yaml").model_dump(mode="json")
    data["robot"]["imu"] = {"seed": seed}
    data["plant"]["model"] = ("dynamic", "kinematic")[(seed // 2) % 2]
    # on the circle at rest, heading along it: no join's turn, the circle's 0.15 rad/s alone
    data["initial_state"] = {"x": 0.0, "y": -8.0, "theta": 0.0, "v1": 0.0, "v2": 0.0}
    data["faults"] = {"plant": {"wheel_radius": radius}}
    data["noise"]["seed"] = seed
    data["controller"]["torque_check"] = "off"
    # the wheel watch's limits on the kinematic plant's noise are tuned elsewhere (it fires on
    # some seeds of the shipped circle without a fault): this check alone is judged here
    data["controller"]["watch_speed_error"] = None
    scenario = config.shortened(config.validate(data), 6.0)
    summary = InProcessRun(scenario, None, operator=False).run()
    reason = summary["stop_reason"]
    assert reason is not None
    assert reason.startswith("the IMU and the wheels disagree slowly"), reason
    assert "robot.wheel_radius" in reason
    # the wheels' turn over the body's: 0.05 / radius, less what the offset's tracking took
    found = re.search(r"the wheels' turn is ([0-9.]+) times the body's", reason)
    assert found is not None
    assert abs(float(found.group(1)) - 0.05 / radius) < 0.02
    assert summary["imu"]["heading_disagreement"] < 0.01  # the half second saw nothing
    assert summary["all_idle"] is True
