"""Commissioning without an IMU (controller/commissioning.py): the forward segment judged by the
drives' torques names a halved wheel radius before the run, the torque check names a reversed
motor there; a robot as configured passes. Ten seeds, both plants."""

from __future__ import annotations

from typing import Any

import pytest

from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import CONFIG


def commissioned(seed: int, model: str, faults: dict[str, Any] | None) -> dict[str, Any]:
    data = config.shortened(config.load(CONFIG / "circle.yaml"), 0.5).model_dump(mode="json")
    data["faults"] = faults
    data["plant"]["model"] = model
    data["noise"]["seed"] = seed
    data["operator"]["enabled"] = False
    data["controller"]["commissioning"] = True
    return InProcessRun(config.validate(data), None, operator=False).run()


@pytest.mark.parametrize("seed", range(10))
def test_a_halved_radius_and_a_reversed_motor_are_named_before_the_run(seed: int) -> None:
    model = ("dynamic", "kinematic")[seed % 2]
    summary = commissioned(seed, model, {"plant": {"wheel_radius": 0.025}})
    reason = summary["stop_reason"]
    assert reason.startswith("commissioning: accelerating forward the wheels' torques"), reason
    assert "robot.wheel_radius" in reason and summary["duration"] == 0.0
    assert summary["all_idle"] is True
    wheel, node = (("fr", 1), ("rl", 3))[seed % 2]
    summary = commissioned(seed, model, {"plant": {"reversed_wheel": wheel}})
    reason = summary["stop_reason"]
    assert reason.startswith(f"commissioning: drive node {node} ({wheel}): the wheels' torques")
    assert "reversed motor" in reason and summary["duration"] == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_commissioning_passes_a_robot_as_configured(seed: int) -> None:
    summary = commissioned(seed, ("dynamic", "kinematic")[seed % 2], None)
    assert summary["ended_by"] == "completed", summary["stop_reason"]


def test_commissioning_needs_a_witness() -> None:
    data = config.load(CONFIG / "circle.yaml").model_dump(mode="json")
    data["controller"]["commissioning"] = True
    data["controller"]["torque_check"] = "off"
    with pytest.raises(config.ConfigError, match="checks the wheels against the robot's IMU or"):
        config.validate(data)
