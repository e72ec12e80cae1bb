"""``mecanum-hil energy``: steady motion over the bus, and the paper's premise from the physics."""

from __future__ import annotations

import pytest

from deploy.cli import main
from deploy.tools.energy import energy_table, ratios
from mecanum import config
from tests.conftest import CONFIG

BOTH = {"forward": 0.0, "sideways": 90.0}


def steady(**plant):
    """Forward and sideways at 0.5 m/s on config/circle.yaml's robot, ``plant`` changed."""
    data = config.load(CONFIG / "circle.yaml").model_dump(mode="json")
    data["plant"] = {**data["plant"], **plant}
    rows = energy_table(config.validate(data), [0.5], BOTH)
    assert all(row.stop_reason is None for row in rows)
    for row in rows:  # steady: 6 s at 0.5 m/s
        assert row.travelled == pytest.approx(0.5 * 6.0, rel=0.01)
    return rows


ROLLERS = ("roller", "rolling", "copper")
"""The account's terms the rollers change: their own resistance and bearings, the rolling
resistance they share with the wheel's (one vector), and the copper loss of the torque they
ask of the motors."""


def test_sideways_costs_what_the_rollers_add_to_forward_motion():
    forward, sideways = steady()
    ratio = ratios([forward, sideways])[0.5]
    added = sum(sideways.account[k] - forward.account[k] for k in ROLLERS)
    assert ratio == pytest.approx(1.0 + added / forward.per_unit, rel=0.01)
    # the rest costs the same: the wheels turn as fast either way
    assert sideways.account["motor_friction"] == pytest.approx(
        forward.account["motor_friction"], rel=0.01
    )
    assert forward.account["roller"] < 1e-3 * forward.per_unit  # ahead the rollers stand still
    assert forward.power == pytest.approx(forward.per_unit * 0.5, rel=0.01)


def test_without_roller_losses_sideways_costs_what_forward_does():
    # The wheels turn as fast sideways as ahead and the floor holds the rollers within
    # plant.slip_velocity (1e-5 m/s, 2e-5 of the speed): without the rollers' resistance and
    # bearings nothing else tells the directions apart. 0.5 % covers what the measurement
    # adds: the window's ends taken at the controller's 20 Hz Get_Powers (the same in both
    # directions) and the true pose's distance over 3 m.
    rows = steady(roller_rolling_resistance=0.0, roller_bearing_friction=0.0)
    assert ratios(rows)[0.5] == pytest.approx(1.0, abs=0.005)


def test_the_account_closes_to_a_ten_thousandth_of_what_the_drives_drew():
    for row in steady():
        account = row.run_account
        assert abs(account["residual"]) <= 1e-4 * account["electrical"]
        assert account["electrical"] > 50.0  # [J]: 12.5 s of motion


def test_without_a_floor_the_directions_cost_the_same():
    # the kinematic plant has no rollers and no floor: what makes sideways dear is missing
    data = config.load(CONFIG / "circle.yaml").model_dump(mode="json")
    data["plant"]["model"] = "kinematic"
    rows = energy_table(config.validate(data), [0.5], BOTH)
    assert ratios(rows)[0.5] == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("speeds", ["0.5,x", "0,0.5", "-1", "nan"])
def test_bad_speeds_are_one_line_and_exit_code_2(speeds, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["energy", str(CONFIG / "circle.yaml"), "--speeds", speeds])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--speeds" in err[-1] and "Traceback" not in "".join(err)
