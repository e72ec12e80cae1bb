"""The wheels' torques against the configured robot's (controller/torque_check.py): a motor
turning against robot.directions, on a robot without an IMU, stopped within half a second of the
first motion and named, over ten seeds on both plants; what it adds to the bus."""

from __future__ import annotations

from typing import Any

import pytest

from mecanum_hil.controller.torque_check import TorqueCheck
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, inverse
from mecanum_hil.mecanum.protocol import Command
from tests.conftest import CONFIG

SEEDS = range(10)
NODES = {"fl": 0, "fr": 1, "rr": 2, "rl": 3}


def lockstep(
    name: str, seconds: float, model: str, seed: int, faults: dict[str, Any] | None = None
) -> InProcessRun:
    """A shipped scenario cut to ``seconds`` on ``model``, its noise seeded, without an IMU."""
    data = config.shortened(config.load(CONFIG / f"{name}.yaml"), seconds).model_dump()
    data["plant"]["model"] = model
    data["operator"]["enabled"] = False
    data["noise"]["seed"] = seed
    data["faults"] = faults
    run = InProcessRun(config.validate(data), None, operator=False)
    run.run()
    return run


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("seed", SEEDS)
def test_a_reversed_motor_is_stopped_within_half_a_second_naming_its_drive(
    seed: int, model: str
) -> None:
    """Without the check the dynamic plant's run completed metres off (tests/
    test_injected_faults.py) and the kinematic plant's stopped at 0.5 s as 'the wheels slipped'."""
    name, wheel = (("circle", "fr"), ("line", "rl"), ("circle", "rr"), ("line", "fl"))[seed % 4]
    run = lockstep(name, 1.5, model, seed, {"plant": {"reversed_wheel": wheel}})
    controller = run.controller
    reason = controller.stop_reason
    assert reason is not None
    assert reason.startswith(f"drive node {NODES[wheel]} ({wheel}): the wheels' torques fight")
    assert "reversed motor" in reason
    assert controller.tau <= 0.5  # the running periods before the stop: the first motion's
    assert controller.shutdown.figures()["all_idle"]


def test_the_check_polls_get_iq_where_the_drives_send_none() -> None:
    """Four RTR requests a period and their answers are what the check adds to can.log; the
    trace is the one without it (the answers change nothing the law reads)."""
    data = config.shortened(config.load(CONFIG / "line.yaml"), 1.0).model_dump()
    data["operator"]["enabled"] = False
    runs = {}
    for mode in ("stop", "off"):
        data["controller"]["torque_check"] = mode
        run = InProcessRun(config.validate(data), None, noise=False, operator=False)
        sent: list[Command] = []
        send = run.controller.bank.send

        def spy(message: Any, send: Any = send, sent: list[Command] = sent) -> None:
            if message.is_remote_frame:
                sent.append(Command(message.arbitration_id & 0x1F))
            send(message)

        run.controller.bank.send = spy  # type: ignore[method-assign]
        run.run()
        runs[mode] = (run, sent)
    (on, polls), (off, none) = runs["stop"], runs["off"]
    assert none.count(Command.GET_IQ) == 0
    # every running period, and the one the scenario ends in
    assert polls.count(Command.GET_IQ) == 4 * (on.controller.running_steps + 1)
    assert on.rows == off.rows
    assert on.controller.torque_check is not None
    assert on.controller.torque_check.checked > 0


def scenario() -> config.Scenario:
    data = config.load(CONFIG / "circle.yaml").model_dump()
    data["controller"]["torque_check"] = "warn"
    return config.validate(data)


def test_a_robot_as_configured_pushes_nothing_into_the_kernel() -> None:
    """A constant acceleration along x, the torques the configured model gives it: no residual."""
    check = TorqueCheck(scenario())
    limits, h = check.limits, check.period
    r, m, spin = limits.geometry.wheel_radius, limits.mass, limits.wheel_inertia
    for k in range(40):
        v = 0.2 + 0.5 * k * h
        speeds = inverse(limits.geometry, v, 0.0, 0.0)
        alpha = 0.5 / r
        friction = [c + limits.viscous * s for c, s in zip(limits.coulomb, speeds, strict=True)]
        torques = tuple(spin * alpha + r * m * 0.5 / 4.0 + f for f in friction)
        assert check.check(speeds, torques) is None  # type: ignore[arg-type]
    assert check.residual() == pytest.approx([0.0] * 4, abs=0.02)


def test_a_wheel_pushing_against_the_others_is_named() -> None:
    check = TorqueCheck(scenario())
    speeds = inverse(check.limits.geometry, 0.5, 0.0, 0.0)
    torques = list(check.limits.coulomb)
    torques[2] += 2.0  # rr alone pushes: half of it into the kernel, the rest on the body
    reasons = [check.check(speeds, tuple(torques)) for _ in range(40)]  # type: ignore[arg-type]
    named = [r for r in reasons if r is not None]
    assert named and named[0].startswith("wheel rr: the wheels' torques fight each other")
    # stale torques start the window over
    assert check.check(speeds, None) is None and check.check(speeds, tuple(torques)) is None  # type: ignore[arg-type]
    assert WHEELS[2].key == "rr"


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("seed", SEEDS)
def test_a_reversed_motor_on_a_robot_already_rolling_is_named_not_taken_for_slip(
    seed: int, model: str
) -> None:
    """Started on its path at its speed, the reversed wheel's encoder disagrees with the others
    at once: the slip watch stops first, and named it 'the wheels slipped' (the circle's seeds on
    the dynamic plant, 5 of 10) until it asked which wheel, turned back, makes the four agree on
    the reference's motion."""
    from mecanum_hil.deploy.tools.fault_table import on_the_path

    name, wheel = (("circle", "fr"), ("line", "rl"), ("circle", "rr"), ("line", "fl"))[seed % 4]
    scenario = on_the_path(config.shortened(config.load(CONFIG / f"{name}.yaml"), 1.5))
    changes = {"plant.model": model, "operator.enabled": False, "noise.seed": seed}
    changes["faults"] = {"plant": {"reversed_wheel": wheel}}
    run = InProcessRun(config.override(scenario, changes, "test"), None, operator=False)
    run.run()
    reason = run.controller.stop_reason
    assert reason is not None and reason.startswith(f"drive node {NODES[wheel]} ({wheel}): ")
    assert "reversed motor" in reason and "slipped" not in reason
    assert run.controller.tau <= 0.5
    assert run.controller.shutdown.figures()["all_idle"]
