"""No false alarm of the torque check (controller/torque_check.py) on the shipped circle (its
dexterous turn moved into the run) and line, with their noise, on both plants, several seeds:
the wheels' kernel torque stays within 0.7 of its limit (0.20 N m of 0.36 at most, the line's
turn on the dynamic plant)."""

from __future__ import annotations

import pytest

from deploy.runs.lockstep import InProcessRun
from mecanum import config
from tests.conftest import CONFIG


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("name", ["circle", "line"])
def test_the_shipped_scenarios_push_nothing_into_the_kernel(name: str, model: str) -> None:
    for seed in (3, 4):
        data = config.load(CONFIG / f"{name}.yaml").model_dump(mode="json")
        data["plant"]["model"] = model
        data["noise"]["seed"] = seed
        data["operator"]["enabled"] = False
        data["controller"]["torque_check"] = "warn"
        data["controller"]["watch_speed_error"] = None  # this check alone judged over the run
        data["sigma"]["switches"] = [[2.5, 1], [4.0, 0]]  # a quarter turn and back, early
        run = InProcessRun(config.shortened(config.validate(data), 5.0), None, operator=False)
        summary = run.run()
        check = run.controller.torque_check
        assert check is not None and not check.warned, summary["warnings"]
        assert check.checked > 400
        assert check.worst < 0.7 * check.limit, (seed, check.worst)
