"""The law's demand within the robot's limits (controller/limits.py, controller/limiter.py):
pure properties over random states and demands, and the limits' figures from physics."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecanum_hil.controller.limiter import DemandLimiter, within
from mecanum_hil.controller.limits import RAMP_SHARE, RobotLimits
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.loads import GRAVITY
from tests.conftest import scenario_data

SCENARIO = config.validate(scenario_data())
LIMITS = RobotLimits.of(SCENARIO)
H = SCENARIO.period

speeds = st.floats(-1.2, 1.2)
accelerations = st.floats(-8.0, 8.0)
yaw_rates = st.floats(-4.0, 4.0)


def body_acceleration(v1: float, v2: float, u: tuple[float, float, float]) -> tuple[float, float]:
    """The position's acceleration in the body frame (u1 - v2 u3, u2 + v1 u3) [m/s^2]."""
    return (u[0] - v2 * u[2], u[1] + v1 * u[2])


@settings(max_examples=300, deadline=None)
@given(
    v1=speeds, v2=speeds, last=st.floats(-1.0, 1.0),
    u=st.tuples(accelerations, accelerations, yaw_rates),
)  # fmt: skip
def test_the_applied_demand_is_within_every_limit_or_the_law_scaled_along_its_direction(
    v1, v2, last, u
):
    limiter = DemandLimiter(LIMITS)
    limiter.reset(last)
    hold = (v2 * last, -v1 * last, last)
    rows = limiter.rows(v1, v2)
    if not within(rows, hold):
        return  # the robot is beyond a limit already (not reached from rest)
    applied = limiter.step(v1, v2, u)
    assert within(rows, applied)
    want, got = body_acceleration(v1, v2, u), body_acceleration(v1, v2, applied)
    if limiter.limited == 0:  # at most the yaw rate's change scaled: the position's is the law's
        assert got == pytest.approx(want, abs=1e-9)
        between = (applied[2] - last) * (u[2] - last)
        assert between >= -1e-12 and abs(applied[2] - last) <= abs(u[2] - last) + 1e-12
    else:  # the whole demand scaled by one factor in [0, 1]: the direction kept
        scale = limiter.scale
        assert 0.0 <= scale < 1.0
        assert got == pytest.approx((scale * want[0], scale * want[1]), abs=1e-9)
        assert applied[2] - last == pytest.approx(scale * (u[2] - last), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(v1=speeds, v2=speeds, u=st.tuples(accelerations, accelerations, yaw_rates))
def test_a_demand_within_the_limits_passes_unchanged(v1, v2, u):
    limiter = DemandLimiter(LIMITS)
    limiter.reset(u[2])  # no change of the yaw rate
    small = (0.01 * u[0], 0.01 * u[1], u[2] * 0.01)
    limiter.reset(small[2])
    if within(limiter.rows(v1, v2), small):
        assert limiter.step(v1, v2, small) == small
        assert limiter.shaped == limiter.limited == 0


def test_a_step_of_the_yaw_rate_becomes_a_monotone_ramp_that_reaches_it():
    limiter = DemandLimiter(LIMITS)
    rates = []
    for _ in range(200):
        rates.append(limiter.step(0.5, 0.0, (0.0, -0.5 * 1.5, 1.5))[2])
    assert all(b >= a for a, b in itertools.pairwise(rates))
    assert rates[0] < 1.5 and rates[-1] == pytest.approx(1.5)
    # each period's wheel command moves by no more than the ramp's share gives
    r, k = LIMITS.geometry.wheel_radius, LIMITS.geometry.k
    steps = [k * abs(b - a) / r for a, b in zip([0.0, *rates], rates, strict=False)]
    assert max(steps) <= min(LIMITS.ramp) * H * (1 + 1e-9)
    assert limiter.shaped > 0 and limiter.limited == 0


def test_no_limits_no_change():
    limiter = DemandLimiter(None)
    assert limiter.step(0.3, 0.1, (50.0, -50.0, 9.0)) == (50.0, -50.0, 9.0)


def test_the_grip_bound_is_mu_g_from_the_loads_and_scales_with_mu_not_the_mass():
    """Along x every wheel's roller carries sqrt(2) m a / 4 of a body acceleration a: the grip
    gives a = margin mu g / sqrt(2); the worst direction (diagonal) another sqrt(2) less."""
    margin = SCENARIO.limits.grip_margin

    def grip_bound(**plant):
        data = scenario_data(plant=plant, drive={"current_limit": 1000.0, "vel_ramp_rate": 1e4})
        data["controller"]["ramp_rate"] = None
        return RobotLimits.of(config.validate(data)).acceleration()

    for mu in (0.3, 0.7):
        want = margin * mu * GRAVITY / 2.0
        assert grip_bound(friction_coefficient=mu) == pytest.approx(want, rel=1e-9)
        assert grip_bound(friction_coefficient=mu, mass=65.0) == pytest.approx(want, rel=1e-9)


def test_the_current_bound_falls_with_the_payload():
    light = RobotLimits.of(config.validate(scenario_data(drive={"current_limit": 6.0})))
    heavy = RobotLimits.of(
        config.validate(scenario_data(drive={"current_limit": 6.0}, plant={"mass": 65.0}))
    )
    assert heavy.acceleration() < light.acceleration()
    drive = SCENARIO.drive
    gear = SCENARIO.robot.gear_ratio
    stall = SCENARIO.limits.current_margin * gear * drive.torque_constant * 6.0
    assert heavy.torque[0] == pytest.approx(stall)


def test_the_ramp_bound_is_the_drives_ramp_at_the_rim():
    ramp = SCENARIO.controller.ramp_rate * 2 * math.pi / SCENARIO.robot.gear_ratio
    assert LIMITS.ramp[0] == pytest.approx(RAMP_SHARE * ramp)
