"""The scanned closed loop: agreement with an independent NumPy implementation of SPEC, analytic
error dynamics, status reporting, and jit/vmap/grad behaviour."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax as fj
from bench.reference_numpy import simulate_puma_numpy

T_SHORT = 0.2
FIELDS = ("e", "Q", "qdd_des", "qdd_def", "qdd")


@pytest.mark.parametrize(
    "controller,deformation,ramp",
    [
        pytest.param("pid", "rotation", 0.0, marks=pytest.mark.slow),
        pytest.param("ws", "rotation", 0.0, marks=pytest.mark.slow),
        ("wspd", "rotation", 0.0),  # the paper's controller stays in the fast loop
        pytest.param("wspd", "none", 0.0, marks=pytest.mark.slow),
        pytest.param("foctc", "linear", 0.0, marks=pytest.mark.slow),
        ("wspd", "rotation", 120.0),
    ],
)
def test_matches_independent_numpy_implementation(controller, deformation, ramp):
    loop, params = fj.puma_scenario(controller, deformation, T=T_SHORT, ramp_steps=ramp)
    out = fj.simulate(loop, params).trajectory
    ref = simulate_puma_numpy(controller, deformation, T=T_SHORT, ramp_steps=ramp)
    np.testing.assert_allclose(out.t, ref["t"], atol=1e-15)
    for k in FIELDS:
        a, b = np.asarray(getattr(out, k)), ref[k]
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)), err_msg=k)
    np.testing.assert_allclose(out.angle, ref["angle"], atol=1e-12)
    np.testing.assert_allclose(out.e, out.q_nom - out.q, atol=1e-15)


def _double_integrator_loop(controller, T, dt, **control):
    """Unit mass, exact model, no deformation: q̈ = q̈^Des, nominal q^N ≡ 0, q(0) = 1."""
    plant = fj.LagrangianPlant(1, lambda P, q: jnp.eye(1), lambda P, q, qd: jnp.zeros(1), "unit")
    loop = fj.ClosedLoop(
        plant=plant,
        block=fj.BLOCKS[controller],
        deformation=fj.NoDeformation(),
        model=fj.InverseDynamics(plant),
        sensing=fj.ExactSensing(),
        reference=fj.CustomReference(1, lambda P, t: jnp.zeros(1) * t),
        dt=dt,
        n_steps=int(round(T / dt)),
        h_max=1,
    )
    params = fj.LoopParams(
        fj.ControlParams(H=1.0, **control),
        (),
        (),
        fj.SensingParams(),
        (),
        jnp.ones(1),
        jnp.zeros(1),
    )
    return loop, params


def test_wspd_H1_error_poles_are_minus_Lambda_and_minus_lambda():
    Lambda, lam, dt = 3.0, 10.0, 1e-4
    loop, params = _double_integrator_loop("wspd", 2.0, dt, Lambda=Lambda, lam=lam)
    e = np.asarray(fj.simulate(loop, params).trajectory.e[:, 0])
    # fit the two-term linear recurrence e_{i+1} = a1 e_i + a2 e_{i-1} the loop obeys
    X = np.stack([e[1:-1], e[:-2]], axis=1)
    a1, a2 = np.linalg.lstsq(X, e[2:], rcond=None)[0]
    z = np.roots([1.0, -a1, -a2])
    s = np.sort(np.log(z.real) / dt)
    np.testing.assert_allclose(s, [-lam, -Lambda], rtol=2e-3)
    # and the transient itself: e(t) = (λ e^{−Λt} − Λ e^{−λt})/(λ − Λ)·e0 with e0 = −1
    t = np.arange(e.size) * dt
    analytic = -(lam * np.exp(-Lambda * t) - Lambda * np.exp(-lam * t)) / (lam - Lambda)
    np.testing.assert_allclose(e, analytic, atol=3e-3)


def test_pid_error_has_triple_pole_at_minus_Lambda():
    Lambda, dt = 4.0, 1e-4
    loop, params = _double_integrator_loop("pid", 2.0, dt, Lambda=Lambda)
    e = np.asarray(fj.simulate(loop, params).trajectory.e[:, 0])
    t = np.arange(e.size) * dt
    # (Λ + d/dt)³ e_int = 0, e_int(0) = 0, e(0) = −1, ė(0) = 0  ⇒  e = −(1 − Λt + Λ²t²/2)... check:
    # e_int = (a t + b t²) e^{−Λt}; e(0) = a = −1; ė(0) = 2b − 2aΛ = 0 ⇒ b = −Λ
    e_int = (-t - Lambda * t**2) * np.exp(-Lambda * t)
    analytic = np.gradient(e_int, dt)
    np.testing.assert_allclose(e, analytic, atol=5e-3)


@pytest.mark.slow
def test_foctc_with_alpha_one_is_pid():
    loop_f, params = fj.puma_scenario("foctc", "rotation", T=T_SHORT, fo_alpha=1.0)
    loop_p, _ = fj.puma_scenario("pid", "rotation", T=T_SHORT)
    a = fj.simulate(loop_f, params).trajectory
    b = fj.simulate(loop_p, params).trajectory
    np.testing.assert_allclose(a.Q, b.Q, rtol=1e-12, atol=1e-9)


@pytest.mark.slow
def test_ws_without_deformation_diverges_and_is_reported_not_nan():
    loop, params = fj.puma_scenario("ws", "none", T=0.1)
    out = fj.simulate(loop, params, throw=False)
    assert int(out.status) & fj.Status.DIVERGED
    k = int(out.status_step)
    assert 0 < k < 50
    assert np.all(np.isfinite(out.trajectory.e[:k])) and np.all(np.isnan(out.trajectory.e[k:]))
    with pytest.raises(fj.SimulationError, match=r"DIVERGED.*max_error") as info:
        fj.simulate(loop, params)
    assert info.value.step == k and "t = " in str(info.value)


@pytest.mark.slow
def test_small_R_is_reported_as_R_exceeded():
    loop, params = fj.puma_scenario("ws", "rotation", T=0.1, R=1e4, qdd_max=1e3)
    out = fj.simulate(loop, params, throw=False)
    assert int(out.status) & fj.Status.R_EXCEEDED
    assert fj.describe(out.status).startswith("R_EXCEEDED")
    with pytest.raises(fj.SimulationError, match="increase R"):
        fj.simulate(loop, params)


@pytest.mark.slow
def test_vmap_batch_equals_single_runs_and_keeps_per_element_status():
    loop, base = fj.puma_scenario("ws", "rotation", T=0.1)
    sets = [
        fj.with_overrides(base, Lambda=L, R=R) for L, R in [(12.0, 1e6), (8.0, 1e6), (12.0, 1e4)]
    ]
    batch = fj.simulate_batch(loop, fj.stack_params(sets))
    assert batch.trajectory.e.shape == (3, loop.n_steps, 3)
    for b, p in enumerate(sets):
        single = fj.simulate(loop, p, throw=False)
        assert int(batch.status[b]) == int(single.status)
        # WS forces are ~1/δt² times the error: batched vs single dot products differ at 1e-12
        np.testing.assert_allclose(
            batch.trajectory.Q[b], single.trajectory.Q, rtol=1e-9, equal_nan=True
        )
    assert list(fj.is_error(batch.status)) == [False, False, True]


@pytest.mark.slow
def test_no_retrace_for_new_parameter_values():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.05)
    fj.simulate(loop, params)
    before = fj._simulate._rollout_jit._cache_size()
    for L in (5.0, 7.0, 9.0):
        fj.simulate(loop, fj.with_overrides(params, Lambda=L, lam=3 * L, p=L / 4, H=100.0))
    assert fj._simulate._rollout_jit._cache_size() == before


GAINS = ("Lambda", "lam", "p", "lambda_a")


def _tracking_loss(loop, params):
    def loss(g):
        p = params._replace(control=params.control._replace(**g))
        e = fj.rollout(loop, p).trajectory.e
        return jnp.mean(e**2) * 1e4

    return loss


@pytest.fixture(scope="module")
def grad_problem():
    """A short WSPD + rotation run and its reverse-mode gradient (compiled once per module)."""
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.08, H=20.0)
    g0 = {k: jnp.asarray(float(getattr(params.control, k))) for k in GAINS}
    rev = jax.jit(jax.grad(_tracking_loss(loop, params)))(g0)
    return loop, params, g0, rev


@pytest.mark.slow
def test_gradients_match_central_finite_differences(grad_problem):
    loop, params, g0, grad = grad_problem
    loss = jax.jit(_tracking_loss(loop, params))
    for k in GAINS:
        h = 1e-5 * float(g0[k])
        up = {**g0, k: g0[k] + h}
        dn = {**g0, k: g0[k] - h}
        fd = (loss(up) - loss(dn)) / (2 * h)
        np.testing.assert_allclose(grad[k], fd, rtol=1e-5, err_msg=k)
        assert abs(float(grad[k])) > 0


@pytest.mark.slow
def test_forward_reverse_and_checkpointed_gradients_agree(grad_problem):
    loop, params, g0, rev = grad_problem
    fwd = jax.jit(jax.jacfwd(_tracking_loss(loop, params)))(g0)
    # 80 steps in chunks of 30: two rematerialised chunks and a plain tail
    ckpt = jax.jit(jax.grad(_tracking_loss(loop.replace(checkpoint=30), params)))(g0)
    for k in GAINS:
        np.testing.assert_allclose(fwd[k], rev[k], rtol=1e-10, err_msg=k)
        np.testing.assert_allclose(ckpt[k], rev[k], rtol=1e-10, err_msg=k)


@pytest.mark.slow
def test_checkpointed_rollout_equals_plain():
    loop, params = fj.puma_scenario("pid", "rotation", T=0.123)
    a = fj.simulate(loop, params).trajectory
    b = fj.simulate(loop.replace(checkpoint=50), params).trajectory
    np.testing.assert_array_equal(a.e, b.e)


@pytest.mark.slow
def test_simulate_under_jit_grad_and_vmap():
    loop, params = fj.puma_scenario("pid", "none", T=0.05)

    def f(L):
        p = fj.with_overrides(params, Lambda=L)
        return jnp.sum(fj.simulate(loop, p, throw=False).trajectory.e ** 2)

    v = jax.jit(f)(12.0)
    np.testing.assert_allclose(v, f(12.0), rtol=1e-12)
    assert np.isfinite(jax.grad(f)(12.0))
    np.testing.assert_allclose(jax.vmap(f)(jnp.array([12.0, 10.0]))[0], v, rtol=1e-12)


@pytest.mark.slow
def test_noisy_sensing_is_reproducible_from_its_key():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.1, noise_sigma=1e-6, ramp_steps=120.0)
    assert loop.sensing.name == "noisy"
    with pytest.raises(ValueError, match="key"):
        fj.simulate(loop, params)
    a = fj.simulate(loop, params, jax.random.key(1)).trajectory
    b = fj.simulate(loop, params, jax.random.key(1)).trajectory
    c = fj.simulate(loop, params, jax.random.key(2)).trajectory
    np.testing.assert_array_equal(a.e_meas, b.e_meas)
    assert not np.allclose(a.e_meas, c.e_meas)
    assert np.all(np.isfinite(a.e))


@pytest.mark.parametrize("experiment", ["setpoints", "trajectory"])
@pytest.mark.slow
def test_motor_rig_runs_with_encoder_sensing(experiment):
    loop, params = fj.motor_scenario("wspd", "none", load="1", experiment=experiment, T=1.0)
    assert loop.substeps == 8 and loop.h_max == 350
    out = fj.simulate(loop, params)
    q = np.asarray(out.trajectory.q[:, 0])
    res = float(params.sensing.resolution)
    measured = np.asarray(out.trajectory.q_nom - out.trajectory.e_meas)[:, 0]
    np.testing.assert_allclose(measured / res, np.round(measured / res), atol=1e-6)
    assert abs(q[-1]) > 0.3  # it moved towards the first set-point / the trajectory


@pytest.mark.slow
def test_gradient_reaches_gains_through_the_encoder():
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=0.4)
    params = params._replace(q0=jnp.array([4 * jnp.pi]))  # start on the trajectory: no saturation

    def loss(L):
        p = fj.with_overrides(params, Lambda=L)
        return jnp.mean(fj.rollout(loop, p).trajectory.e ** 2)

    g = jax.grad(loss)(25.0)
    assert np.isfinite(g) and g != 0.0


@pytest.mark.slow
def test_float32_option_runs_in_single_precision():
    loop, params = fj.puma_scenario("pid", "none", T=0.1, dtype="float32")
    out = fj.simulate(loop, params)
    assert out.trajectory.e.dtype == jnp.float32
    ref = fj.simulate(loop.replace(dtype="float64"), params).trajectory.e
    np.testing.assert_allclose(out.trajectory.e, ref, atol=1e-5)


@pytest.mark.filterwarnings("ignore::fpic_jax.ThrowUnderJitWarning")  # tested on its own
def test_throw_under_jit_raises_through_host_callback():
    loop, params = fj.puma_scenario("ws", "none", T=0.05)
    with pytest.raises(Exception, match="DIVERGED"):
        jax.block_until_ready(jax.jit(lambda p: fj.simulate(loop, p).status)(params))


@pytest.mark.slow
def test_streaming_in_chunks_equals_one_rollout():
    """initial_state + step_inputs(start, length) + step, chunk by chunk, is the same run."""
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=0.4)
    full = fj.rollout(loop, params).trajectory
    aux = loop.block.prepare(params.control, loop.dt, loop.h_max)
    state, rows = fj.initial_state(loop, params), []
    for start in range(0, loop.n_steps, 25):
        xs = fj.step_inputs(loop, params, start=start, length=25)
        state, rec = jax.lax.scan(lambda c, x: fj.step(loop, params, aux, c, x), state, xs)
        rows.append(rec)
    records = jnp.concatenate(rows)[: loop.n_steps]
    streamed = fj.unpack_records(records, fj.step_inputs(loop, params), loop.n)
    for k in ("e", "Q", "qdd_def", "qd_meas", "qdd_meas"):
        np.testing.assert_allclose(getattr(streamed, k), getattr(full, k), rtol=1e-12, err_msg=k)


@pytest.mark.parametrize(
    "make,sensing",
    [
        (lambda: fj.puma_scenario("wspd", "rotation", T=0.06), "exact"),
        (lambda: fj.motor_scenario("wspd", "rotation", load="1", T=0.24), "encoder"),
        (lambda: fj.puma_scenario("ws", "none", T=0.06), "exact"),  # diverges part way
    ],
    ids=["arm", "motor", "arm-diverging"],
)
@pytest.mark.slow
def test_rollout_resumed_from_its_state_equals_one_rollout(make, sensing):
    """rollout(state=, start=) in chunks, jitted with a traced start (one compile for every
    chunk), gives one rollout's records, status and final state, bit for bit."""
    loop, params = make()
    assert loop.sensing.name == sensing
    c = loop.n_steps // 3
    chunk = loop.replace(n_steps=c)
    whole = jax.jit(fj.rollout, static_argnums=0)(loop.replace(n_steps=3 * c), params)
    resume = jax.jit(lambda p, state, start: fj.rollout(chunk, p, state=state, start=start))
    state, parts = fj.initial_state(chunk, params), []
    for start in (0, c, 2 * c):
        out = resume(params, state, jnp.int32(start))
        state = out.state
        parts.append(out.trajectory)
    assert resume._cache_size() == 1
    resumed = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)
    for k in fj.Trajectory._fields:
        np.testing.assert_array_equal(getattr(resumed, k), getattr(whole.trajectory, k), k)
    leaves = jax.tree_util.tree_leaves
    for a, b in zip(leaves(state), leaves(whole.state), strict=True):
        np.testing.assert_array_equal(a, b)
    assert (int(out.status), int(out.status_step)) == (int(whole.status), int(whole.status_step))
    # eagerly, two uneven pieces from the default initial state
    first = fj.rollout(chunk, params)
    rest = fj.rollout(loop.replace(n_steps=2 * c), params, state=first.state, start=c)
    eager = fj.rollout(loop.replace(n_steps=3 * c), params).trajectory
    for k in fj.Trajectory._fields:
        joined = np.concatenate([getattr(first.trajectory, k), getattr(rest.trajectory, k)])
        np.testing.assert_array_equal(joined, getattr(eager, k), k)


@pytest.mark.slow
def test_gradient_truncation_cuts_only_the_carried_derivative():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.12)
    K = 10
    cut = loop.replace(truncate=K)

    def e_of(lp, L):
        return fj.rollout(lp, fj.with_overrides(params, Lambda=L)).trajectory.e

    @functools.partial(jax.jit, static_argnums=0)
    def tangent(lp, L):  # (e, de/dΛ) by forward mode
        return jax.jvp(lambda x: e_of(lp, x), (L,), (1.0,))

    e0, t_exact = tangent(loop, 12.0)
    e1, t_cut = tangent(cut, 12.0)
    np.testing.assert_array_equal(e1, e0)  # values are unchanged
    # rows before the first cut see the exact derivative, later rows lose what crossed a cut
    np.testing.assert_allclose(t_cut[:K], t_exact[:K], rtol=1e-12, atol=0)
    late = slice(2 * K, None)
    assert not np.allclose(t_cut[late], t_exact[late], rtol=1e-3)
    # reverse mode through the same cuts agrees with forward mode
    g_rev = jax.jit(jax.grad(lambda x: jnp.sum(e_of(cut, x)[late] ** 2)))(12.0)
    np.testing.assert_allclose(g_rev, 2 * jnp.sum(e1[late] * t_cut[late]), rtol=1e-9)
    with pytest.raises(ValueError, match="truncate"):
        fj.simulate(loop.replace(truncate=-1), params)
