import math

import numpy as np

from mecanum.noise import OrnsteinUhlenbeck, stationary_std


def sample_std(q, k, dt, steps, seed):
    process = OrnsteinUhlenbeck(q, k, dt, seed, dim=3)
    process.value = np.random.default_rng(seed + 1).normal(0, stationary_std(q, k), 3)
    return np.std(np.array([process.step() for _ in range(steps)]))


def test_stationary_standard_deviation_of_the_papers_noise():
    assert math.isclose(stationary_std(0.4, 0.1), 0.894427191, rel_tol=1e-9)


def test_exact_discretization_does_not_depend_on_the_step():
    q, k = 0.4, 2.0
    expected = stationary_std(q, k)
    for dt in (0.01, 0.5):
        measured = sample_std(q, k, dt, steps=int(2000 / dt), seed=11)
        assert abs(measured - expected) / expected < 0.05, (dt, measured, expected)


def test_same_seed_same_samples_other_seed_other_samples():
    a = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=1).step() for _ in range(3)]
    b = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=1).step() for _ in range(3)]
    c = [OrnsteinUhlenbeck(0.4, 0.1, 0.01, seed=2).step() for _ in range(3)]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
