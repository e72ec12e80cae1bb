"""A drive that restarts on its own (a brown-out) is named as a reboot (lockstep)."""

import pydantic
import pytest

from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import CONFIG
from tests.wire import assert_stopped_on_the_wire

SEEDS = range(10)


def rebooting(seed):
    """config/circle.yaml cut to 6 s, its noise seeded, node seed % 4 restarting at 4-5.2 s."""
    scenario = config.shortened(config.load(CONFIG / "circle.yaml"), 6.0)
    data = scenario.model_dump(mode="python")
    data["faults"] = {"seed": seed, "reboot": {"node": seed % 4, "at": 4.0 + 0.13 * seed}}
    data["noise"]["seed"] = seed
    data["operator"]["enabled"] = False
    return config.Scenario.model_validate(data)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_drive_that_restarts_is_named_as_a_reboot(tmp_path, seed):
    out = RunDirectory(tmp_path / "run")
    out.begin()
    summary = InProcessRun(rebooting(seed), out, noise=True, operator=False).run()
    node = seed % 4
    reason = summary["stop_reason"]
    assert reason.startswith(f"drive node {node} ("), reason
    assert "rebooted (a brown-out?)" in reason
    assert "implausible" not in summary["bad_frames"]
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(out.file("can.log"))


def test_a_reboot_of_a_node_the_robot_has_not_is_refused():
    data = rebooting(0).model_dump(mode="python")
    data["faults"]["reboot"]["node"] = 9
    refused = r"faults\.reboot\.node 9 is none of the robot's drives"
    with pytest.raises(pydantic.ValidationError, match=refused):
        config.Scenario.model_validate(data)
