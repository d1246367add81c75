"""The public residuals (tuning.identification.residual_problem): what identify minimises, for
another solver. No scipy needed: ½‖r‖² at the fit's result is its cost, and the Jacobian is the
residuals' (central differences). The motor, a 4-s chirp, four segments."""

from __future__ import annotations

import numpy as np
import pytest

import tuning
from tuning.identification import residual_problem

DT = 4e-3


@pytest.fixture(scope="module")
def case():
    spec = tuning.motor_spec(load="1")
    P = spec.params
    truth = P._replace(J=P.J * 1.3, tau_c=P.tau_c * 1.5)
    t = np.arange(1000) * DT
    pwm = 150.0 * np.sin(2 * np.pi * (0.2 * t + 0.5 * t * t))  # a 4-s chirp, 0.2 -> 4.2 Hz
    return spec, tuning.simulate_log(spec, pwm, DT, params=truth)


def test_cost_at_the_fit_and_layout(case):
    spec, log = case
    result = tuning.identify([log], spec, segment=1.0)
    k = len(result.fitted)
    assert result.fitted == ("J", "omega0", "tau_c", "D_s")
    (states,) = result.segment_states
    assert states.shape == (4, 2)  # four segments of (q, q̇)
    # each segment starts where the encoder reads (within a few counts), in the log's order
    assert states[:, 0] == pytest.approx(log.q[[0, 250, 500, 750], 0], abs=0.02)

    res, z0, (lo, hi), jac = residual_problem([log], spec, fit=result.fitted, segment=1.0)
    assert z0.shape == lo.shape == hi.shape == (k + 8,)
    assert np.all(lo[:k] < z0[:k]) and np.all(z0[:k] < hi[:k])
    assert np.all(np.isinf(lo[k:])) and np.all(np.isinf(hi[k:]))
    assert z0[:k] == pytest.approx(np.log([getattr(spec.params, n) for n in result.fitted]))

    z = np.concatenate([np.log([result.values[n] for n in result.fitted]), states.ravel()])
    r = np.asarray(res(z))
    assert r.shape == (log.n_samples,)
    assert 0.5 * float(r @ r) == pytest.approx(result.fit["cost"], rel=1e-9)
    r0 = np.asarray(res(z0))  # the start is far worse than the fit
    assert 0.5 * float(r0 @ r0) > 100 * result.fit["cost"]


def test_jacobian_matches_finite_differences(case):
    spec, log = case
    res, z0, _, jac = residual_problem([log], spec, segment=1.0)
    k = z0.size - 8
    J = np.asarray(jac(z0))
    assert J.shape == (log.n_samples, z0.size)
    h = 1e-6
    fd = np.stack([(np.asarray(res(z0 + h * e)) - np.asarray(res(z0 - h * e))) / (2 * h)
                   for e in np.eye(z0.size)], axis=1)
    scale = np.max(np.abs(J), axis=0)
    assert np.all(scale > 0)
    np.testing.assert_allclose(fd / scale, J / scale, atol=1e-6)
    # each segment's state moves only its own rows (the block-diagonal structure)
    assert np.all(J[:250, k + 2:] == 0) and np.all(J[250:, k:k + 2] == 0)


def test_a_fit_compiles_its_residuals_and_jacobian_once_and_no_update_graph(case):
    # Cold starts (issue 22): the Levenberg-Marquardt updates and the standard errors share one
    # compiled residual graph and one Jacobian graph; an update is two small graphs of linear
    # algebra (no third copy of the simulation), and no host array is converted by a compiled
    # copy. Three segments: shapes no other test compiles, so the fit compiles afresh.
    from jax import monitoring

    spec, log = case
    compiled = []

    def listen(event, seconds, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(kw.get("fun_name"))

    monitoring.register_event_duration_secs_listener(listen)
    try:
        tuning.identify([log], spec, segment=4 / 3, max_steps=3)
    finally:
        monitoring.unregister_event_duration_listener(listen)
    assert {"jit(residuals)", "jit(jacobian)"} <= set(compiled), compiled  # compiled afresh
    allowed = {"jit(residuals)", "jit(jacobian)", "jit(start)", "jit(propose)", "jit(accept)",
               "jit(both)", "jit(<lambda>)"}
    assert set(compiled) <= allowed, compiled
    assert len(compiled) == len(set(compiled)), compiled  # each at most once
