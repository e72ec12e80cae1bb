"""identify --energy against simulated robots whose losses it was not told (lockstep)."""

from __future__ import annotations

import math

import pytest
import yaml

from mecanum_hil.deploy.bus.buses import TappedBus
from mecanum_hil.deploy.bus.buslog import BusLog
from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.tools.energy import energy_table, ratios
from mecanum_hil.deploy.tools.identify_energy import (
    identify_energy,
    plan,
    write_scenario,
    written_values,
)
from mecanum_hil.deploy.tools.losses import PARAMETERS, Leg, Losses, fit, power, true_bearing
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.loads import GRAVITY
from tests.conftest import CONFIG
from tests.wire import assert_stopped_on_the_wire

EXPERIMENT = {"speeds": [0.25, 1.0], "settle": 0.3, "window": 0.4}
"""A short experiment: two speeds (the viscous friction needs two), 0.4 s windows."""
SPEEDS = (0.25, 1.0)
"""[m/s] of the energy figures compared."""
BOTH: dict[str, float | None] = {"forward": 0.0, "sideways": 90.0}
SETTLE, WINDOW = 3.0, 1.0
"""[s] of the energy runs compared (both robots measured alike)."""
SETS = {
    "coulomb x0.5, bearing x2": ({"coulomb_friction": 0.015}, {"roller_bearing_friction": 0.30}),
    "coulomb x2, bearing x0.5": ({"coulomb_friction": 0.06}, {"roller_bearing_friction": 0.075}),
    "viscous x2, rolling x1.5, bearing x1.5": (
        {"viscous_friction": 2e-4},
        {"rolling_resistance": 0.015, "roller_bearing_friction": 0.225},
    ),
}
"""The simulated robots: config/circle.yaml's with these drive and plant keys."""


def told() -> config.Scenario:
    """What the identifier is told: circle.yaml's robot, the literature's losses."""
    data = yaml.safe_load((CONFIG / "circle.yaml").read_text())
    data["identification"] = EXPERIMENT
    return config.validate(data)


def truth(robot: config.Scenario) -> dict[str, float]:
    drive, plant = robot.drive, robot.plant
    return {
        "viscous_friction": drive.viscous_friction,
        "coulomb_friction": drive.coulomb_friction,
        "rolling_resistance": plant.rolling_resistance,
        "roller_bearing": true_bearing(plant),
    }


@pytest.mark.parametrize("name", SETS)
def test_the_written_scenario_predicts_the_robots_energy(name, tmp_path):
    scenario = told()
    drive, plant = SETS[name]
    robot = scenario.model_copy(
        update={
            "drive": scenario.drive.model_copy(update=drive),
            "plant": scenario.plant.model_copy(update=plant),
            "identification": config.Identification(),
        }
    )
    log = BusLog(tmp_path / "can.log")

    def tap(bus):
        return TappedBus(bus, on_send=lambda m: log.record(m, rx=False), on_recv=log.record)

    try:
        result = identify_energy(scenario, tap=tap, simulated=robot)
    finally:
        log.close()
    assert result.confirmed_idle
    assert_stopped_on_the_wire(tmp_path / "can.log")  # after both phases
    fitted, true = result.fit, truth(robot)
    for parameter in PARAMETERS:
        estimate = fitted.estimates[parameter]
        assert estimate is not None
        assert estimate.value == pytest.approx(true[parameter], rel=0.05), parameter
        assert 0 < estimate.half_width < 0.05 * true[parameter], parameter
    source, out = tmp_path / "told.yaml", tmp_path / "fitted.yaml"
    source.write_text(yaml.safe_dump(yaml.safe_load((CONFIG / "circle.yaml").read_text())))
    write_scenario(source, out, written_values(fitted, scenario))
    predicted = config.load(out)
    assert predicted.energy.transversal_factor != scenario.energy.transversal_factor
    rows = {
        label: energy_table(s, SPEEDS, BOTH, settle=SETTLE, window=WINDOW)
        for label, s in (("true", robot), ("predicted", predicted))
    }
    for a, b in zip(rows["true"], rows["predicted"], strict=True):
        assert a.stop_reason is None and b.stop_reason is None
        assert b.per_unit == pytest.approx(a.per_unit, rel=0.05), (a.direction, a.speed)
    ratio_true, ratio_predicted = ratios(rows["true"]), ratios(rows["predicted"])
    for speed in SPEEDS:
        assert ratio_predicted[speed] == pytest.approx(ratio_true[speed], rel=0.03), speed


def test_without_a_stand_the_sum_is_fitted_written_and_the_drives_stop(tmp_path):
    data = yaml.safe_load((CONFIG / "circle.yaml").read_text())
    data["identification"] = {**EXPERIMENT, "stand": False}
    source, out = tmp_path / "robot.yaml", tmp_path / "fitted.yaml"
    source.write_text(yaml.safe_dump(data))
    status = main(
        ["identify", "--energy", str(source), "--write", str(out), "--out", str(tmp_path / "run")]
    )
    assert status == 0
    assert_stopped_on_the_wire(tmp_path / "run" / "can.log")
    scenario = config.load(source)
    written = config.load(out)
    # Coulomb friction and rolling resistance, both speed-independent, lumped at the motor
    load = scenario.plant.mass * GRAVITY / 4
    lumped = scenario.drive.coulomb_friction + (
        scenario.plant.rolling_resistance * load * scenario.robot.wheel_radius
        / scenario.robot.gear_ratio
    )  # fmt: skip
    assert written.drive.coulomb_friction == pytest.approx(lumped, rel=0.05)
    assert written.plant.rolling_resistance == 0.0
    assert written.plant.roller_rolling_resistance == scenario.plant.roller_rolling_resistance
    # The bearing carries what the sum overstates where the rollers spin (the rolling
    # resistances add as a vector): sideways, per N |v| and wheel, sqrt(2) c_b + |(c_w,
    # sqrt(2) c_r)| = c_w + sqrt(2) (c_r + c_b') (the wheel's part in the Coulomb friction)
    plant = scenario.plant
    c_w, c_r = plant.rolling_resistance, plant.roller_rolling_resistance
    vector = math.hypot(c_w, math.sqrt(2.0) * c_r) - c_w - math.sqrt(2.0) * c_r
    effective = true_bearing(plant) + vector / math.sqrt(2.0)
    assert true_bearing(written.plant) == pytest.approx(effective, rel=0.05)
    # and with it the written scenario's energy is the robot's
    both = [
        energy_table(s, SPEEDS, BOTH, settle=SETTLE, window=WINDOW) for s in (scenario, written)
    ]
    for a, b in zip(*both, strict=True):
        assert a.stop_reason is None and b.stop_reason is None
        assert b.per_unit == pytest.approx(a.per_unit, rel=0.05), (a.direction, a.speed)
    assert written.trajectory == scenario.trajectory  # the rest as it was


def test_a_leg_outside_the_area_is_refused_before_anything_moves(tmp_path, capsys):
    data = yaml.safe_load((CONFIG / "circle.yaml").read_text())
    data["identification"] = {"area": [2.0, 3.0]}
    source = tmp_path / "robot.yaml"
    source.write_text(yaml.safe_dump(data))
    assert main(["identify", "--energy", str(source), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "identification.area: forward at 1 m/s" in err[-1]
    assert "Traceback" not in "".join(err)
    assert (tmp_path / "run" / "can.log").read_text().strip() == ""  # nothing on the bus


@pytest.mark.parametrize(
    "section",
    [{"speeds": []}, {"speeds": [0.5, 0.5]}, {"area": [0.0, 1.0]}, {"windows": 1.0}],
)
def test_bad_identification_keys_are_refused(section):
    data = yaml.safe_load((CONFIG / "circle.yaml").read_text())
    data["identification"] = section
    with pytest.raises(config.ConfigError):
        config.validate(data)


def test_the_fit_recovers_exact_data_and_lumps_without_a_stand():
    scenario = told()
    losses = Losses(1e-4, 0.03, 0.012, 0.027, 0.06)

    def legs(truth: Losses) -> list[Leg]:
        result = []
        for on_stand in (True, False):
            for leg in plan(scenario, on_stand):
                p = power(scenario, leg.motor, on_stand, truth)
                result.append(Leg(leg.motion, leg.speed, p, p, leg.motor, 4))
        return result

    result = fit(legs(losses), scenario)
    assert result.rms_relative < 1e-12
    for name in PARAMETERS:
        assert result.estimates[name].value == pytest.approx(getattr(losses, name), rel=1e-9)
    # without a stand and without the roller's rolling resistance (the wheel's then adds to
    # the drivetrain's Coulomb friction in every motion), N c_w r / G lumped into c exactly
    held = scenario.plant.model_copy(update={"roller_rolling_resistance": 0.0})
    unheld = scenario.model_copy(update={"plant": held})
    bare = Losses(1e-4, 0.03, 0.012, 0.0, 0.06)
    floor = fit([leg for leg in legs(bare) if leg.motion != "stand"], unheld)
    assert not floor.separated and floor.estimates["rolling_resistance"] is None
    load = scenario.plant.mass * GRAVITY / 4
    lumped = 0.03 + 0.012 * load * scenario.robot.wheel_radius / scenario.robot.gear_ratio
    assert floor.estimates["coulomb_friction"].value == pytest.approx(lumped, rel=1e-9)
    assert floor.estimates["roller_bearing"].value == pytest.approx(0.06, rel=1e-9)
