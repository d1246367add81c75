"""The weighted sums' state in the layout that vectorises (issue 22): the exact and taps rings as
``(n, h_max)`` read as ``buf @ window``, the soe state as ``(n, K)``, against the old
``(h_max, n)`` / ``(K, n)`` layout.

Not every bit survives: XLA sums ``window @ buf`` over ℓ in order, one output lane per signal,
but ``buf @ window`` (the reduction over the contiguous axis, which is what vectorises) in
vector-lane partial sums, so a weighted sum may differ in its last bits (≤ ~1e-15 relative;
soe's ``s @ weights`` likewise). The trajectories of q and e came out bit-identical in every case
here (the integrator's rounding absorbs a last-bit change of q̈^Des); q̈^Des, Q, the loss and its
gradient agree to ≤ 1e-13 relative.

The old layout is the reference (``bench/legacy_layout.py``: kernels identical to the library's
but for their state's layout, the code of commit 2c306b6), plugged into the same loops.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from bench.legacy_layout import OldExact, OldSoe, OldTaps


def _pairs(kernel):
    """``(new, old)`` kernels of one name (the loops' defaults: soe at fj.soe_order())."""
    new = {"exact": fj.Exact(), "soe": fj.Soe(fj.soe_order()), "taps": fj.Taps(24)}[kernel]
    old = {"exact": OldExact(), "soe": OldSoe(fj.soe_order()), "taps": OldTaps(24)}[kernel]
    return new, old


@pytest.mark.parametrize("kernel", ["exact", "soe", "taps"])
def test_weighted_sums_new_layout_bit_identical_to_old(kernel):
    """``fj.weighted_sums`` of a random (N, 6) signal: equal in either layout to the last bits
    (summation order), and the state is laid out history innermost."""
    xs = jnp.asarray(np.random.default_rng(3).normal(size=(90, 6)))
    law = fj.PowerLaw(1.3, 0.1, 24.0)
    new, old = _pairs(kernel)
    taps = fj.TapsParams(law.logits(24)) if kernel == "taps" else ()
    run = jax.jit(lambda k, x: fj.weighted_sums(k, law, 40, x, taps), static_argnums=0)
    got, ref = run(new, xs), run(old, xs)
    np.testing.assert_allclose(got, ref, rtol=0, atol=4 * np.finfo(float).eps * np.abs(ref).max())
    state = new.init(40, 6, jnp.float64)
    if kernel == "soe":
        assert state.ring.buf.shape == (6, 41) and state.s.shape == (6, new.K)
    else:
        assert state.buf.shape == (6, 40 if kernel == "exact" else 24)


def _loops(plant, kernel):
    if plant == "puma":
        loop, params = fj.puma_scenario("wspd", "rotation", T=0.12, h_max=60, H=48)
    else:
        loop, params = fj.motor_scenario("wspd", T=0.12, H=48)
    new, old = _pairs(kernel)
    return [fj.with_kernel_choice(loop, params, k) for k in (new, old)]


def _value_and_grad(loop, params):
    """``((loss, trajectory), ∂loss/∂(Λ, p, λ_a))`` of the mean squared error, one compile."""
    def loss(g):
        c = params.control._replace(Lambda=g[0], p=g[1], lambda_a=g[2])
        traj = fj.rollout(loop, params._replace(control=c)).trajectory
        return jnp.mean(traj.e ** 2), traj

    c = params.control
    g0 = jnp.array([c.Lambda, c.p, c.lambda_a])
    return jax.jit(jax.value_and_grad(loss, has_aux=True))(g0)


@pytest.mark.slow
@pytest.mark.parametrize("plant,kernel", [("puma", "exact"), ("puma", "soe"),
                                          ("dc-motor", "exact"), ("dc-motor", "taps")])
def test_rollout_and_value_and_grad_bit_identical_to_the_old_layout(plant, kernel):
    """Closed loops (PUMA WSPD + rotation, the DC-motor rig) and value_and_grad in Λ, p, λ_a:
    the new layout gives the old layout's q and e bit for bit, and its q̈^Des, Q, loss and
    gradient to ≤ 1e-13 relative (summation order of the weighted sums)."""
    (new_loop, new_params), (old_loop, old_params) = _loops(plant, kernel)
    (loss_new, traj_new), grad_new = _value_and_grad(new_loop, new_params)
    (loss_old, traj_old), grad_old = _value_and_grad(old_loop, old_params)
    for f in ("q", "e"):
        np.testing.assert_array_equal(getattr(traj_new, f), getattr(traj_old, f), err_msg=f)
    for f in ("qdd_des", "Q"):
        ref = np.asarray(getattr(traj_old, f))
        np.testing.assert_allclose(getattr(traj_new, f), ref, rtol=1e-13,
                                   atol=1e-13 * np.abs(ref).max(), err_msg=f)
    np.testing.assert_allclose(loss_new, loss_old, rtol=1e-13)
    np.testing.assert_allclose(grad_new, grad_old, rtol=1e-13)
    assert np.all(np.isfinite(grad_new)) and np.any(grad_new != 0)
