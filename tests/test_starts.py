"""Starts off the reference on the robot with mass (issue: the law within the robot's limits):
from 1-2 m off, heading up to pi wrong, at rest or moving, gains twice the shipped ones, a
40 kg payload on 6 A drives, a slippery floor, the schema's defaults elsewhere. Lockstep, no
noise, both plants: no stop, no slip, the scenario's reference tracked from the join's end."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mecanum_hil.controller.join import plan
from mecanum_hil.controller.limits import RobotLimits
from mecanum_hil.controller.setup import gate_yaw_rate
from mecanum_hil.controller.trajectories import Reference
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import scenario_data

COLUMN = {name: i for i, name in enumerate(HIL_COLUMNS)}
DATA = Path(__file__).parent / "data"
USER = {
    "duration": 32.0,
    "settle_time": 15.0,
    "robot": {
        "wheel_radius": 0.05, "half_length": 0.20, "half_width": 0.15, "max_wheel_speed": 50.0,
    },
    "initial_state": {"x": 0.0, "y": -4.0, "theta": -1.2, "v1": 0.7, "v2": 0.0},
    "trajectory": {
        "position": {"type": "circle", "center": [0.5, -1.0], "radius": 4.5, "omega": 0.2},
        "orientation": {"type": "constant", "value": 1.0},
    },
    "gains": {
        "position_p": [2.0, 1.0], "position_d": [2.0, 1.5], "orientation": 1.2, "transversal": 0.9,
    },
    "sigma": {"initial": 0, "switches": [[10.0, 1], [20.0, 0]]},
}  # fmt: skip
"""A user's scenario, everything else the schema's defaults (the dynamic plant)."""
TWICE = {"position_p": [2.0, 2.0], "position_d": [2.0, 2.0], "orientation": 1.5, "transversal": 1.3}
"""Twice the shipped scenarios' gains."""
LINE = {
    **USER,
    "initial_state": {"x": 3.2, "y": 6.8, "theta": -1.2, "v1": 0.5, "v2": 0.0},
    "trajectory": {
        "position": {"type": "line", "start": [5.0, 5.0], "velocity": [0.25, 0.25]},
        "orientation": {"type": "constant", "value": 2.356194490192345},
    },
    "gains": {
        "position_p": [1.0, 1.0], "position_d": [1.0, 1.0], "orientation": 0.75,
        "transversal": 0.65,
    },
    "sigma": {"initial": 0, "switches": [[18.0, 1], [26.0, 0]]},
}  # fmt: skip


def merge(base, **sections):
    data = copy.deepcopy(base)
    for key, value in sections.items():
        data[key] = {**data[key], **value} if isinstance(data.get(key), dict) else value
    return data


CASES = {
    "moving, heading 1.2 rad off": USER,
    "at rest": merge(USER, initial_state={"v1": 0.0}),
    "heading pi wrong": merge(USER, initial_state={"theta": math.pi, "v1": 0.0}),
    "dexterous, heading pi wrong, moving": merge(
        USER,
        initial_state={"theta": 1.0 + math.pi - 0.05, "v1": 0.3},
        sigma={"initial": 1, "switches": [[12.0, 0], [25.0, 1]]},
    ),
    "2 m off, twice the gains": merge(USER, gains=TWICE, initial_state={"x": 2.0, "y": -4.0}),
    "40 kg payload on 6 A drives": merge(
        USER, gains=TWICE, plant={"mass": 65.0, "yaw_inertia": 2.8}, drive={"current_limit": 6.0}
    ),
    "line, 1.8 m off, heading 2 rad wrong, moving": LINE,
    "line, moving sideways": merge(
        LINE, initial_state={"x": 6.0, "y": 4.0, "theta": 0.5, "v1": 0.0, "v2": 0.4}
    ),
    "clockwise, 2.5 m off": merge(
        USER,
        trajectory={
            "position": {"type": "circle", "center": [0.0, 0.0], "radius": 5.0, "omega": -0.18},
            "orientation": {"type": "linear", "offset": 4.71238898038469, "rate": -0.18},
        },
        initial_state={"x": 2.0, "y": -6.5, "theta": 2.0, "v1": 0.0},
    ),
    "slippery floor": merge(USER, plant={"friction_coefficient": 0.3}, initial_state={"v1": 0.0}),
    "the required keys only": {
        **{key: USER[key] for key in ("duration", "robot", "trajectory", "gains", "sigma")},
        "initial_state": {"x": 1.0, "y": -4.0, "theta": 0.0},
    },
}


def run(data, model):
    scenario = config.validate(merge(data, plant={"model": model}))
    run = InProcessRun(scenario, None, noise=False, operator=False)
    return run.run(), np.array(run.rows)


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
@pytest.mark.parametrize("case", list(CASES))
def test_a_start_off_the_reference_joins_it_without_slip_and_tracks_from_the_joins_end(case, model):
    summary, rows = run(CASES[case], model)
    assert summary["stop_reason"] is None and summary["ended_by"] == "completed"
    assert summary["peak_slip"] <= 1e-3  # [m/s]
    assert summary["odometry_drift"]["max"] <= 5e-3
    join_end = summary["join_end"]
    assert summary["join"] is not None and join_end is not None
    assert join_end < summary["duration"] - 10.0
    after = rows[:, COLUMN["t"]] >= join_end
    error = np.hypot(
        rows[after, COLUMN["x_true"]] - rows[after, COLUMN["x_d"]],
        rows[after, COLUMN["y_true"]] - rows[after, COLUMN["y_d"]],
    )
    assert float(np.sqrt(np.mean(error**2))) <= 3e-3
    assert summary["limited_share"] <= 0.05


def quiet_scenario(model):
    """A reference that starts where the robot stands, at rest, and asks little of it (the
    suite's base robot)."""
    data = scenario_data(duration=12.0, settle_time=0.0)
    data["initial_state"] = {"x": 0.0, "y": 0.0, "theta": 0.3, "v1": 0.0, "v2": 0.0}
    data["trajectory"] = {
        "position": {
            "type": "spline", "waypoints": [[0.0, 0.0], [1.5, 0.5], [3.0, 0.0]], "speed": 0.3,
            "start_time": 1.0,
        },
        "orientation": {"type": "linear", "offset": 0.3, "rate": 0.02},
    }  # fmt: skip
    data["sigma"] = {"initial": 1, "switches": []}
    data["plant"]["model"] = model
    data.pop("noise", None)
    return data


@pytest.mark.parametrize("model", ["dynamic", "kinematic"])
def test_where_nothing_limits_the_trace_is_the_papers_law_as_before_the_limits(model):
    """tests/data/quiet-*.csv: every 20th row of the trace this scenario gave before the
    limiter and the join existed."""
    want = np.loadtxt(DATA / f"quiet-{model}.csv", delimiter=",", skiprows=1)
    run = InProcessRun(config.validate(quiet_scenario(model)), None, noise=False, operator=False)
    summary, rows = run.run(), np.array(run.rows)
    assert summary["join"] is None and summary["limited_commands"] == 0
    assert summary["shaped_commands"] == 0
    np.testing.assert_allclose(rows[::20], want, rtol=0, atol=1e-9)


def test_the_extension_starts_from_the_encoders_and_the_plant_from_the_scenarios_velocity():
    data = merge(CASES["at rest"], initial_state={"v1": 0.7}, duration=3.0, settle_time=0.0)
    data["sigma"] = {"initial": 0}
    summary, rows = run(data, "dynamic")
    first = rows[0]
    # the robot coasted through start-up (drives IDLE): slower than 0.7 m/s, and the
    # extension starts at what the encoders measure, not at the scenario's 0.7 m/s
    assert 0.2 < first[COLUMN["v1_meas"]] < 0.7
    assert first[COLUMN["v1"]] == pytest.approx(first[COLUMN["v1_meas"]], abs=1e-9)
    assert summary["odometry_drift"]["max"] <= 1e-3  # the coasting is in the odometry


def test_the_join_starts_at_the_robot_and_ends_on_the_reference_within_its_budget():
    scenario = config.validate(CASES["at rest"])
    reference = Reference(scenario.trajectory)
    limits = RobotLimits.of(scenario)
    join = plan(reference, 0.0, (0.0, -4.0, -1.2), (0.0, 0.0, 0.0), limits, scenario.gains, 0.6)
    assert join is not None
    start = join.apply(reference(0.0))
    assert (start.x[0], start.y[0], start.x[1], start.y[1]) == pytest.approx((0.0, -4.0, 0, 0))
    assert start.theta[0] == pytest.approx(-1.2)
    for t in (join.end, join.end + 0.01, join.end + 5.0):
        assert join.apply(reference(t)) == reference(t)
    times = np.linspace(0.0, join.end, 400)
    offsets = [join.apply(reference(t)) for t in times]
    own = [reference(t) for t in times]
    extra = max(
        math.hypot(j.x[2] - o.x[2], j.y[2] - o.y[2]) for j, o in zip(offsets, own, strict=True)
    )
    assert extra <= 0.6 * limits.acceleration() + 1e-9
    speed = max(math.hypot(j.x[1], j.y[1]) for j in offsets)
    assert speed <= limits.speed()


def test_the_energy_saving_gate_is_derived_from_the_robot_where_not_set():
    data = merge(USER)
    scenario = config.validate(data)
    limits = RobotLimits.of(scenario)
    top = 4.5 * 0.2  # the circle's speed [m/s]
    assert gate_yaw_rate(scenario) == pytest.approx(limits.acceleration() / top, rel=1e-2)
    slippery = config.validate(merge(data, plant={"friction_coefficient": 0.3}))
    assert gate_yaw_rate(slippery) < gate_yaw_rate(scenario)
    assert gate_yaw_rate(config.validate(merge(data, supervisor={"max_yaw_rate": 1.0}))) == 1.0


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "mecanum_hil", *args], capture_output=True, text=True, timeout=120
    )


def test_a_run_that_could_not_follow_ends_limited_with_one_warning_and_exit_1(tmp_path):
    """Every command clipped by max_wheel_speed: a reference faster than the wheels."""
    data = merge(USER, duration=8.0, settle_time=2.0, initial_state={"v1": 0.0})
    data["sigma"] = {"initial": 0}
    data["trajectory"]["position"]["omega"] = 0.45  # 2 m/s on the circle: beyond 50 rad/s
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(data))
    result = cli(
        "run", str(path), "--out", str(tmp_path / "out"), "--no-noise", "--operator-port", "0"
    )
    assert result.returncode == 1, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "could not follow" in warnings[0]
    summary = yaml.safe_load((tmp_path / "out" / "summary.json").read_text())
    assert summary["ended_by"] == "limited" and summary["stop_reason"] is None
    assert summary["limited_share"] > 0.05 and summary["all_idle"] is True


def test_check_names_what_the_robot_cannot_give_and_refuses_what_cannot_run(tmp_path):
    fast = merge(USER)
    fast["trajectory"]["position"]["omega"] = 0.45
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(fast))
    result = cli("check", str(path))
    assert result.returncode == 0
    lines = result.stderr.splitlines()
    assert any("rad/s of a wheel" in line for line in lines), lines
    never = merge(USER, sigma={"initial": 1, "switches": []})
    never["trajectory"]["position"].update(radius=1.0, omega=3.5)
    path.write_text(yaml.safe_dump(never))
    result = cli("check", str(path))
    assert result.returncode == 2 and "for the whole run" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    shipped = cli("check", "config/circle.yaml")
    assert shipped.returncode == 0 and "warning" not in shipped.stderr
