"""The public residuals (tuning.identification.residual_problem): what identify minimises, for
another solver. No scipy needed: ½‖r‖² at the fit's result is its cost, and the Jacobian is the
residuals' (central differences). A small pendulum, three segments."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
import tuning
from tuning.identification import residual_problem

DT = 1e-3


@pytest.fixture(scope="module")
def case():
    pendulum = fj.LagrangianPlant(
        n=1,
        mass_matrix=lambda P, q: jnp.reshape(P["m"] * P["l"] ** 2, (1, 1)),
        bias=lambda P, q, qd: P["m"] * P["g"] * P["l"] * jnp.sin(q) + P["c"] * qd,
        name="pendulum",
    )
    spec = tuning.PlantSpec(pendulum, {"m": 1.0, "l": 0.5, "c": 0.05, "g": 9.81},
                            name="pendulum", default_fit=("m", "l", "c"))
    t = np.arange(1500) * DT
    torque = 2.0 * np.sin(2 * np.pi * (0.5 * t + 0.5 * t * t))
    truth = {"m": 1.3, "l": 0.45, "c": 0.08, "g": 9.81}
    log = tuning.simulate_log(spec, torque, DT, params=truth, resolution=0, noise_sigma=1e-5)
    return spec, log


def test_cost_at_the_fit_and_layout(case):
    spec, log = case
    result = tuning.identify([log], spec, noise=1e-5, segment=0.5)
    assert result.fitted == ("m", "l", "c")
    (states,) = result.segment_states
    assert states.shape == (3, 2)  # three segments of (q, q̇)
    assert states[0] == pytest.approx([0.0, 0.0], abs=1e-3)  # the log starts at rest

    res, z0, (lo, hi), jac = residual_problem([log], spec, fit=result.fitted, noise=1e-5,
                                              segment=0.5)
    assert z0.shape == lo.shape == hi.shape == (3 + 6,)
    assert np.all(lo[:3] < z0[:3]) and np.all(z0[:3] < hi[:3])
    assert np.all(np.isinf(lo[3:])) and np.all(np.isinf(hi[3:]))
    assert z0[:3] == pytest.approx(np.log([1.0, 0.5, 0.05]))

    z = np.concatenate([np.log([result.values[n] for n in result.fitted]), states.ravel()])
    r = np.asarray(res(z))
    assert r.shape == (log.n_samples,)
    assert 0.5 * float(r @ r) == pytest.approx(result.fit["cost"], rel=1e-9)
    # the start is far worse than the fit
    r0 = np.asarray(res(z0))
    assert 0.5 * float(r0 @ r0) > 100 * result.fit["cost"]


def test_jacobian_matches_finite_differences(case):
    spec, log = case
    res, z0, _, jac = residual_problem([log], spec, noise=1e-5, segment=0.5)
    J = np.asarray(jac(z0))
    assert J.shape == (log.n_samples, z0.size)
    h = 1e-6
    fd = np.stack([(np.asarray(res(z0 + h * e)) - np.asarray(res(z0 - h * e))) / (2 * h)
                   for e in np.eye(z0.size)], axis=1)
    scale = np.max(np.abs(J), axis=0)
    assert np.all(scale > 0)
    np.testing.assert_allclose(fd / scale, J / scale, atol=1e-6)
    # each segment's state moves only its own rows (the block-diagonal structure)
    assert np.all(J[:500, 3 + 2:] == 0) and np.all(J[500:, 3:3 + 2] == 0)
