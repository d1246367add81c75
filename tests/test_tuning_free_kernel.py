"""The free kernel (taps(M) logits) as a tuning family: the space, the smoothness regulariser,
reverse mode with checkpointing against forward mode, and the kernel staying a kernel."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
import tuning

M = 16


@pytest.fixture(scope="module")
def problem():
    s = tuning.motor_scenarios("wspd", "none", T=0.12, window=(0.04, 0.12), loads=("1",),
                               kernel="taps", taps_M=M, H=40)
    names = tuning.expand_joints(["Lambda", "taps@*"], 1, taps=M)
    space = tuning.param_space(names)
    obj = tuning.make_objective(space, [tuning.Task(s, {"mu_e": 1.0, "iae": 0.5})],
                                regularization={"taps_roughness": 0.01})
    return s, obj


def test_taps_names_set_the_kernel_logits(problem):
    s, obj = problem
    knobs = obj.base_knobs[0]
    assert obj.space.taps == tuple(range(M)) and obj.space.size == M + 1
    v0 = obj.space.initial(knobs)
    np.testing.assert_allclose(v0[1:], np.asarray(fj.taps_logits(knobs.control.p,
                                                                 knobs.control.eps, M)))
    v = v0.copy()
    v[3] = 5.0
    new = obj.space.apply(knobs, jnp.asarray(v))
    assert float(new.kernel.logits[2]) == 5.0 and float(new.control.Lambda) == v0[0]
    with pytest.raises(ValueError, match="the free kernel has 16 taps"):
        tuning.make_objective(tuning.param_space(["taps@16"]), obj.tasks)
    with pytest.raises(ValueError, match="select the kernel with --set kernel=taps"):
        tuning.expand_joints(["taps@*"], 1)
    plain = tuning.motor_scenarios(T=0.12, window=(0.04, 0.12), loads=("none",))
    with pytest.raises(ValueError, match="kernel has none"):
        tuning.make_objective(tuning.param_space(["taps@0"]),
                              [tuning.Task(plain, {"mu_e": 1.0})])


@pytest.mark.slow
def test_regulariser_in_the_loss_and_the_residuals(problem):
    s, obj = problem
    v0 = obj.space.initial(obj.base_knobs[0])
    v = v0 + np.concatenate([[0.0], 0.3 * np.sin(np.arange(M))])
    loss, ev = obj.jit_evaluate_values(v)
    logits = jnp.asarray(v[1:])
    rough = float(fj.taps_roughness(logits, 40))
    agg = float(tuning.aggregate(ev.costs[0], "mean"))
    assert float(loss) == pytest.approx(agg + 0.01 * rough, rel=1e-10)
    u0, _ = obj.space.initial_u(v0)
    ro = obj.with_residual_scales(u0)
    r = np.asarray(jax.jit(ro.residuals)(jnp.asarray(obj.space.to_unconstrained(v))))
    assert 0.5 * np.sum(r[-(M - 2):] ** 2) == pytest.approx(0.01 * rough, rel=1e-10)
    with pytest.raises(ValueError, match="unknown regulariser"):
        tuning.make_objective(obj.space, obj.tasks, regularization={"smooth": 1.0})
    with pytest.raises(ValueError, match="tune its logits"):
        tuning.make_objective(tuning.param_space(["Lambda"]), obj.tasks,
                              regularization={"taps_roughness": 1.0})


@pytest.mark.slow
def test_reverse_mode_with_checkpointing_equals_forward_mode_on_16_taps(problem):
    s, obj = problem
    u0, _ = obj.space.initial_u(obj.space.initial(obj.base_knobs[0]))
    u = jnp.asarray(u0) + 0.05 * jnp.cos(jnp.arange(M + 1.0))
    chunked = tuning.with_checkpoint(obj, 25)  # 120 steps: 4 rematerialised chunks + a tail
    g_rev = np.asarray(jax.jit(jax.grad(chunked.value))(u))
    g_fwd = np.asarray(jax.jit(jax.jacfwd(obj.value))(u))
    np.testing.assert_allclose(g_rev, g_fwd, rtol=1e-8, atol=1e-12 * np.abs(g_fwd).max())
    # a gradient step leaves a kernel: positive taps summing to one over l < min(H, M)
    taps = np.asarray(fj.taps_from_logits(obj.space.to_values(u - 0.5 * g_rev)[1:], 40))
    assert np.all(taps > 0) and taps.sum() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.slow
def test_the_tuners_reverse_mode_goes_through_the_weights_adjoint(problem):
    """``tuning.Reverse()`` (adjoint "auto") differentiates through ``weights_adjoint``, with
    forward mode's gradient; ``adjoint=True`` on a loop without a weighted sum is refused."""
    s, obj = problem
    mode, adjoint = tuning.Reverse().resolve(obj)
    assert mode == "reverse"
    assert all(t.scenarios.loop.weights_adjoint for t in adjoint.tasks)
    assert not tuning.Reverse(adjoint=False).resolve(obj)[1].tasks[0].scenarios.loop.weights_adjoint
    u0, _ = obj.space.initial_u(obj.space.initial(obj.base_knobs[0]))
    u = jnp.asarray(u0) + 0.05 * jnp.cos(jnp.arange(M + 1.0))
    v_adj, g_adj = jax.jit(jax.value_and_grad(adjoint.value))(u)
    g_fwd = np.asarray(jax.jit(jax.jacfwd(obj.value))(u))
    assert float(v_adj) == float(jax.jit(obj.value)(u))
    np.testing.assert_allclose(g_adj, g_fwd, rtol=1e-8, atol=1e-12 * np.abs(g_fwd).max())
    pid = tuning.motor_scenarios("pid", "none", T=0.12, window=(0.04, 0.12), loads=("1",))
    pid_obj = tuning.make_objective(tuning.param_space(["Lambda"]),
                                    [tuning.Task(pid, {"mu_e": 1.0})])
    assert not tuning.Reverse().resolve(pid_obj)[1].tasks[0].scenarios.loop.weights_adjoint
    with pytest.raises(ValueError, match="weighted sum"):
        tuning.Reverse(adjoint=True).resolve(pid_obj)
    with pytest.raises(ValueError, match="adjoint must be"):
        tuning.Reverse(adjoint="yes")


def test_a_tuned_free_kernel_goes_in_the_gains_record(problem):

    s, obj = problem
    knobs = obj.space.apply(obj.base_knobs[0], jnp.asarray(obj.space.initial(obj.base_knobs[0])))
    kernel = tuning.kernel_record(obj.space, knobs)
    assert kernel["kind"] == "taps" and len(kernel["taps"]) == M  # M = 16 ≤ H = 40
    np.testing.assert_allclose(kernel["taps"], np.asarray(fj.taps_from_logits(
        knobs.kernel.logits, 40)), rtol=1e-12)
    record = fj.make_gains_record(controller="wspd", deformation="none", plant="dc-motor",
                                  dt=s.loop.dt, params=knobs.control, kernel=kernel,
                                  git_commit_sha=None)  # validates, raises otherwise
    assert record["kernel"]["taps"] == kernel["taps"]
    assert tuning.kernel_record(tuning.param_space(["Lambda"]), knobs) is None
