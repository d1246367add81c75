"""Levenberg–Marquardt with true-loss acceptance (tuning._lsq): analytic problems."""

import jax.numpy as jnp
import numpy as np
import pytest

import tuning


def rosenbrock(u):
    return jnp.stack([10.0 * (u[1] - u[0] ** 2), 1.0 - u[0]])


@pytest.mark.parametrize("jacobian", ["dense", "matrix-free"])
def test_converges_to_the_known_minimum(jacobian):
    state, infos = tuning.least_squares(rosenbrock, jnp.array([-1.2, 1.0]), steps=60,
                                        jacobian=jacobian)
    np.testing.assert_allclose(np.asarray(state.u), [1.0, 1.0], atol=1e-6)
    assert float(state.loss) < 1e-12
    losses = [float(i.loss) for i in infos if bool(i.accepted)]
    assert losses == sorted(losses, reverse=True)  # every accepted step lowers the loss


@pytest.mark.slow
def test_a_step_that_raises_the_true_loss_is_refused():
    # The least-squares model points at (1, 1), but the true loss fails (NaN) past x = 0.5 and
    # rises steeply past x = 0.3: the method must never take a step across either.
    def loss(u):
        ls = 0.5 * jnp.sum(rosenbrock(u) ** 2)
        return jnp.where(u[0] > 0.5, jnp.nan, ls + 1e3 * jnp.maximum(u[0] - 0.3, 0.0) ** 2)

    start = jnp.array([-1.2, 1.0])
    state, infos = tuning.least_squares(rosenbrock, start, loss=loss, steps=40)
    accepted = [bool(i.accepted) for i in infos]
    assert not all(accepted) and int(state.n_rejected) == accepted.count(False)
    assert float(state.u[0]) <= 0.5 and np.isfinite(float(state.loss))
    assert float(state.loss) < float(loss(start))
    for i in infos:  # a refused candidate was worse (or failed) than the state it left
        if not bool(i.accepted):
            assert not np.isfinite(float(i.loss)) or float(i.loss) >= float(state.loss)


@pytest.mark.slow
def test_damping_falls_on_good_steps_and_grows_on_refused_ones():
    lm = tuning.LMKernel(rosenbrock, loss=lambda u: jnp.asarray(jnp.nan))
    s0 = lm.init(jnp.array([-1.2, 1.0]))
    s1, info = lm.update(s0)
    assert not bool(info.accepted) and float(s1.nu) == 4.0
    s2, _ = lm.update(s1)
    assert float(s2.mu) == pytest.approx(float(s1.mu) * 4.0)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="residuals are not finite at the start"):
        tuning.least_squares(lambda u: jnp.array([jnp.nan, 1.0]), jnp.zeros(2), steps=2)
    with pytest.raises(ValueError, match="steps must be an integer ≥ 1"):
        tuning.least_squares(rosenbrock, jnp.zeros(2), steps=0)
    with pytest.raises(ValueError, match="jacobian must be one of"):
        tuning.LMKernel(rosenbrock, jacobian="exact")
    with pytest.raises(ValueError, match="max_step must be > 0"):
        tuning.LMKernel(rosenbrock, max_step=0.0)


def test_encoder_grid_phase_shifts_the_quantisation_only():
    import fpic_jax as fj

    res = 0.01
    q = jnp.linspace(-0.1, 0.1, 201)
    np.testing.assert_array_equal(np.asarray(fj.quantise(q, res)),
                                  np.asarray(jnp.round(q / res) * res))  # phase 0: as before
    for phase in (-0.5, -0.2, 0.3, 0.49):
        read = np.asarray(fj.quantise(q, res, phase))
        assert np.all(np.abs(read - np.asarray(q)) <= 0.5 * res + 1e-15)
        assert not np.array_equal(read, np.asarray(fj.quantise(q, res)))
    s = tuning.motor_scenarios(loads=("1",), T=0.2, dither_draws=4)
    np.testing.assert_allclose(np.asarray(s.params.sensing.dither), [-0.375, -0.125, 0.125, 0.375])
    assert s.labels[0] == "load 1 / dither 1"
    loop, params = fj.motor_scenario(T=0.2, dither=0.7)
    with pytest.raises(ValueError, match=r"dither .* must be in \[-0.5, 0.5\)"):
        fj.validate(loop, params)
    with pytest.raises(ValueError, match="dither_draws must be an integer"):
        tuning.motor_scenarios(T=0.2, dither_draws=-1)


def test_multistart_runs_the_solver_from_the_best_finite_start():
    space = tuning.param_space(["Lambda", "lam"])
    target = np.array([3.0, -1.0])
    calls = []

    def batch(U):
        calls.append(np.array(U))
        f = np.sum((np.asarray(U) - target) ** 2, axis=1)
        return np.where(np.asarray(U)[:, 0] > 4.0, np.nan, f)  # a failing region

    v0 = np.asarray(space.to_values(np.zeros(2)))
    solver = tuning.MultiStart(tuning.RandomSearch(popsize=2), starts=6)
    r = tuning.minimise(tuning.HostProblem(batch, space, v0), solver, budget=tuning.Budget(1),
                        seed=2, progress=False)
    ranked = calls[0]  # the start and 5 uniform points, in one batch
    assert ranked.shape == (6, 2) and np.array_equal(ranked[0], np.zeros(2))
    f = np.where(ranked[:, 0] > 4.0, np.inf, np.sum((ranked - target) ** 2, axis=1))
    # the inner solver's first batch holds its start: the best finite one of the six
    np.testing.assert_array_equal(calls[1][0], ranked[int(np.argmin(f))])
    assert r.initial_loss == float(np.sum(target**2))  # the loss at the start, not the best
    assert r.loss == min(float(np.min(f)), float(np.nanmin(batch(calls[1]))))
    failing = tuning.HostProblem(lambda U: np.full(len(U), np.nan), space, v0)
    r = tuning.minimise(failing, solver, budget=tuning.Budget(1), progress=False)
    assert np.array_equal(r.u, np.zeros(2)) and r.stats["failed"] == 6 + 2  # kept the start
    with pytest.raises(ValueError, match=r"runs must be an integer in \[1, starts=6\]"):
        tuning.MultiStart(tuning.CMAES(), starts=6, runs=7)


def test_composed_updates_are_the_kernels_update_bit_for_bit():
    # composed_lm (the residuals and Jacobian compiled once, the step's algebra in two small
    # graphs) takes the kernel's steps exactly: same points, losses, damping, refusals.
    import jax

    from tuning.solvers._lsq_problem import composed_lm

    res = jax.jit(rosenbrock)
    jac = jax.jit(jax.jacfwd(rosenbrock))
    options = dict(mu0=1e-3, max_step=2.0, min_step=1e-10)
    kernel = tuning.LMKernel(res, jac=jac, **options)
    init, update = composed_lm(res, jac, tuple(sorted(options.items())))
    whole = jax.jit(kernel.update)
    a = b = init(np.array([-1.2, 1.0]))
    refused = 0
    for _ in range(30):
        a, ia = whole(a)
        b, ib = update(b)
        for x, y in zip((*a, *ia), (*b, *ib), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        refused += not bool(ib.accepted)
    assert float(b.loss) < 1e-20 and refused > 0  # both kinds of step were compared
