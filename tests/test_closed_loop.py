"""The guarantees of Theorem 1 measured on the offline closed loop (no noise)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from mecanum_hil.controller.generic import compile_system
from mecanum_hil.controller.models import mecanum_point, mecanum_symbolic
from mecanum_hil.controller.trajectories import Reference
from mecanum_hil.deploy.record.columns import TRACE_COLUMNS
from mecanum_hil.deploy.tools.simulate import integrate
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import wrap_angle
from tests.conftest import scenario_data

COL = {name: i for i, name in enumerate(TRACE_COLUMNS)}


def analytic_error(t, e0, de0, l1, l2):
    """Solution of e'' + l2 e' + l1 e = 0."""
    companion = np.array([[0.0, 1.0], [-l1, -l2]])
    return np.array([(expm(companion * ti) @ np.array([e0, de0]))[0] for ti in t])


def check_position_error_is_analytic(scenario, trace):
    t = trace[:, COL["t"]]
    x0 = scenario.initial_state
    c, s = math.cos(x0.theta), math.sin(x0.theta)
    world_velocity = (x0.v1 * c - x0.v2 * s, x0.v1 * s + x0.v2 * c)
    gains = scenario.gains
    worst = 0.0
    for axis, name in enumerate(("x", "y")):
        desired = trace[:, COL[f"{name}_d"]]
        error = desired - trace[:, COL[name]]
        ref = Reference(scenario.trajectory)(0.0)
        desired_rate = (ref.x, ref.y)[axis][1]
        expected = analytic_error(
            t,
            error[0],
            desired_rate - world_velocity[axis],
            gains.position_p[axis],
            gains.position_d[axis],
        )
        worst = max(worst, float(np.max(np.abs(error - expected))))
    return worst


@pytest.fixture(scope="module")
def switching_run():
    scenario = config.validate(scenario_data())
    trace, events, _ = integrate(scenario, noise=False)
    return scenario, trace, events


def segments(mask):
    """(start, end) index pairs of the runs where mask is True (end inclusive)."""
    edges = np.flatnonzero(np.diff(mask.astype(int)))
    starts = [0, *(edges + 1)] if mask[0] else list(edges[~mask[edges]] + 1)
    result = []
    for start in starts:
        end = start
        while end + 1 < len(mask) and mask[end + 1]:
            end += 1
        result.append((start, end))
    return result


def test_the_run_switches_through_the_supervisor(switching_run):
    _, trace, events = switching_run
    assert len(events) >= 5
    delayed = [e for e in events if e.to_sigma == 0 and e.t_active > e.t_requested]
    assert delayed, "the supervisor should have deferred a switch to energy-saving"
    assert np.all(np.isin(trace[:, COL["sigma"]], (0, 1)))


def test_position_error_follows_the_designed_dynamics_within_1mm(switching_run):
    scenario, trace, _ = switching_run
    assert check_position_error_is_analytic(scenario, trace) < 1e-3


def test_position_error_with_drag_model_from_the_generic_derivation():
    scenario = config.validate(
        scenario_data(duration=20.0, sigma={"initial": 0, "switches": [[6.0, 1], [12.0, 0]]})
    )
    model = compile_system(mecanum_symbolic(drag=True), mecanum_point())
    trace, _, _ = integrate(scenario, noise=False, model=model)
    assert check_position_error_is_analytic(scenario, trace) < 1e-3


def test_orientation_error_decays_exponentially_in_dexterous_mode(switching_run):
    scenario, trace, _ = switching_run
    rate = scenario.gains.orientation
    dexterous = (trace[:, COL["sigma"]] == 1) & (trace[:, COL["sigma_requested"]] == 1)
    found = 0
    for start, end in segments(dexterous):
        rows = trace[start : end + 1]
        error = np.array(
            [
                wrap_angle(d - a)
                for d, a in zip(rows[:, COL["theta_d"]], rows[:, COL["theta"]], strict=True)
            ]
        )
        elapsed = rows[:, COL["t"]] - rows[0, COL["t"]]
        assert abs(error[0]) > 0.1
        assert np.max(np.abs(error - error[0] * np.exp(-rate * elapsed))) < 1e-6
        found += 1
    assert found == 2


def test_v2_decays_exponentially_in_energy_saving_mode(switching_run):
    scenario, trace, _ = switching_run
    rate = scenario.gains.transversal
    found = 0
    for start, end in segments(trace[:, COL["sigma"]] == 0):
        rows = trace[start : end + 1]
        v2 = rows[:, COL["v2"]]
        elapsed = rows[:, COL["t"]] - rows[0, COL["t"]]
        assert np.max(np.abs(v2 - v2[0] * np.exp(-rate * elapsed))) < 1e-6
        found += abs(v2[0]) > 0.5
    assert found >= 2, "v2 should start large in the energy-saving segments after dexterous ones"


def test_v2_never_jumps_across_a_switch(switching_run):
    scenario, trace, _ = switching_run
    sigma, v2, u2 = trace[:, COL["sigma"]], trace[:, COL["v2"]], trace[:, COL["u2"]]
    period = scenario.period
    switches = np.flatnonzero(np.diff(sigma) != 0) + 1
    assert len(switches) >= 5
    for i in switches:
        allowed = period * np.max(np.abs(u2[i - 2 : i + 2])) * 1.2 + 1e-9
        assert abs(v2[i] - v2[i - 1]) <= allowed


def test_naive_baseline_jumps_v2_and_loses_the_position():
    scenario = config.validate(
        scenario_data(duration=20.0, sigma={"initial": 0, "switches": [[6.0, 1], [12.0, 0]]})
    )
    trace, _, _ = integrate(scenario, controller="naive", noise=False)
    v2 = trace[:, COL["v2"]]
    switch = int(np.flatnonzero(np.diff(trace[:, COL["sigma"]]) < 0)[0]) + 1
    assert abs(v2[switch - 1]) > 1.0 and v2[switch] == 0.0
    assert check_position_error_is_analytic(scenario, trace) > 0.1


def test_supervisor_falls_back_when_the_desired_speed_vanishes():
    spline = {"type": "spline", "waypoints": [[0, -8], [6, -6], [10, 0]], "speed": 1.0}
    data = scenario_data(
        duration=25.0,
        settle_time=5.0,
        initial_state={"x": 0.0, "y": -8.0, "theta": 0.3, "v1": 0.0, "v2": 0.0},
        trajectory={"position": spline, "orientation": {"type": "constant", "value": 0.0}},
        sigma={"initial": 0, "switches": []},
    )
    scenario = config.validate(data)
    trace, events, _ = integrate(scenario, noise=False)
    reasons = [e.reason for e in events]
    assert reasons[0] == "aligned with the direction of travel"
    assert any(r.startswith("fallback: ") for r in reasons), reasons
    assert trace[-1, COL["sigma"]] == 1
    assert np.all(np.isfinite(trace))
    assert check_position_error_is_analytic(scenario, trace) < 1e-3
