"""Randomised smoothing (tuning._smoothing): first/zeroth-order estimates and their blend on
quantised toy losses whose smoothed gradient is known."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tuning

DELTA = 0.1  # the toy's quantum (an encoder count)
TARGET = jnp.array([0.23, -0.41])


def _staircase(u, straight_through: bool):
    q = DELTA * jnp.round(u / DELTA)
    return u + jax.lax.stop_gradient(q - u) if straight_through else q


def _toy(straight_through: bool):
    """``u -> (loss, grad)``: a quadratic of the quantised parameters (piecewise constant in u;
    AD sees the straight-through slope, or 0 with a plain round)."""
    f = lambda u: jnp.sum((_staircase(u, straight_through) - TARGET) ** 2)  # noqa: E731
    return jax.value_and_grad(f), f


def _reference(f, u, sigma, n=400_000):
    """The σ-smoothed loss's gradient by a very large antithetic zeroth-order sample."""
    eps = jax.random.normal(jax.random.key(123), (n, u.shape[0]))
    lp = jax.vmap(f)(u + sigma * eps)
    lm = jax.vmap(f)(u - sigma * eps)
    return np.asarray(jnp.mean(((lp - lm) / (2 * sigma))[:, None] * eps, axis=0))


def _estimates(vg, u, sigma, samples, n=300):
    est = jax.jit(jax.vmap(lambda k: tuning.smoothed_gradient(vg, u, k, sigma=sigma,
                                                              samples=samples)))
    return est(jax.random.split(jax.random.key(0), n))


@pytest.mark.slow
def test_blended_estimate_matches_the_smoothed_gradient_on_a_quantised_loss():
    # encoder-like quantisation with a straight-through slope (what the sensing does): the
    # blend's mean equals a 400 000-sample zeroth-order estimate of the smoothed gradient
    vg, f = _toy(True)
    u, sigma = jnp.array([0.05, 0.12]), 0.15
    ref = _reference(f, u, sigma)
    out = _estimates(vg, u, sigma, 16)
    mean = np.asarray(jnp.mean(out.grad, axis=0))
    sem = np.asarray(jnp.std(out.grad, axis=0)) / np.sqrt(out.grad.shape[0])
    assert np.all(np.abs(mean - ref) < 4 * sem + 2e-3), (mean, ref, sem)
    assert float(jnp.median(out.weight)) > 0.5  # AD trusted: the lower-variance estimate
    assert float(jnp.median(out.cosine)) > 0.9
    # and the blend has less variance than the zeroth-order estimate alone
    assert float(jnp.mean(jnp.var(out.grad, axis=0))) < float(
        jnp.mean(jnp.var(out.zeroth_order, axis=0)))


@pytest.mark.slow
def test_bias_check_rejects_a_confidently_wrong_first_order_estimate():
    # a plain round: AD sees a flat staircase (gradient 0, variance 0) where the smoothed loss
    # slopes; inverse variance alone would trust it, the bias check must not
    vg, f = _toy(False)
    u, sigma = jnp.array([0.05, 0.12]), 0.15
    ref = _reference(f, u, sigma)
    out = _estimates(vg, u, sigma, 64)
    assert np.all(np.asarray(out.first_order) == 0.0)
    assert float(jnp.median(out.weight)) == 0.0
    mean = np.asarray(jnp.mean(out.grad, axis=0))
    assert np.linalg.norm(mean - ref) < 0.5 * np.linalg.norm(ref)  # far nearer than AD's 0


@pytest.mark.slow
def test_pure_blends_and_failed_points():
    vg, _ = _toy(True)
    u, key = jnp.array([0.05, 0.12]), jax.random.key(1)
    first = tuning.smoothed_gradient(vg, u, key, sigma=0.15, samples=4, blend="first")
    zero = tuning.smoothed_gradient(vg, u, key, sigma=0.15, samples=4, blend="zeroth")
    np.testing.assert_allclose(first.grad, first.first_order)
    np.testing.assert_allclose(zero.grad, zero.zeroth_order)
    # every point fails: an explicit NaN, never a silent zero step
    bad = tuning.smoothed_gradient(lambda x: (jnp.nan * x[0], x), u, key, samples=4)
    assert int(bad.n_finite) == 0 and not np.isfinite(float(bad.grad[0]))


@pytest.mark.parametrize("kw, match", [
    ({"sigma": 0.0}, "sigma must be a finite number > 0"),
    ({"samples": 1}, "samples must be an integer ≥ 2"),
    ({"blend": "mean"}, "blend must be one of"),
    ({"guard": 0.0}, "guard must be > 0"),
])
def test_bad_smoothing_options_are_refused(kw, match):
    vg, _ = _toy(True)
    with pytest.raises(ValueError, match=match):
        tuning.smoothed_gradient(vg, jnp.zeros(2), jax.random.key(0), **kw)
