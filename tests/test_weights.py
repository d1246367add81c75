import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fpic_jax import forgetting_weights, fractional_weights
from fpic_jax._weights import ring_init, ring_push, ring_weighted_sum, ring_weights


@pytest.mark.parametrize("p", [0.0, 1.0, 2.0, 7.5])
def test_weights_normalised_and_decreasing(p):
    C = np.asarray(forgetting_weights(p, 0.1, 50, 64))
    assert C.shape == (64,)
    np.testing.assert_allclose(C.sum(), 1.0, rtol=1e-14)
    assert np.all(C[50:] == 0.0)
    assert np.all(np.diff(C[:50]) <= 0.0)
    if p > 0:
        assert np.all(np.diff(C[:50]) < 0.0)


def test_weights_match_eq34_literally():
    dt, p, eps, H = 1e-3, 2.0, 0.1, 200
    w = ((eps + np.arange(H)) * dt) ** (-p)
    np.testing.assert_allclose(forgetting_weights(p, eps, H, H), w / w.sum(), rtol=1e-13)


@pytest.mark.slow
def test_mask_H_under_vmap_equals_separate_buffers():
    Hs = jnp.array([1.0, 5.0, 37.0])
    batched = jax.vmap(lambda H: forgetting_weights(2.0, 0.1, H, 40))(Hs)
    for row, H in zip(batched, [1, 5, 37], strict=True):
        np.testing.assert_allclose(row[:H], forgetting_weights(2.0, 0.1, H, H), rtol=1e-14)
        assert np.all(row[H:] == 0)


def test_weight_gradient_in_p_is_finite_and_matches_fd():
    f = lambda p: forgetting_weights(p, 0.1, 30, 30)[0]
    g = jax.grad(f)(1.5)
    fd = (f(1.5 + 1e-6) - f(1.5 - 1e-6)) / 2e-6
    assert np.isfinite(g)
    np.testing.assert_allclose(g, fd, rtol=1e-7)


def test_fractional_weights_alpha_one_is_derivative_and_alpha_zero_is_integral():
    c1 = np.asarray(fractional_weights(1.0, 1e-3, 10, 10))
    np.testing.assert_allclose(c1, np.eye(10)[0], atol=1e-15)
    c0 = np.asarray(fractional_weights(0.0, 1e-3, 10, 10))
    np.testing.assert_allclose(c0, np.full(10, 1e-3), rtol=1e-12)


def test_fractional_weights_closed_form():
    from math import gamma

    a, dt = 0.6, 2e-3
    ell = np.arange(8)
    ref = dt ** (1 - a) / gamma(2 - a) * ((ell + 1) ** (1 - a) - ell ** (1 - a))
    np.testing.assert_allclose(fractional_weights(a, dt, 8, 8), ref, rtol=1e-12)


@pytest.mark.slow
def test_ring_buffer_equals_literal_filled_history():
    rng = np.random.default_rng(0)
    h_max, n, steps = 7, 2, 20
    c = forgetting_weights(1.3, 0.1, 5, h_max)
    w = ring_weights(c)
    ring = ring_init(h_max, n, jnp.float64)
    xs = rng.normal(size=(steps, n))
    for i, x in enumerate(xs):
        ring = ring_push(ring, jnp.asarray(x), jnp.int32(i), i == 0)
        hist = np.array([xs[max(i - l, 0)] for l in range(h_max)])
        np.testing.assert_allclose(ring_weighted_sum(ring, w, jnp.int32(i)), c @ hist, rtol=1e-13)
