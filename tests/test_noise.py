import math

import numpy as np
import pytest

from mecanum_hil.mecanum.noise import (
    OrnsteinUhlenbeck,
    SampledNoise,
    VelocityDisturbance,
    noise_process,
    stationary_std,
)


def measured_std(process, steps, burn_in):
    for _ in range(burn_in):
        process.step()
    return float(np.std(np.array([process.step() for _ in range(steps)])))


def test_stationary_standard_deviation_of_the_papers_noise():
    assert math.isclose(stationary_std(0.4, 0.1), 0.894427191, rel_tol=1e-9)
    # the fixed-step reading at 1 ms: q sqrt(h / (k (2 - k h))), about q sqrt(h / 2k)
    assert stationary_std(0.4, 0.1, "sampled", 0.001) == pytest.approx(0.0282850, rel=1e-5)


def test_exact_discretization_does_not_depend_on_the_step():
    q, k = 0.4, 2.0
    expected = stationary_std(q, k)
    for dt in (0.01, 0.5):
        process = OrnsteinUhlenbeck(q, k, dt, seed=11)
        measured = measured_std(process, steps=int(2000 / dt), burn_in=int(5 / (k * dt)))
        assert abs(measured - expected) / expected < 0.05, (dt, measured, expected)


@pytest.mark.parametrize("dt", [0.01, 0.05])
def test_sampled_reading_has_the_exact_discrete_stationary_std(dt):
    # k h = 0.5 at 50 ms: the exact discrete formula and q sqrt(h / 2k) differ by 15 %
    q, k = 0.4, 10.0
    expected = stationary_std(q, k, "sampled", dt)
    measured = measured_std(SampledNoise(q, k, dt, seed=4), steps=40_000, burn_in=500)
    assert abs(measured - expected) / expected < 0.02, (dt, measured, expected)
    if dt == 0.05:  # where the first-order formula misses the measured value
        approximate = q * math.sqrt(dt / (2 * k))
        assert abs(measured - approximate) / approximate > 0.1


def test_the_process_is_drawn_at_its_own_step_whatever_the_caller_rate():
    fine = noise_process("sampled", 0.4, 0.1, 0.001, seed=3)
    coarse = noise_process("sampled", 0.4, 0.1, 0.001, seed=3)
    at_fine = {}
    for k in range(1, 1001):
        at_fine[k] = fine.advance_to(k * 0.002).copy()
    for k in range(5, 1001, 5):  # a 10 ms caller sees the same realisation
        assert np.array_equal(coarse.advance_to(k * 0.002), at_fine[k])
    assert coarse.steps == 2000


def test_velocity_disturbance_integrates_the_noise_on_u1_u2():
    process = noise_process("continuous", 0.4, 0.1, 0.001, seed=8)
    twin = noise_process("continuous", 0.4, 0.1, 0.001, seed=8)
    disturbance = VelocityDisturbance(process)
    w = np.zeros(2)
    for _ in range(700):
        w += twin.value[:2] * 0.001  # held over each step, then the step
        twin.step()
    w1, w2, n3 = disturbance.advance(0.7)
    assert (w1, w2) == pytest.approx(tuple(w), rel=1e-9, abs=1e-12)
    assert n3 == twin.value[2]


def test_same_seed_same_samples_other_seed_other_samples():
    a = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=1).step() for _ in range(3)]
    b = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=1).step() for _ in range(3)]
    c = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=2).step() for _ in range(3)]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
