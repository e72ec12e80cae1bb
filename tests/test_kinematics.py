import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mecanum_hil.mecanum.kinematics import (
    WHEELS,
    Geometry,
    Wheel,
    advance_pose,
    body_to_world,
    forward,
    inverse,
    wrap_angle,
)

GEOMETRY = Geometry(wheel_radius=0.05, k=0.35)
speeds = st.floats(-5.0, 5.0, allow_nan=False)


def test_wheel_order_is_fixed():
    assert [w.name for w in WHEELS] == ["FL", "FR", "RR", "RL"]
    assert Wheel.RR.key == "rr" and int(Wheel.RL) == 3


def test_inverse_matches_the_protocol_table():
    # vx = 1, vy = 0.5, w = 2: FL = (1 - 0.5 - 0.7) / 0.05 = -4, FR = 44, RR = 24, RL = 16.
    assert np.allclose(inverse(GEOMETRY, 1.0, 0.5, 2.0), (-4.0, 44.0, 24.0, 16.0))


def test_pure_sideways_motion_spins_diagonal_pairs_oppositely():
    fl, fr, rr, rl = inverse(GEOMETRY, 0.0, 1.0, 0.0)
    assert fl == rr == -20.0 and fr == rl == 20.0


@given(speeds, speeds, speeds)
def test_forward_inverts_inverse(vx, vy, w):
    assert np.allclose(forward(GEOMETRY, *inverse(GEOMETRY, vx, vy, w)), (vx, vy, w), atol=1e-9)


@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_angle_range_and_equivalence(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.isclose(math.cos(wrapped), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(wrapped), math.sin(angle), abs_tol=1e-9)


def test_wrap_angle_edges():
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == -math.pi / 2


def test_body_to_world_rotates_counter_clockwise():
    assert np.allclose(body_to_world(math.pi / 2, 1.0, 0.0), (0.0, 1.0), atol=1e-12)


twists = st.floats(-2.0, 2.0, allow_nan=False)


@given(twists, twists, st.floats(0.1, 2.0), st.floats(-math.pi, math.pi))
def test_advance_pose_follows_the_arc_of_a_constant_twist(vx, vy, w, theta0):
    """Steps of advance_pose against the closed-form arc of a constant body twist (eq. 4w)."""
    steps, duration = 1000, 1.0
    increments = [speed * duration / steps for speed in inverse(GEOMETRY, vx, vy, w)]
    pose = (0.3, -0.2, theta0)
    for _ in range(steps):
        pose = advance_pose(GEOMETRY, pose, *increments)
    theta = theta0 + w * duration
    sin_change, cos_change = math.sin(theta) - math.sin(theta0), math.cos(theta) - math.cos(theta0)
    x = 0.3 + (vx * sin_change + vy * cos_change) / w
    y = -0.2 + (-vx * cos_change + vy * sin_change) / w
    assert np.allclose(pose, (x, y, theta), atol=1e-6)
