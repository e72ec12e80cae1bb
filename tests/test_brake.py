"""The stop that brakes: drives disarmed by their watchdogs while the robot moves (lockstep)."""

import math

import pytest

from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.protocol import AxisError
from tests.conftest import CONFIG
from tests.wire import assert_stopped_on_the_wire

STALL = {"burst": {"every": 5.0, "length": 0.3}, "direction": "to_drives", "until": 5.5}
"""A stall of the bus to the drives longer than their watchdog, 5.0-5.3 s into the run."""
SEEDS = range(10)
COAST = 3.0
"""[s] the simulated robot is run on after the end of the stop, the drives as they were left."""


def stalled(seed):
    scenario = config.shortened(config.load(CONFIG / "circle.yaml"), 6.0)
    data = scenario.model_dump(mode="python")
    data["faults"] = {"seed": seed, **STALL}
    data["noise"]["seed"] = seed
    data["operator"]["enabled"] = False
    return config.Scenario.model_validate(data)


class OtherError:
    """Node 1's drive reports an undervoltage beside its watchdog once it disarmed."""

    def __init__(self, firmware):
        self.firmware, self.step = firmware, firmware.step
        firmware.step = self

    def __call__(self, t, max_ticks=None):
        self.step(t, max_ticks)
        axis = self.firmware.axes[1]
        if axis.errors & AxisError.WATCHDOG_TIMER_EXPIRED:
            axis.states.active_errors |= AxisError.DC_BUS_UNDER_VOLTAGE


def run_stall(tmp_path, seed, other_error=False):
    """(summary, distance the true robot went from the stop's start to rest [m], can.log)."""
    out = RunDirectory(tmp_path / f"seed{seed}{'-other' if other_error else ''}")
    out.begin()
    run = InProcessRun(stalled(seed), out, noise=True, operator=False)
    if other_error:
        OtherError(run.firmware)
    summary = run.run()
    stop = summary["stop_commanded_at"]
    assert stop is not None
    x0, y0 = run._true_at(stop)
    period = run.scenario.period
    run.firmware.poll = lambda now=None: None  # the buses closed with the run
    for k in range(1, round(COAST / period) + 1):  # the plant rolls on after the run's end
        run.firmware.step(run.clock + k * period)
    x1, y1 = run.firmware.plant.pose[:2]
    assert max(abs(w) for w in run.firmware.wheel_speeds()) < 0.5, "still rolling after COAST"
    return summary, math.hypot(x1 - x0, y1 - y0), out.file("can.log")


@pytest.mark.parametrize("seed", SEEDS)
def test_a_stall_past_the_watchdogs_is_braked_and_a_drive_with_another_error_is_said(
    tmp_path, seed
):
    braked, braking, log = run_stall(tmp_path, seed)
    assert "WATCHDOG_TIMER_EXPIRED" in braked["stop_reason"]
    brake = braked["brake"]
    assert brake is not None and brake["failed"] is None
    assert sorted(brake["rearmed"]) == ["fl", "fr", "rl", "rr"]
    assert brake["from_speed"] > 0.9  # [m/s]: the circle at speed when the drives disarmed
    assert braked["left_rolling"] is False and braked["rolling_reason"] is None
    assert braked["speed_at_end"] < 0.01 and braked["all_idle"] is True
    assert_stopped_on_the_wire(log)

    coasted, coasting, log = run_stall(tmp_path, seed, other_error=True)
    assert coasted["brake"] is None and coasted["left_rolling"] is True
    reason = coasted["rolling_reason"]
    assert reason.startswith("the robot was left rolling at ")
    assert "node 1 (fr) reports errors" in reason and "DC_BUS_UNDER_VOLTAGE" in reason
    assert coasted["speed_at_end"] > 0.9 and f"{coasted['speed_at_end']:.2f} m/s" in reason
    assert_stopped_on_the_wire(log)
    # The brake's distance: the measured speed held over the stall's detection, then the
    # ramp to zero within the robot's limits; the free robot rolls against friction alone.
    assert coasting > 0.6
    assert braking < 0.5 * coasting
