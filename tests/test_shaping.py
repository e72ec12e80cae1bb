"""The yaw rate's change bounded by the drives' ramp, the position's acceleration kept."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from controller.shaping import FLOOR, YawRateShaper
from mecanum.kinematics import Geometry, inverse

GEOMETRY = Geometry(wheel_radius=0.05, k=0.35)
H = 0.01
ROOM = 0.6  # [rad/s] a wheel's command may move in a period

speeds = st.floats(-1.5, 1.5)
accelerations = st.floats(-1.0, 1.0)
laws = st.lists(st.tuples(accelerations, accelerations, st.floats(-2.0, 2.0)), min_size=1,
                max_size=40)  # fmt: skip


def _position_acceleration(x: list[float], u: tuple[float, float, float]) -> tuple[float, float]:
    """(u1 - v2 u3, u2 + v1 u3): the body-frame acceleration of (x, y) (eq. c_un)."""
    return u[0] - x[4] * u[2], u[1] + x[3] * u[2]


@settings(max_examples=300, deadline=None)
@given(v1=speeds, v2=speeds, inputs=laws)
def test_the_position_keeps_the_laws_acceleration_and_no_wheel_outruns_the_ramp(
    v1: float, v2: float, inputs: list[tuple[float, float, float]]
) -> None:
    shaper = YawRateShaper(GEOMETRY, H, ROOM)
    x = [0.0, 0.0, 0.0, v1, v2]
    wheels = inverse(GEOMETRY, v1, v2, 0.0)
    for u in inputs:
        bound = shaper.step_bound()
        applied = shaper.step(x, u)
        asked, got = _position_acceleration(x, u), _position_acceleration(x, applied)
        assert math.isclose(asked[0], got[0], abs_tol=1e-9)
        assert math.isclose(asked[1], got[1], abs_tol=1e-9)
        command = inverse(GEOMETRY, x[3], x[4], applied[2])
        if bound > FLOOR * ROOM * GEOMETRY.wheel_radius / GEOMETRY.k + 1e-12:
            # Not at its floor: the room the last period's accelerations left was enough.
            assert max(abs(a - b) for a, b in zip(command, wheels, strict=True)) <= ROOM + 1e-9
        wheels = command
        x[3] += applied[0] * H
        x[4] += applied[1] * H


def test_a_step_of_the_yaw_rate_becomes_a_ramp_that_reaches_it():
    shaper = YawRateShaper(GEOMETRY, H, ROOM)
    x = [0.0, 0.0, 0.0, 1.2, 0.0]
    full = ROOM * GEOMETRY.wheel_radius / GEOMETRY.k  # nothing accelerated yet: all the room
    given_out = []
    for _ in range(100):
        law = (0.0, 0.0, -1.0)
        u = shaper.step(x, law)
        # While it ramps, u1 and u2 carry what the law's u3 would have.
        for asked, got in zip(_position_acceleration(x, law), _position_acceleration(x, u),
                              strict=True):  # fmt: skip
            assert math.isclose(asked, got, abs_tol=1e-12)
        x[4] += u[1] * H
        given_out.append(u[2])
    steps = [a - b for a, b in zip([0.0, *given_out], given_out, strict=False)]
    assert steps[0] == full and all(0.0 <= s <= full for s in steps)
    reached = given_out.index(-1.0)
    assert given_out[reached:] == [-1.0] * (100 - reached)
    assert math.ceil(1.0 / full) <= reached < 100 and shaper.shaped == reached


def test_drives_that_do_not_ramp_get_the_law_as_it_is():
    shaper = YawRateShaper(GEOMETRY, H, None)
    x = [0.0, 0.0, 0.0, 1.2, 0.0]
    assert shaper.step(x, (0.3, -0.2, 5.0)) == (0.3, -0.2, 5.0)
    assert shaper.shaped == 0
