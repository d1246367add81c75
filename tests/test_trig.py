"""fpic_jax._trig: sin/cos as inline arithmetic, within 2 ulp of libm; ClosedLoop(trig="poly")."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax import _trig as poly_trig


def ulps(a, b):
    return np.abs(a - b) / np.spacing(np.abs(b))


def test_within_two_ulp_of_libm():
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-50.0, 50.0, 20001), rng.uniform(-1e4, 1e4, 20000),
                        np.linspace(-1e-3, 1e-3, 1001), [0.0, np.pi / 4, np.pi / 2, np.pi]])
    s, c = (np.asarray(v) for v in jax.jit(poly_trig.sincos)(jnp.asarray(x)))
    for got, want in ((s, np.sin(x)), (c, np.cos(x))):
        away = np.abs(want) >= 1e-8  # near a zero (x ≈ kπ/2): the reduction's absolute error
        assert ulps(got[away], want[away]).max() <= 2.0
        assert np.max(np.abs(got - want)[~away], initial=0.0) <= 1e-22
        assert np.mean(got == want) > 0.8  # most results are libm's bits


def test_the_loop_option_changes_only_the_last_bits_and_is_validated():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.05)
    roll = jax.jit(fj.rollout, static_argnums=0)
    e = np.asarray(roll(loop, params).trajectory.e)
    e_poly = np.asarray(roll(loop.replace(trig="poly"), params).trajectory.e)
    assert np.max(np.abs(e_poly - e)) <= 1e-12  # measured 4.4e-16 rad over 10 s
    with pytest.raises(ValueError, match="trig must be one of libm, poly"):
        loop.replace(trig="fast")


def test_default_traces_libm():
    text = str(jax.make_jaxpr(lambda x: poly_trig.sin(x))(1.0))
    assert "sin" in text and "round" not in text
    with poly_trig.using("poly"):
        assert "round" in str(jax.make_jaxpr(lambda x: poly_trig.sin(x))(1.0))
