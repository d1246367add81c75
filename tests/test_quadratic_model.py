"""The model step of CMA-ES (tuning.solvers._quadratic_model): the fit recovers a quadratic, the
trust-region minimiser is the constrained minimum, and a model step speeds CMA-ES up on a
smooth ill-conditioned bowl."""

import numpy as np
import pytest

import tuning
from tuning.solvers._quadratic_model import (
    Quadratic,
    fit_quadratic,
    model_candidate,
    n_coefficients,
    trust_region_minimum,
)

RNG = np.random.default_rng(7)


def _quadratic(k, definite=True):
    A = RNG.normal(size=(k, k))
    H = A @ A.T + 0.5 * np.eye(k) if definite else A + A.T
    return Quadratic(0.7, RNG.normal(size=k), H)


@pytest.mark.parametrize("full", [True, False])
def test_the_fit_recovers_a_quadratic_exactly(full):
    k = 5
    q = _quadratic(k)
    if not full:
        q = q._replace(H=np.diag(np.diag(q.H)))
    Z = RNG.normal(size=(n_coefficients(k, full) + 3, k))
    m = fit_quadratic(Z, q(Z), full)
    np.testing.assert_allclose(m.H, q.H, atol=1e-10)
    np.testing.assert_allclose(m.g, q.g, atol=1e-10)
    assert m.c == pytest.approx(q.c, abs=1e-10)


def test_the_fit_refuses_too_few_points():
    with pytest.raises(ValueError, match="needs ≥ 21 points"):
        fit_quadratic(np.zeros((20, 5)), np.zeros(20), True)


def _brute_minimum(q, radius, n=200_000):
    S = RNG.normal(size=(n, q.g.size))
    S *= radius * RNG.uniform(size=(n, 1)) ** (1 / q.g.size) / np.linalg.norm(S, axis=1)[:, None]
    return q(S).min()


@pytest.mark.parametrize("definite, radius", [(True, 10.0), (True, 0.3), (False, 1.0)])
def test_the_trust_region_minimiser_is_the_constrained_minimum(definite, radius):
    q = _quadratic(4, definite)
    z = trust_region_minimum(q, radius)
    assert np.linalg.norm(z) <= radius * (1 + 1e-9)
    assert q(z)[0] <= _brute_minimum(q, radius) + 1e-9
    if definite and radius == 10.0:  # the interior minimum: the gradient vanishes
        np.testing.assert_allclose(q.H @ z + q.g, 0.0, atol=1e-9)


def test_a_candidate_needs_enough_points_and_lies_inside_the_region():
    k = 3
    mean, sigma, B, D = np.zeros(k), 0.5, np.eye(k), np.array([1.0, 2.0, 0.5])
    assert model_candidate(np.zeros((4, k)), np.ones(4), mean, sigma, B, D) is None
    X = RNG.normal(size=(30, k))
    x = model_candidate(X, np.sum((X - 5.0) ** 2, axis=1), mean, sigma, B, D,
                        radius=2.0)
    z = (x - mean) @ B / D / sigma
    assert np.linalg.norm(z) == pytest.approx(2.0)  # the minimum (at 5) lies outside: a bound
    assert np.all(x > 0)  # towards it


def _ellipsoid(U):
    U = np.asarray(U)
    scale = 10.0 ** np.linspace(0, 2, U.shape[1])
    return 1e-3 + np.sum((scale * (U - 0.3)) ** 2, axis=1)


def test_a_model_step_speeds_cma_es_up_on_a_smooth_bowl():
    k = 4
    space = tuning.ParamSpace(tuple(f"x{i}" for i in range(k)), (-2.0,) * k, (2.0,) * k,
                              ("sigmoid",) * k)
    problem = tuning.HostProblem(lambda U: _ellipsoid(space.to_values(U)), space,
                                 np.full(k, -1.0))
    loss = {}
    for model in (False, True):
        solver = tuning.CMAES(popsize=8, model_step=model)
        loss[model] = np.median([tuning.minimise(problem, solver, budget=tuning.Budget(25),
                                                 seed=s, progress=False).loss
                                 for s in range(3)])
    assert loss[True] < 0.1 * loss[False], loss


def test_a_model_step_needs_the_cmaes_engine_with_a_full_covariance():
    with pytest.raises(ValueError, match="model_step needs engine='cmaes'"):
        tuning.CMAES(model_step=True, engine="pycma")
    with pytest.raises(ValueError, match="model_step needs"):
        tuning.CMAES(model_step=True, diagonal=True)
    with pytest.raises(ValueError, match="model_step must be True or False"):
        tuning.CMAES(model_step=1)
