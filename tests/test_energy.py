"""``mecanum-hil energy``: steady motion over the bus, and the paper's premise from the physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.tools.energy import energy_table, ratios
from mecanum_hil.deploy.tools.saving import drawn, same_path_span
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.robot_parameters import ranges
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
    # Sideways and ahead the wheels turn at the same speeds under the same loads, so motor
    # friction, copper loss and the wheels' rolling resistance are the same; what could still
    # tell the directions apart is the floor's slip (held within plant.slip_velocity, 1e-5 m/s,
    # 2e-5 of the speed) and the window's ends (the controller's Get_Powers at 20 Hz, the same
    # instants in both directions). 1e-3 is fifty times the slip's share (measured: 1.0 to 1e-8).
    rows = steady(roller_rolling_resistance=0.0, roller_bearing_friction=0.0)
    assert ratios(rows)[0.5] == pytest.approx(1.0, abs=1e-3)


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


def _trace(t, x, y):
    """HIL_COLUMNS rows with only time, true position and the drives' power (1 W each) set."""
    rows = np.zeros((len(t), len(HIL_COLUMNS)))
    rows[:, HIL_COLUMNS.index("t")] = t
    rows[:, HIL_COLUMNS.index("x_true")] = x
    rows[:, HIL_COLUMNS.index("y_true")] = y
    for w in WHEELS:
        rows[:, HIL_COLUMNS.index(f"power_{w.key}")] = 1.0
    return rows


def test_the_saving_compares_runs_only_where_they_drove_the_same_path():
    t = np.linspace(0.0, 10.0, 1001)
    a = _trace(t, 0.1 * t, 0.0 * t)
    # a few millimetres apart throughout: the whole run
    start, end, apart, whole = same_path_span(a, _trace(t, 0.1 * t + 0.004, 0.0 * t))
    assert (start, end, whole) == (0.0, 10.0, True) and apart == pytest.approx(0.004)
    # parted at 3 s (a slipping start): compared over the 3 to 10 s it drove the same path
    late = np.where(t < 3.0, 0.5, 0.0)
    start, end, apart, whole = same_path_span(a, _trace(t, 0.1 * t, late))
    assert not whole and (start, end) == pytest.approx((3.0, 10.0)) and apart == 0.0
    assert drawn(a, start, end) == pytest.approx(4 * 7.0)  # [J]: 4 W over 7 s
    # on the same path for less than half the run: no comparison
    start, end, apart, _ = same_path_span(a, _trace(t, 0.1 * t, np.where(t < 6.0, 0.5, 0.0)))
    assert start == end and math.isnan(apart)


def test_each_parameters_range_holds_its_default_and_the_carried_ones_are_plant_or_drive_keys():
    sections = {"plant": config.Plant(), "drive": config.Drive()}
    for r in ranges():
        section, name = r.key.split(".")
        default = getattr(sections[section], name)
        assert r.low <= default <= r.high, r.key
        assert r.low < r.high, r.key
    carried = [r.key for r in ranges() if r.energy]
    assert "plant.roller_radius" in carried and "drive.coulomb_friction" in carried


@pytest.mark.parametrize("workers", ["0", "x", "65"])
def test_bad_workers_are_one_line_and_exit_code_2(workers, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["energy", str(CONFIG / "circle.yaml"), "--ranges", "--workers", workers])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--workers" in err[-1] and "Traceback" not in "".join(err)
