"""Kernels of the weighted sums (issue 12): exact (default, unchanged), soe(K), taps(M)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from fpic_jax._kinematic import WSPDState
from fpic_jax._weights import (
    forgetting_weights,
    ring_init,
    ring_push,
    ring_weighted_sum,
    ring_weights,
)


@dataclasses.dataclass(frozen=True)
class LegacyWSPD:
    """The WSPD block as it was before kernels (commit 1a27f5f), verbatim."""

    name: str = "wspd"

    def init(self, n, h_max, dtype):
        return WSPDState(ring_init(h_max, 2 * n, dtype))

    def prepare(self, params, dt, h_max):
        return ring_weights(forgetting_weights(params.p, params.eps, params.H, h_max))

    def step(self, params, w, state, inp, dt):
        n = inp.e.shape[0]
        hist = ring_push(state.hist, jnp.concatenate([inp.e, inp.ed]), inp.i, inp.first)
        sums = ring_weighted_sum(hist, w, inp.i)
        L, lam = params.Lambda, params.lam
        e_term = inp.e - L * dt * sums[:n]
        ed_term = inp.ed - L * dt * sums[n:]
        return WSPDState(hist), inp.qdd_nom + (lam + L) * ed_term + L * lam * e_term


def _history_sum(c, xs, i):
    """Σ_ℓ c_ℓ x_{i−ℓ}, samples before 0 = x_0, literally."""
    return sum(c[ell] * xs[max(i - ell, 0)] for ell in range(len(c)))


def test_exact_is_the_default_and_bit_identical_to_the_ring_buffer():
    loop, params = fj.motor_scenario(T=0.6, H=40)
    assert fj.block_kernel(loop.block) == fj.Exact() and params.kernel == ()
    new = fj.rollout(loop, params)
    old = fj.rollout(loop.replace(block=LegacyWSPD()), params)
    np.testing.assert_array_equal(new.trajectory.e, old.trajectory.e)
    np.testing.assert_array_equal(new.trajectory.qdd_des, old.trajectory.qdd_des)


@pytest.mark.parametrize("p, H", [(0.0, 7), (1.0, 20), (4.0, 13), (2.0, 1)])
def test_soe_kernel_matches_the_literal_windowed_sum(p, H):
    rng = np.random.default_rng(1)
    h_max, n, steps = 24, 2, 60
    xs = rng.normal(size=(steps, n))
    law = fj.PowerLaw(jnp.float64(p), 0.1, jnp.float64(H))
    kern = fj.Soe(56)
    aux = kern.prepare(law, h_max)
    c = np.asarray(forgetting_weights(p, 0.1, H, h_max))
    state = kern.init(h_max, n, jnp.float64)
    push = jax.jit(kern.push_sum)
    for i, x in enumerate(xs):
        state, out = push(aux, state, jnp.asarray(x), jnp.int32(i), i == 0)
        np.testing.assert_allclose(out, _history_sum(c, xs, i), rtol=0, atol=1e-9)


def test_taps_with_the_paper_logits_is_the_exact_kernel():
    loop, params = fj.puma_scenario(T=0.3, H=30, kernel="taps", taps_M=30)
    assert params.kernel.logits.shape == (30,)
    ref_loop, ref_params = fj.puma_scenario(T=0.3, H=30)
    e = fj.simulate(loop, params).trajectory.e
    np.testing.assert_allclose(e, fj.simulate(ref_loop, ref_params).trajectory.e, atol=1e-13)


@pytest.mark.parametrize("controller", ["ws", "wspd", "foctc"])
def test_soe_closed_loop_close_to_exact(controller):
    loop, params = fj.motor_scenario(controller, T=1.0, H=120)
    soe_loop, soe_params = fj.with_kernel_choice(loop, params, "soe")
    e_soe = fj.simulate(soe_loop, soe_params).trajectory.e
    assert np.abs(e_soe - fj.simulate(loop, params).trajectory.e).max() <= 1e-9


def test_kernel_choice_errors_are_loud():
    with pytest.raises(ValueError, match="soe_K"):
        fj.Soe(3)
    with pytest.raises(ValueError, match="taps_M"):
        fj.Taps(0)
    with pytest.raises(ValueError, match="kernel must be one of"):
        fj.make_kernel("fft")
    with pytest.raises(ValueError, match="no weighted sum"):
        fj.motor_scenario("pid", kernel="soe")
    loop, params = fj.motor_scenario(T=0.1, H=20, kernel="taps", taps_M=20)
    with pytest.raises(ValueError, match=r"shape \(20,\)"):
        fj.simulate(loop, params._replace(kernel=fj.TapsParams(jnp.zeros(5))))
    with pytest.raises(ValueError, match="h_max"):
        fj.simulate(*fj.motor_scenario(T=0.1, H=20, kernel="taps", taps_M=40))
