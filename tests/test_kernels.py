"""Kernels of the weighted sums (issue 12): exact (default, unchanged), soe(K), taps(M).

Short horizons, one compile per case family (p and H vary inside one vmapped compile)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.ad_checkpoint import print_saved_residuals

import fpic_jax as fj
from fpic_jax._kinematic import WSPDState
from fpic_jax._memory import kernel_residual_bytes
from fpic_jax._weights import (
    forgetting_weights,
    fractional_weights,
    ring_init,
    ring_push,
    ring_weighted_sum,
    ring_weights,
)
from fpic_jax.command_line import parse_sets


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


@pytest.mark.slow
def test_exact_is_the_default_and_bit_identical_to_the_ring_buffer():
    loop, params = fj.motor_scenario(T=0.6, H=40)
    assert fj.block_kernel(loop.block) == fj.Exact() and params.kernel == ()
    new = fj.rollout(loop, params)
    old = fj.rollout(loop.replace(block=LegacyWSPD()), params)
    np.testing.assert_array_equal(new.trajectory.e, old.trajectory.e)
    np.testing.assert_array_equal(new.trajectory.qdd_des, old.trajectory.qdd_des)


def _literal(c, xs):
    """Σ_ℓ c_ℓ x_{i−ℓ} for every i, samples before 0 = x_0, literally."""
    N = xs.shape[0]
    idx = np.maximum(np.arange(N)[:, None] - np.arange(len(c))[None, :], 0)
    return np.einsum("l,ilk->ik", c, xs[idx])


@pytest.mark.slow
def test_soe_kernel_equals_the_windowed_sum_for_p_0_to_4_and_the_fo_ctc():
    """The state recursion is the windowed sum, padding included, across laws, p and H."""
    rng = np.random.default_rng(1)
    h_max = 40
    xs = jnp.asarray(rng.normal(size=(130, 2)))
    cases = [(0.0, 40), (1.0, 20), (4.0, 13), (2.0, 1), (0.5, 39)]
    run = jax.jit(jax.vmap(lambda p, H: fj.weighted_sums(fj.Soe(56), fj.PowerLaw(p, 0.1, H), h_max,
                                                     xs)))
    out = run(jnp.array([c[0] for c in cases]), jnp.array([float(c[1]) for c in cases]))
    for (p, H), got in zip(cases, out, strict=True):
        ref = _literal(np.asarray(forgetting_weights(p, 0.1, H, h_max)), np.asarray(xs))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9, err_msg=f"p={p}, H={H}")
    alphas = jnp.array([0.0, 0.5, 0.8, 1.0])
    fo = jax.jit(jax.vmap(lambda a: fj.weighted_sums(fj.Soe(56), fj.FractionalLaw(a, 4e-3, 35.0),
                                                 h_max, xs)))(alphas)
    for a, got in zip(alphas, fo, strict=True):
        c = np.asarray(fractional_weights(float(a), 4e-3, 35, h_max))
        ref = _literal(c, np.asarray(xs))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * c.sum(), err_msg=f"alpha={a}")


def test_soe_order_follows_the_tolerance():
    assert fj.soe_order(1e-3) < fj.soe_order(1e-6) < fj.soe_order(1e-9)
    assert fj.make_kernel("soe") == fj.Soe(fj.soe_order(fj.SOE_TOL)) == fj.Soe()
    with pytest.raises(ValueError, match="soe_tol"):
        fj.soe_order(0.0)
    with pytest.raises(ValueError, match="exact"):
        fj.soe_order(1e-30)


def _batched(loop, params, ps, Hs):
    control = params.control._replace(p=jnp.asarray(ps), H=jnp.asarray(Hs, float))
    batch = params._replace(control=control)
    control_axes = type(params.control)(*[None] * len(params.control))._replace(p=0, H=0)
    axes = params._replace(control=control_axes,
                           **{f: None for f in params._fields if f != "control"})
    return jax.jit(jax.vmap(lambda b: fj.rollout(loop, b).trajectory.e, in_axes=(axes,)))(batch)


@pytest.mark.slow
def test_soe_closed_loop_within_1e_9_rad_of_exact_on_the_arm():
    """Table II arm (WSPD + rotation), p across 0–4 and H from 1 to h_max, one vmapped run."""
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.5, h_max=300)
    ps, Hs = [0.0, 1.0, 2.0, 4.0, 2.0], [300, 20, 200, 300, 1]
    e_exact = _batched(loop, params, ps, Hs)
    soe_loop, soe_params = fj.with_kernel_choice(loop, params, "soe")
    e_soe = _batched(soe_loop, soe_params, ps, Hs)
    assert np.all(np.isfinite(e_exact))
    assert np.abs(e_soe - e_exact).max() <= 1e-9


@pytest.mark.parametrize("controller", ["ws", "wspd", "foctc"])
@pytest.mark.slow
def test_soe_on_the_rig_within_1e_9_rad_of_exact(controller):
    """The rig (encoder, PWM deformation, H = 350), every block with a weighted sum."""
    loop, params = fj.motor_scenario(controller, T=0.6)
    soe_loop, soe_params = fj.with_kernel_choice(loop, params, "soe")
    e_soe = fj.rollout(soe_loop, soe_params).trajectory.e
    assert np.abs(e_soe - fj.rollout(loop, params).trajectory.e).max() <= 1e-9


def test_taps_positive_normalised_and_roughness():
    taps = fj.taps_from_logits(jnp.array([3.0, -1.0, 0.5, 7.0]), 3.0)
    np.testing.assert_allclose(taps.sum(), 1.0, rtol=1e-15)
    assert np.all(taps[:3] > 0) and taps[3] == 0.0
    assert float(fj.taps_roughness(jnp.arange(6.0) * -0.3)) == pytest.approx(0.0, abs=1e-24)
    bumpy = jnp.array([0.0, 1.0, 0.0, 1.0, 0.0])
    assert float(fj.taps_roughness(bumpy)) == pytest.approx(12.0)
    assert float(fj.taps_roughness(bumpy, H=3)) == pytest.approx(4.0)


def _loss(loop, params):
    def loss(g):
        c = params.control._replace(Lambda=g[0], p=g[1], eps=g[2])
        return jnp.mean(fj.rollout(loop, params._replace(control=c)).trajectory.e ** 2)

    return loss


def _smooth_rig(**kw):
    """The rig with exact sensing (no encoder quantisation: finite differences are smooth),
    started 0.05 rad off the trajectory."""
    loop, params = fj.motor_scenario(**kw)
    return loop.replace(sensing=fj.SENSING["exact"]), params._replace(q0=params.q0 + 0.05)


@pytest.mark.slow
def test_soe_gradients_reverse_forward_and_finite_differences():
    """grad w.r.t. Λ, p, ε through soe: reverse = forward mode, and = central differences."""
    loop, params = _smooth_rig(T=0.4, H=60, kernel="soe", soe_K=40)
    loss = _loss(loop, params)
    g0 = jnp.array([25.0, 1.5, 0.1])
    rev = jax.jit(jax.grad(loss))(g0)
    fwd = jax.jit(jax.jacfwd(loss))(g0)
    np.testing.assert_allclose(rev, fwd, rtol=1e-9)
    f = jax.jit(loss)
    for j in range(3):
        h = 1e-4 * float(g0[j])
        fd = (f(g0.at[j].add(h)) - f(g0.at[j].add(-h))) / (2 * h)
        np.testing.assert_allclose(rev[j], fd, rtol=1e-6, err_msg=f"gain {j}")
    assert np.all(rev != 0)


@pytest.mark.slow
def test_taps_paper_logits_are_exact_and_gradients_with_checkpointing_equal_forward_mode():
    """taps(16) with the paper's logits is the exact kernel (H = 16); its gradient w.r.t. the
    16 logits through a checkpointed scan equals forward mode and finite differences."""
    loop, params = _smooth_rig(T=0.3, H=16, kernel="taps", taps_M=16, checkpoint=25)
    exact_loop, exact_params = _smooth_rig(T=0.3, H=16, checkpoint=25)
    theta = params.kernel.logits
    assert theta.shape == (16,)
    np.testing.assert_allclose(theta, fj.taps_logits(params.control.p, params.control.eps, 16))

    def loss(logits):
        p = params._replace(kernel=fj.TapsParams(logits))
        return jnp.mean(fj.rollout(loop, p).trajectory.e ** 2)

    exact = jnp.mean(fj.rollout(exact_loop, exact_params).trajectory.e ** 2)
    np.testing.assert_allclose(jax.jit(loss)(theta), exact, rtol=1e-12)
    rev = jax.jit(jax.grad(loss))(theta)
    fwd = jax.jit(jax.jacfwd(loss))(theta)
    assert rev.shape == (16,) and np.all(np.isfinite(rev))
    np.testing.assert_allclose(rev, fwd, rtol=1e-9, atol=1e-14 * np.abs(rev).max())
    d = jnp.asarray(np.random.default_rng(2).normal(size=16))
    f = jax.jit(loss)
    fd = (f(theta + 1e-5 * d) - f(theta - 1e-5 * d)) / 2e-5
    np.testing.assert_allclose(rev @ d, fd, rtol=1e-5)


def _per_step_residual_bytes(kernel, H, T=0.2):
    """Bytes the reverse pass saves per step (``print_saved_residuals``: arrays stacked over
    the N steps of the scan)."""
    import contextlib
    import io
    import re

    loop, params = _smooth_rig(T=T, H=H, kernel=kernel)
    N = loop.n_steps
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        print_saved_residuals(_loss(loop, params), jnp.array([25.0, 1.0, 0.1]))
    size = {"f64": 8, "f32": 4, "i32": 4, "bool": 1}
    total = 0
    for kind, dims in re.findall(r"\b(f64|f32|i32|bool)\[([0-9,]*)\]", out.getvalue()):
        shape = [int(d) for d in dims.split(",") if d]
        if shape[:1] == [N]:
            total += size[kind] * int(np.prod(shape))
    return total / N


@pytest.mark.slow
def test_soe_reverse_pass_stores_O_K_per_step_not_the_history():
    soe50, soe400 = _per_step_residual_bytes("soe", 50), _per_step_residual_bytes("soe", 400)
    exact50, exact400 = (_per_step_residual_bytes("exact", H) for H in (50, 400))
    assert soe400 == soe50  # independent of H
    assert exact400 - exact50 >= (400 - 50) * 2 * 8  # exact saves the (H, 2n) window per step
    assert soe400 < exact400
    # the memory estimator knows it: the kernel's residuals per step
    bytes_of = {(k, H): kernel_residual_bytes(_smooth_rig(T=0.2, H=H, kernel=k)[0])
                for k in ("soe", "exact") for H in (50, 400)}
    assert bytes_of["soe", 400] == bytes_of["soe", 50] == 2 * fj.soe_order() * 2 * 8
    growth = bytes_of["exact", 400] - bytes_of["exact", 50]
    assert exact400 - exact50 == pytest.approx(growth, rel=0.01)


def test_kernel_choice_errors_are_loud():
    with pytest.raises(ValueError, match="soe_K"):
        fj.Soe(3)
    with pytest.raises(ValueError, match="taps_M"):
        fj.Taps(0)
    with pytest.raises(ValueError, match="kernel must be one of"):
        fj.make_kernel("fft")
    with pytest.raises(ValueError, match="no weighted sum"):
        fj.motor_scenario("pid", kernel="soe")
    with pytest.raises(ValueError, match="kernel=soe only"):
        fj.make_kernel("exact", soe_K=8)
    loop, params = fj.motor_scenario(T=0.1, H=20, kernel="taps", taps_M=20)
    with pytest.raises(ValueError, match=r"shape \(20,\)"):
        fj.simulate(loop, params._replace(kernel=fj.TapsParams(jnp.zeros(5))))
    with pytest.raises(ValueError, match="TapsParams"):
        fj.simulate(loop, params._replace(kernel=()))
    with pytest.raises(ValueError, match="h_max"):
        fj.simulate(*fj.motor_scenario(T=0.1, H=20, kernel="taps", taps_M=40))


@pytest.mark.slow
def test_kernel_is_selected_from_the_registry_and_the_cli(tmp_path):
    from fpic_jax import cli

    assert fj.PARAMS["kernel"].choices == fj.KERNEL_NAMES
    assert parse_sets(["kernel=soe", "soe_K=24"], "dc-motor") == {"kernel": "soe",
                                                                    "soe_K": 24}
    with pytest.raises(ValueError, match="must be one of"):
        parse_sets(["kernel=fir"], "dc-motor")
    out = tmp_path / "m.json"
    rc = cli.main(["simulate", "--plant", "dc-motor", "--kernel", "soe", "--set", "soe_K=16",
                   "--set", "T=0.2", "--json", str(out)])
    assert rc in (0, None)
    import json

    assert json.loads(out.read_text())["config"]["kernel"] == "soe(16)"
