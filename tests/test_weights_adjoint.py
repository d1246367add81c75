"""The kernel weights' adjoint (issue 22): ``ClosedLoop.weights_adjoint`` gives plain autodiff's
gradient (exact, taps and soe kernels) by a probe and one FFT correlation, without storing the
history per step."""

import contextlib
import io
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.ad_checkpoint import print_saved_residuals

import fpic_jax as fj
from fpic_jax._adjoint import correlate_history


def test_correlation_is_the_literal_sum_with_the_first_sample_padding():
    rng = np.random.default_rng(0)
    g, x = rng.normal(size=(37, 3)), rng.normal(size=(37, 3))
    h = 11
    ref = [sum(g[t] @ x[max(t - ell, 0)] for t in range(37)) for ell in range(h)]
    np.testing.assert_allclose(correlate_history(jnp.asarray(g), jnp.asarray(x), h), ref,
                               rtol=1e-13, atol=1e-13)


def _loss(loop, params, kernel):
    """mean(e²) of (Λ, p, λ_a) (exact) or (Λ, λ_a, the logits) (taps)."""
    def loss(g):
        if kernel == "taps":
            c = params.control._replace(Lambda=g[0], lambda_a=g[1])
            p = params._replace(control=c, kernel=fj.TapsParams(g[2:]))
        else:
            p = params._replace(control=params.control._replace(Lambda=g[0], p=g[1],
                                                                lambda_a=g[2]))
        return jnp.mean(fj.rollout(loop, p).trajectory.e ** 2)

    c = params.control
    g0 = (jnp.concatenate([jnp.array([c.Lambda, c.lambda_a]), params.kernel.logits])
          if kernel == "taps" else jnp.array([c.Lambda, c.p, c.lambda_a]))
    return loss, g0


def _rig(kernel, **kw):
    loop, params = fj.motor_scenario("wspd", T=0.3, H=24, kernel=kernel,
                                     **({"taps_M": 24} if kernel == "taps" else {}), **kw)
    return loop.replace(sensing=fj.SENSING["exact"]), params._replace(q0=params.q0 + 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["exact", "taps", "soe"])
def test_adjoint_gradient_equals_autodiff_and_finite_differences(kernel):
    loop, params = _rig(kernel, checkpoint=25)
    loss, g0 = _loss(loop, params, kernel)
    adj, _ = _loss(loop.replace(weights_adjoint=True), params, kernel)
    v_plain, g_plain = jax.jit(jax.value_and_grad(loss))(g0)
    v_adj, g_adj = jax.jit(jax.value_and_grad(adj))(g0)
    assert v_adj == v_plain  # the forward pass is unchanged
    np.testing.assert_allclose(g_adj, g_plain, rtol=1e-10, atol=1e-12 * np.abs(g_plain).max())
    assert np.all(np.isfinite(g_adj)) and np.any(g_adj != 0)
    f = jax.jit(loss)
    d = jnp.asarray(np.random.default_rng(1).normal(size=g0.shape)) * jnp.abs(g0).clip(0.1)
    fd = (f(g0 + 1e-6 * d) - f(g0 - 1e-6 * d)) / 2e-6
    np.testing.assert_allclose(g_adj @ d, fd, rtol=1e-5)
    # batched, as the tuner runs it
    batch = jnp.stack([g0, g0 * 1.1])
    np.testing.assert_allclose(jax.jit(jax.vmap(jax.grad(adj)))(batch)[1],
                               jax.jit(jax.grad(loss))(batch[1]), rtol=1e-10,
                               atol=1e-12 * np.abs(g_plain).max())


@pytest.mark.slow
def test_adjoint_keeps_truncation_and_cuts_only_the_final_ring():
    """With the gradient cut every 7 steps the adjoint still equals autodiff: cutting the ring
    of the sums' cotangents drops exactly the later steps' reads. A loss on the final state
    sees its plant part but not its ring (the adjoint's documented cut)."""
    loop, params = _rig("exact")
    loop = loop.replace(truncate=7)
    loss, g0 = _loss(loop, params, "exact")
    adj, _ = _loss(loop.replace(weights_adjoint=True), params, "exact")
    g_plain, g_adj = jax.jit(jax.grad(loss))(g0), jax.jit(jax.grad(adj))(g0)
    np.testing.assert_allclose(g_adj, g_plain, rtol=1e-10, atol=1e-12 * np.abs(g_plain).max())

    def on_state(loop):
        def f(g):
            c = params.control._replace(Lambda=g[0], p=g[1], lambda_a=g[2])
            s = fj.rollout(loop, params._replace(control=c)).state
            return jnp.sum(s.plant.q) + jnp.sum(s.block.hist.buf), jnp.sum(s.plant.q)
        return f

    adj_loop = loop.replace(truncate=0, weights_adjoint=True)
    (v_with, _), g_with = jax.value_and_grad(on_state(adj_loop), has_aux=True)(g0)
    g_plant = jax.grad(lambda g: on_state(adj_loop)(g)[1])(g0)
    g_true = jax.grad(lambda g: on_state(loop.replace(truncate=0))(g)[1])(g0)
    assert np.isfinite(v_with)
    np.testing.assert_array_equal(g_with, g_plant)
    np.testing.assert_allclose(g_plant, g_true, rtol=1e-10, atol=1e-12 * np.abs(g_true).max())


def _residual_bytes_per_step(H, adjoint, kernel="exact"):
    loop, params = _rig(kernel, h_max=H)
    loss, g0 = _loss(loop.replace(weights_adjoint=adjoint), params, "exact")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        print_saved_residuals(loss, g0)
    size = {"f64": 8, "f32": 4, "i32": 4, "i64": 8, "bool": 1}
    total = 0
    for kind, dims in re.findall(r"\b(f64|f32|i32|i64|bool)\[([0-9,]*)\]", out.getvalue()):
        shape = [int(s) for s in dims.split(",") if s]
        if shape[:1] == [loop.n_steps]:
            total += size[kind] * int(np.prod(shape))
    return total / loop.n_steps


def test_adjoint_reverse_pass_stores_per_step_memory_independent_of_H():
    with_adjoint = [_residual_bytes_per_step(H, True) for H in (40, 400)]
    assert with_adjoint[0] == with_adjoint[1]
    plain = [_residual_bytes_per_step(H, False) for H in (40, 400)]
    assert plain[1] - plain[0] >= (400 - 40) * 8  # plain autodiff saves the history per step
    assert with_adjoint[1] < plain[1] / 5
    # soe: plain autodiff saves the K sums per step; the adjoint saves neither them nor the ring
    soe = [_residual_bytes_per_step(H, True, "soe") for H in (40, 400)]
    assert soe[0] == soe[1] == with_adjoint[0]
    assert _residual_bytes_per_step(40, False, "soe") > 3 * soe[0]


def test_the_packed_carry_keeps_integers_exact_in_float32():
    """The rematerialised step's carry is one float row, its integers apart: a status step
    beyond float32's 2**24 survives the round trip, and the gradient is plain autodiff's."""
    from fpic_jax._loop import _pack

    loop, params = _rig("exact", dtype="float32")
    state = fj.initial_state(loop, params)._replace(status_step=jnp.int32(2**24 + 1))
    packed, unpack = _pack(state)
    assert packed[0].dtype == jnp.float32 and packed[1][-1].dtype == jnp.int32
    back = unpack(*packed)
    assert int(back.status_step) == 2**24 + 1
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(state),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    loss, g0 = _loss(loop, params, "exact")
    adj, _ = _loss(loop.replace(weights_adjoint=True), params, "exact")
    g0 = g0.astype(jnp.float32)
    np.testing.assert_allclose(jax.jit(jax.grad(adj))(g0), jax.jit(jax.grad(loss))(g0),
                               rtol=2e-3, atol=1e-4 * float(jnp.abs(jax.grad(loss)(g0)).max()))


def test_adjoint_refuses_what_it_cannot_do():
    loop, params = fj.motor_scenario("pid", T=0.02)
    with pytest.raises(ValueError, match="weighted sum"):
        loop.replace(weights_adjoint=True)
    loop, params = fj.motor_scenario("wspd", T=0.02)
    state = fj.initial_state(loop, params)
    with pytest.raises(ValueError, match="whole run from step 0"):
        fj.rollout(loop.replace(weights_adjoint=True), params, state=state, start=5)
