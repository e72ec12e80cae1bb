"""No false alarm of the torque check (controller/torque_check.py) and of the IMU's slow heading
check (controller/witness.py) on the shipped circle (its dexterous turn moved into the run) and
line, with their noise and an IMU, on both plants, two seeds each (the IMU's other checks have
tests/test_imu.py's runs):
the wheels' kernel torque stays within 0.4 of its limit at rest (0.20 N m of 0.72 at most, the
line's turn on the dynamic plant)."""

from __future__ import annotations

import pytest

from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import CONFIG


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("name", ["circle", "line"])
def test_the_shipped_scenarios_push_nothing_into_the_kernel(name: str, model: str) -> None:
    for seed in (3, 4):
        data = config.load(CONFIG / f"{name}.yaml").model_dump(mode="json")
        data["plant"]["model"] = model
        data["noise"]["seed"] = seed
        data["robot"]["imu"] = {"seed": seed}
        data["operator"]["enabled"] = False
        data["controller"]["torque_check"] = "warn"
        # the wheel watch fires on some seeds of the kinematic plant's noise (tuned elsewhere):
        # these checks are judged over the whole run
        data["controller"]["watch_speed_error"] = None
        data["sigma"]["switches"] = [[2.5, 1], [4.0, 0]]  # a quarter turn and back, early
        run = InProcessRun(config.shortened(config.validate(data), 6.0), None, operator=False)
        summary = run.run()
        assert summary["stop_reason"] is None, (seed, summary["stop_reason"])
        assert summary["imu"]["slow_heading_disagreement"] < 0.005  # half its limit
        check = run.controller.torque_check
        assert check is not None and not check.warned, summary["warnings"]
        assert check.checked > 500
        assert check.worst < 0.4 * 0.72, (seed, check.worst)  # of its limit at rest
