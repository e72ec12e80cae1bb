"""The generic derivation against the closed form, and its assumption checks."""

import math

import numpy as np
import pytest
import sympy as sp

from mecanum_hil.controller.generic import SymbolicSystem, compile_system, derive
from mecanum_hil.controller.models import MecanumModel, mecanum_point, mecanum_symbolic
from mecanum_hil.mecanum.errors import InvalidSigmaError, ModelError, SingularityError


@pytest.fixture(scope="module")
def generic():
    return compile_system(mecanum_symbolic(), mecanum_point())


@pytest.fixture(scope="module")
def generic_drag():
    return compile_system(mecanum_symbolic(drag=True), mecanum_point())


def random_states(count, seed=7):
    rng = np.random.default_rng(seed)
    states = rng.uniform([-10, -10, -math.pi, -3, -3], [10, 10, math.pi, 3, 3], size=(count, 5))
    states[:, 3] = np.where(np.abs(states[:, 3]) < 0.1, 0.5, states[:, 3])
    return states.tolist()


def test_relative_degrees_match_the_paper():
    derivation = derive(mecanum_symbolic(), mecanum_point())
    assert derivation.relative_degree == (2, 2, 1)
    assert derivation.relative_degree_bar == (2, 2, 1)


def test_closed_form_equals_generic_derivation(generic):
    closed = MecanumModel()
    rng = np.random.default_rng(3)
    for x in random_states(200):
        v = rng.normal(size=3).tolist()
        for sigma in (0, 1):
            assert (
                np.max(np.abs(generic.decoupling(x, sigma) - closed.decoupling(x, sigma))) <= 1e-12
            )
            assert np.max(np.abs(generic.drift(x, sigma))) == 0.0
            assert np.allclose(
                generic.invert(x, sigma, v),
                closed.invert(x, sigma, v),
                rtol=0,
                atol=1e-12 * max(1, 1 / abs(x[3])),
            )
        assert np.allclose(generic.output_derivatives(x), closed.output_derivatives(x), atol=1e-12)


def test_drag_model_has_nonzero_drift_and_matches(generic_drag):
    closed = MecanumModel(drag=(0.4, 0.7))
    rng = np.random.default_rng(4)
    for x in random_states(100, seed=5):
        v = rng.normal(size=3).tolist()
        for sigma in (0, 1):
            b_generic = generic_drag.drift(x, sigma)
            assert np.max(np.abs(b_generic - closed.drift(x, sigma))) <= 1e-12
            assert np.allclose(
                generic_drag.invert(x, sigma, v), closed.invert(x, sigma, v), atol=1e-10
            )
        assert np.allclose(
            generic_drag.dynamics(0, x, [0.1, 0.2, 0.3]),
            closed.dynamics(0, x, [0.1, 0.2, 0.3]),
            atol=1e-12,
        )
    x = [0.0, 0.0, 0.2, 1.0, 0.5]
    assert np.linalg.norm(closed.drift(x, 0)) > 0.1


def test_decoupling_determinant_follows_lemma_1(generic):
    for x in random_states(50):
        assert math.isclose(np.linalg.det(generic.decoupling(x, 1)), 1.0, abs_tol=1e-12)
        assert math.isclose(np.linalg.det(generic.decoupling(x, 0)), -x[3], abs_tol=1e-12)


def test_energy_saving_inverse_is_singular_at_zero_sagittal_speed(generic):
    with pytest.raises(SingularityError):
        generic.invert([0, 0, 0.3, 0.0, 0.2], 0, [0.1, 0.1, 0.0])
    with pytest.raises(SingularityError):
        MecanumModel().invert([0, 0, 0.3, 0.0, 0.2], 0, [0.1, 0.1, 0.0])


@pytest.mark.parametrize("sigma", [0.5, 2, -1, True, None])
def test_sigma_must_be_binary(generic, sigma):
    with pytest.raises(InvalidSigmaError):
        generic.decoupling([0, 0, 0, 1, 0], sigma)


def test_assumption_2_violation_is_rejected():
    base = mecanum_symbolic()
    battery = sp.Symbol("soc", real=True)
    system = SymbolicSystem(
        name="mecanum-with-battery",
        x1=base.x1,
        x2=[*base.x2, battery],
        u=base.u,
        f=base.f.col_join(sp.Matrix([0])),
        G=base.G.col_join(sp.zeros(1, 3)),
        h1=base.h1,
        h2=base.h2,
        h3=base.h3,
        output_names=base.output_names,
    )
    point = {**mecanum_point(), battery: 1.0}
    with pytest.raises(
        ModelError, match=r"Assumption 2 fails: .* sum to 5, but the state dimension n is 6"
    ):
        derive(system, point)


def test_assumption_1_violation_names_the_matrix():
    point = {**mecanum_point()}
    v1 = next(s for s in point if str(s) == "v1")
    point[v1] = 0.0
    with pytest.raises(ModelError, match=r"Assumption 1 fails: A_bar\(x\)"):
        derive(mecanum_symbolic(), point)


def test_outputs_must_depend_on_their_part_of_the_state():
    base = mecanum_symbolic()
    v2 = base.x2[0]
    system = SymbolicSystem(
        name="bad", x1=base.x1, x2=base.x2, u=base.u, f=base.f, G=base.G,
        h1=[base.h1[0], base.h1[1] + v2], h2=base.h2, h3=base.h3, output_names=base.output_names,
    )  # fmt: skip
    with pytest.raises(ModelError, match=r"y1 = h1\(x1\) must not depend on v2"):
        derive(system, mecanum_point())


def test_output_without_relative_degree_is_rejected():
    base = mecanum_symbolic()
    system = SymbolicSystem(
        name="blind", x1=base.x1, x2=base.x2, u=base.u, f=base.f, G=base.G,
        h1=base.h1, h2=[sp.Integer(0)], h3=base.h3, output_names=base.output_names,
    )  # fmt: skip
    with pytest.raises(ModelError, match="output theta has no relative degree"):
        derive(system, mecanum_point())
