"""Objectives, aggregation, the gradient tuner and the black-box harness.

One short closed-loop problem (a 1-DoF pendulum with a 20 % model error, WSPD + rotation, 0.15 s,
two plants) is built once per module and shared (its compilation dominates); term surrogates are
checked on synthetic signals (no closed loop).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import fpic_jax as fj
import tuning
from tuning._terms import TermContext, TermOptions, run_view

# ---------------------------------------------------------------------------------------------
# synthetic signals


def _ctx(N=400, dt=1e-3, window=None, segments=(), **opts):
    t = np.arange(N) * dt
    mask = np.ones(N, bool) if window is None else (t >= window[0]) & (t <= window[1])
    return TermContext(dt, t, mask, segments, TermOptions(**opts))


def _traj(e=None, q=None, Q=None, N=400):
    z = jnp.zeros((N, 1))
    fields = dict.fromkeys(fj.Trajectory._fields, z)
    fields.update(t=jnp.arange(N) * 1e-3, angle=jnp.zeros(N))
    fields.update({k: v for k, v in (("q", q), ("e", e), ("Q", Q)) if v is not None})
    return fj.Trajectory(**fields)


def _step_response(a, N=400):
    """q(t) = level·(1 − exp(−t/τ)) + a·bump: a step to 1 rad with overshoot ≈ a."""
    t = jnp.arange(N) * 1e-3
    q = 1.0 - jnp.exp(-t / 0.02) + a * jnp.exp(-(((t - 0.1) / 0.02) ** 2))
    return q[:, None]


def test_soft_overshoot_bounds_true_overshoot():
    ctx = _ctx(segments=((0, 400, 1.0, 1.0),), overshoot_temp=1e-4)

    @jax.jit
    def f(a):
        tr = _traj(q=_step_response(a))
        return (tuning.true_metrics(tr, ctx)["overshoot_pct"], tuning.TERMS["overshoot"](tr, ctx),
                tuning.TERMS["overshoot_excess"](tr, ctx))

    for a in (0.0, 0.005, 0.03):
        exact, soft, excess = (float(x) for x in f(a))
        assert exact <= soft <= exact + 100 * 1e-4 * np.log(401) + 1e-9
        assert (excess == 0.0) if a == 0.0 else (a < 0.01 or excess > 1.0)


@pytest.mark.slow
def test_measured_overshoot_reads_the_quantised_position():
    ctx = _ctx(segments=((0, 400, 1.0, 1.0),))
    res = 0.01
    for a, true_pct, counts in ((0.012, 0.60, 1), (0.004, 0.0, 0), (0.032, 2.6, 3)):
        q = _step_response(a)
        q_meas = jnp.round(q / res) * res
        tr = _traj(q=q)._replace(q_nom=jnp.ones_like(q), e_meas=1.0 - q_meas)
        m = tuning.true_metrics(tr, ctx)
        if true_pct:
            assert float(m["overshoot_pct"]) == pytest.approx(true_pct, abs=0.05)
        assert float(m["overshoot_meas_pct"]) == pytest.approx(100 * res * counts, abs=1e-9)


def test_settle_proxy_tracks_time_outside_band():
    ctx = _ctx(segments=((0, 400, 1.0, 1.0),), band=0.05, band_width=1e-3)
    tr = _traj(q=_step_response(0.0))
    f = jax.jit(lambda tr: (tuning.true_metrics(tr, ctx)["t_s"], tuning.TERMS["settle"](tr, ctx)))
    exact, proxy = (float(x) for x in f(tr))
    assert exact == pytest.approx(0.02 * np.log(20), abs=2e-3)  # 1 − exp(−t/0.02) enters ≈ 60 ms
    assert proxy == pytest.approx(exact, abs=3e-3)


@pytest.mark.slow
def test_tracking_terms_values_and_fd_gradients():
    ctx = _ctx(window=(0.1, 0.399))
    t = jnp.arange(400) * 1e-3

    def signals(theta):
        e = theta[0] * jnp.sin(40 * t)[:, None] + 0.1 * theta[1]
        Q = 1e4 * theta[0] * jnp.cos(30 * t)[:, None] + 1e4 * theta[1]
        return _traj(e=e, Q=Q)

    names = ("iae", "ise", "itae", "mu_e", "e_max", "effort", "chattering", "saturation")
    F = jax.jit(lambda th: jnp.stack([tuning.TERMS[n](signals(th), ctx) for n in names]))
    theta = jnp.array([0.02, 0.01])
    m = jax.jit(lambda th: tuning.true_metrics(signals(th), ctx))(theta)
    v = dict(zip(names, np.asarray(F(theta)), strict=True))
    assert v["mu_e"] == pytest.approx(float(m["mu_e"]))
    assert float(m["e_max"]) <= v["e_max"] <= float(m["e_max"]) * (1 + 0.02 * np.log(400))
    assert v["saturation"] > 0  # |Q| reaches 300 > 255
    J = np.asarray(jax.jit(jax.jacfwd(F))(theta))
    h = 1e-7
    fd = np.stack([(F(theta.at[j].add(h)) - F(theta.at[j].add(-h))) / (2 * h) for j in range(2)],
                  axis=1)
    for i, n in enumerate(names):
        np.testing.assert_allclose(J[i], fd[i], rtol=1e-4, atol=1e-8 * np.abs(fd[i]).max(),
                                   err_msg=n)


def test_aggregations():
    c = jnp.array([1.0, 2.0, 3.0, 4.0])
    assert float(tuning.aggregate(c, "mean")) == 2.5
    assert float(tuning.aggregate(c, "max")) == 4.0
    assert float(tuning.aggregate(c, "cvar", alpha=0.5)) == 3.5
    sm = float(tuning.aggregate(c, "smooth_max", temperature=0.1))
    assert 3.8 < sm < 4.0
    assert np.isnan(float(tuning.aggregate(c.at[1].set(jnp.nan), "smooth_max")))
    with pytest.raises(ValueError, match="aggregation must be one of"):
        tuning.aggregate(c, "median")


# ---------------------------------------------------------------------------------------------
# one closed-loop problem, shared


def _pendulum_set():
    pend = fj.LagrangianPlant(
        n=1,
        mass_matrix=lambda P, q: jnp.array([[P["m"] * P["l"] ** 2]]),
        bias=lambda P, q, qd: P["m"] * 9.81 * P["l"] * jnp.sin(q),
        name="pendulum",
    )
    loop = fj.ClosedLoop(
        plant=pend, block=fj.WSPD(), deformation=fj.Rotation(), model=fj.InverseDynamics(pend),
        sensing=fj.ExactSensing(), reference=fj.Cosine(), dt=1e-3, n_steps=150, h_max=10,
    )
    base = fj.LoopParams(
        control=fj.ControlParams(Lambda=10.0, lam=40.0, H=10.0, lambda_a=0.1, R=1e5, qdd_max=1e4),
        plant={"m": 1.0, "l": 0.5}, model={"m": 1.2, "l": 0.45}, sensing=fj.SensingParams(),
        reference=fj.CosineParams((0.5,), (8.0,), (0.0,)), q0=jnp.zeros(1), qd0=jnp.zeros(1),
    )
    params = fj.stack_params([base, base._replace(plant={"m": 1.3, "l": 0.5})])
    return tuning.ScenarioSet(loop, params, ("nominal", "heavy"), "trajectory", (0.05, 0.15))


def test_motor_scenarios_share_one_loop():
    s = tuning.motor_scenarios(loads=("none", "1", "2"), T=1.0, mismatch_draws=1)
    assert s.labels == ("load none", "load none / draw 1", "load 1", "load 1 / draw 1",
                        "load 2", "load 2 / draw 1")
    np.testing.assert_array_equal(np.asarray(s.params.plant.D_s), [0, 0, 1611, 1611, 822, 822])
    J = np.asarray(s.params.plant.J)
    assert J[0] == J[2] == 0.02 and J[1] != 0.02  # draws perturb the plant only
    assert s.window == (0.5, 1.0) and s.loop.n_steps == 250
    sp = tuning.motor_scenarios(loads=("1",), experiment="setpoints")
    ctx = tuning.term_context(sp)
    assert [round(seg[2], 4) for seg in ctx.segments] == [0.7854, 1.5708, -1.5708]
    with pytest.raises(ValueError, match="load must be one of"):
        tuning.motor_scenarios(loads=("3",))


@pytest.fixture(scope="module")
def problem():
    space = tuning.param_space(["Lambda", "lam"])
    sc = _pendulum_set()
    weights = {"mu_e": 1.0, "e_max": 1.0, "itae": 0.3, "effort": 0.05, "chattering": 0.05}
    obj = tuning.make_objective(space, [tuning.Task(sc, weights, "smooth_max")])
    return space, sc, obj


def _loss_at(obj, values):
    """The objective recomputed at a result's ``values`` (a dict by name)."""
    return float(obj.jit_evaluate_values(np.array([values[n] for n in obj.space.names]))[0])


def test_objective_normalised_at_start(problem):
    space, sc, obj = problem
    loss, ev = obj.jit_evaluate_values(space.initial(sc.knobs))
    # each normalised term is 1 at the start, so every scenario's cost is the sum of weights
    np.testing.assert_allclose(np.asarray(ev.costs[0]), 2.4, rtol=1e-12)
    assert sc.labels == ("nominal", "heavy") and np.all(np.asarray(ev.status[0]) & 7 == 0)


@pytest.mark.slow
def test_adam_lowers_loss_and_gradient_matches_fd(problem):
    space, sc, obj = problem
    r = tuning.tune(obj, method="adam", steps=4, learning_rate=0.1, mode="forward",
                    fd_check=True, progress=False)
    assert r.loss < r.initial_loss
    assert r.stats["fd_check"]["rel_error"] < 1e-3, r.stats["fd_check"]
    assert r.stats["rejected"] == 0 and len(r.history["loss"]) == 4
    assert all(np.isfinite(r.history["grad_norm"]))
    lo, hi = space.lo, space.hi
    assert all(lo[j] < r.values[n] < hi[j] for j, n in enumerate(space.names))


def test_black_box_harness_on_the_same_objective(problem):
    space, sc, obj = problem
    r = tuning.tune(obj, method="random", steps=2, popsize=3, progress=False)
    assert r.history["evals"] == [3, 6]
    start = dict(zip(space.names, space.initial(sc.knobs), strict=True))
    assert r.initial_loss == pytest.approx(_loss_at(obj, start), rel=1e-9)  # the start's loss
    assert _loss_at(obj, r.values) == pytest.approx(r.loss, rel=1e-9)  # as the gradient path's


def test_cmaes_and_random_on_a_quadratic_with_a_failing_region():
    space = tuning.param_space(["Lambda", "lam"])
    target = np.array([0.5, -0.3])

    def batch(U):
        f = np.sum((U - target) ** 2, axis=1)
        return np.where(U[:, 0] > 1.5, np.nan, f)  # failed runs there

    problem = lambda: tuning.HostProblem(batch, space, np.asarray(space.to_values(np.zeros(2))))
    cma_run = tuning.minimise(problem(), tuning.CMAES(popsize=8, sigma0=0.5),
                              budget=tuning.Budget(40), seed=1, progress=False)
    assert cma_run.loss < 1e-3 and cma_run.u[0] <= 1.5
    rs = tuning.minimise(problem(), tuning.RandomSearch(popsize=8), budget=tuning.Budget(5),
                         progress=False)
    assert np.isfinite(rs.loss) and rs.stats["evals"] == 40 and rs.stats["failed"] > 0


def test_nonfinite_steps_are_rejected_never_applied():
    """A loss that is NaN for u[0] > 1: sgd steps past it are rejected and rolled back."""

    class Fake:
        space = tuning.param_space(["Lambda"], {"Lambda": (0.0, np.inf)})

        @staticmethod
        def evaluate(u):
            loss = jnp.where(u[0] > 1.0, jnp.nan, -u[0])
            ev = tuning.Evaluation(({},), ({"mu_e": loss, "e_max": loss},), (0,), (loss,))
            return loss, ev

    tuner = tuning.GradientTuner(Fake(), optax.sgd(0.3), "reverse", clip_norm=None)
    update = jax.jit(tuner.update)
    state = tuner.init(jnp.array([0.5]))
    seen = []
    for _ in range(8):
        state, info = update(state)
        seen.append((float(state.u[0]), bool(info.accepted)))
    assert int(state.n_rejected) >= 1
    assert all(u <= 1.0 + 0.3 for u, _ in seen) and all(np.isfinite(u) for u, _ in seen)
    rejected = [i for i, (_, ok) in enumerate(seen) if not ok]
    assert seen[rejected[0]][0] <= 1.0  # rolled back to the best finite point
    assert float(state.best_loss) < -0.9


def test_backtrack_refuses_a_point_past_a_cliff_and_regrows_the_step():
    """A finite cliff: loss (u − 3)² below u = 1, 50 more above it. Plain sgd jumps over and
    stays; with ``backtrack=1.5`` every point above 1.5 × the best is refused (back to the best,
    half the step) and the state stays on the good side, the step growing back after successes."""

    class Cliff:
        space = tuning.param_space(["Lambda"], {"Lambda": (0.0, np.inf)})

        @staticmethod
        def evaluate(u):
            loss = (u[0] - 3.0) ** 2 + jnp.where(u[0] > 1.0, 50.0, 0.0)
            ev = tuning.Evaluation(({},), ({"mu_e": loss, "e_max": loss},), (0,), (loss,))
            return loss, ev

    def run(backtrack, n=12):
        tuner = tuning.GradientTuner(Cliff(), optax.sgd(0.3), "reverse", clip_norm=None,
                                     backtrack=backtrack)
        update, state, infos = jax.jit(tuner.update), tuner.init(jnp.array([0.0])), []
        for _ in range(n):
            best = float(state.best_loss)
            state, info = update(state)
            infos.append((float(info.loss), bool(info.accepted), float(info.scale), best))
        return state, infos

    plain, _ = run(None)
    assert float(plain.u[0]) > 1.0 and int(plain.n_rejected) == 0  # over the cliff, kept going
    state, infos = run(1.5)
    assert int(state.n_rejected) >= 2 and float(state.u[0]) <= 1.0
    assert float(state.best_loss) < 4.5  # near the edge, (1 − 3)² = 4
    growth = tuning._gradient.BACKTRACK_GROWTH
    for (loss, ok, scale, best), (_, _, next_scale, _) in zip(infos, infos[1:], strict=False):
        assert ok == (loss <= 1.5 * best)  # the rule, as the tuner saw it
        assert next_scale == pytest.approx(min(1.0, growth * scale) if ok else 0.5 * scale)
    assert any(ok and scale < 1.0 for _, ok, scale, _ in infos)  # the regrowth was exercised
    with pytest.raises(ValueError, match="backtrack must be a ratio > 1"):
        tuning.GradientTuner(Cliff(), optax.sgd(0.3), "reverse", backtrack=1.0)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"method": "newton"}, "method must be one of"),
        ({"steps": 0}, "steps must be an integer"),
        ({"steps": None, "time_budget": None}, "give a budget"),
        ({"time_budget": -1.0}, "time_budget"),
        ({"popsize": 1}, "popsize"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"backtrack": 0.9}, "backtrack must be a ratio > 1"),
        ({"backtrack": 2.0, "method": "cmaes"}, "backtrack applies to the gradient methods"),
    ],
)
def test_bad_budgets(problem, kw, match):
    with pytest.raises(ValueError, match=match):
        tuning.tune(problem[2], progress=False, **kw)


def test_bad_objectives(problem):
    space, sc, _ = problem
    with pytest.raises(ValueError, match="unknown term"):
        tuning.make_objective(space, [tuning.Task(sc, {"mu": 1.0})])
    with pytest.raises(ValueError, match="needs a set-point scenario"):
        tuning.make_objective(space, [tuning.Task(sc, {"overshoot": 1.0})])
    with pytest.raises(ValueError, match="at least one task"):
        tuning.make_objective(space, [])
    with pytest.raises(ValueError, match="alpha"):
        tuning.make_objective(space, [tuning.Task(sc, {"mu_e": 1.0}, "cvar", alpha=1.0)])


@pytest.mark.slow
def test_reverse_mode_with_checkpointing_matches_finite_differences():
    # a smaller loop than the fixture's (no deformation, 60 steps): two compilations here
    sc = _pendulum_set()
    sc = dataclasses.replace(sc, loop=sc.loop.replace(deformation=fj.NoDeformation(), n_steps=60),
                             window=(0.02, 0.06))
    space = tuning.param_space(["Lambda", "lam", "p"])
    obj = tuning.make_objective(space, [tuning.Task(sc, {"iae": 1.0})], normalize=False)
    u, _ = space.initial_u(space.initial(sc.knobs))
    chunked = tuning.with_checkpoint(obj, 16)  # 60 steps: 3 rematerialised chunks + a tail
    assert chunked.tasks[0].scenarios.loop.checkpoint == 16
    g_rev = np.asarray(jax.jit(tuning.value_and_grad(chunked, "reverse"))(u)[1])
    fd = tuning.finite_difference_check(obj, u, grad_fn=lambda x: g_rev, h=1e-5,
                                        value_fn=lambda x: obj.jit_evaluate_values(
                                            space.to_values(x))[0])
    np.testing.assert_allclose(g_rev, fd["fd"], rtol=1e-6, atol=1e-9 * np.abs(fd["fd"]).max())
    assert tuning.resolve_mode("auto", 4) == "forward"
    assert tuning.resolve_mode("auto", 7) == "reverse"


@pytest.mark.slow
def test_effort_excess_is_zero_for_the_ideal_force_and_reported_on_the_arm():
    sc = tuning.puma_scenarios(T=0.3)
    ctx = tuning.term_context(sc)
    assert ctx.ideal.shape == (sc.size, sc.loop.n_steps, 3)
    out = sc.rollout()
    tr = jax.tree_util.tree_map(lambda a: a[0], out.trajectory)
    one = run_view(ctx, ctx.ideal[0])
    # the ideal force itself has no excess; the closed loop's Q has some, below its RMS
    ideal = tr._replace(Q=jnp.asarray(ctx.ideal[0]))
    assert float(tuning.TERMS["effort_excess"](ideal, one)) < 1e-9
    m = tuning.true_metrics(tr, one)
    assert 0.0 < float(m["rms_Q_excess"]) < float(m["rms_Q"])
    # Q* is the inverse dynamics of the exact plant along the nominal trajectory
    q, qd, qdd = fj.sample(sc.loop.reference, fj.PUMA_TRAJECTORY, jnp.asarray(ctx.t[:3]))
    want = jax.vmap(lambda a, b, c: sc.loop.plant.inverse(fj.PUMA_EXACT, a, b, c))(q, qd, qdd)
    np.testing.assert_allclose(ctx.ideal[0, :3], want, rtol=1e-12)


@pytest.mark.slow
def test_least_squares_tuner_lowers_the_true_loss_with_multistart(problem):
    space, sc, obj = problem
    u0 = space.initial_u(space.initial(sc.knobs))[0]
    with pytest.raises(ValueError, match="with_residual_scales"):
        obj.residuals(jnp.asarray(u0))
    r = np.asarray(obj.with_residual_scales(u0).residuals(jnp.asarray(u0)))
    assert r.size > 100  # every sample of the window, per scenario, for the tracking terms
    # the residuals model the loss, normalised at the start: ½‖r‖² = the mean weighted cost
    loss0, ev = obj.jit_evaluate_values(space.initial(sc.knobs))
    assert 0.5 * np.sum(r**2) == pytest.approx(float(np.mean(ev.costs[0])), rel=1e-9)
    res = tuning.tune(obj, method="lm", steps=3, starts=3, progress=False)
    assert res.method == "lm" and res.stats["jacobian"] == "dense"
    assert len(res.history["loss"]) == 3
    assert res.loss < res.initial_loss
    best = [b for b, a in zip(res.history["best_loss"], res.history["accepted"], strict=True)]
    assert best == sorted(best, reverse=True)
    assert _loss_at(obj, res.values) == pytest.approx(res.loss, rel=1e-9)  # the true loss
    hy = tuning.tune(obj, method="hybrid", steps=3, popsize=3, progress=False)
    assert hy.method == "hybrid" and hy.initial_loss == pytest.approx(float(loss0), rel=1e-9)
    assert hy.loss < 0.75 * hy.initial_loss  # measured 0.49 ×
    assert _loss_at(obj, hy.values) == pytest.approx(hy.loss, rel=1e-9)
    assert len(hy.history["time"]) == 3 and hy.history["accepted"][0] is None
    with pytest.raises(ValueError, match="starts must be an integer ≥ 1"):
        tuning.tune(obj, method="lm", steps=2, starts=0, progress=False)
    with pytest.raises(ValueError, match="method must be one of"):
        tuning.tune(obj, method="newton", steps=2, progress=False)


@pytest.mark.slow
def test_rise_constraint_is_relative_to_the_start_and_in_the_residuals():
    space = tuning.param_space(["Lambda", "lam"])
    sc = _pendulum_set()
    w = 50.0
    tasks = [tuning.Task(sc, {"mu_e": 1.0, "chattering_rise": w}, "mean",
                         options=TermOptions(rise_limit=0.9))]
    obj = tuning.make_objective(space, tasks)
    v0 = space.initial(sc.knobs)
    _, ev0 = obj.jit_evaluate_values(v0)
    # at the start x = x0: the cost is mu_e's 1 plus w (1 - 0.9)^2, on every scenario
    np.testing.assert_allclose(np.asarray(ev0.costs[0]), 1.0 + w * 0.01, rtol=1e-9)
    v1 = v0 * np.array([1.6, 1.3])
    loss1, ev1 = obj.jit_evaluate_values(v1)
    x0 = np.asarray(ev0.terms[0]["chattering_rise"])
    x1 = np.asarray(ev1.terms[0]["chattering_rise"])
    expect = w * np.maximum(x1 / x0 - 0.9, 0.0) ** 2
    mu = np.asarray(ev1.terms[0]["mu_e"]) / np.asarray(ev0.terms[0]["mu_e"])
    np.testing.assert_allclose(np.asarray(ev1.costs[0]), mu + expect, rtol=1e-9)
    # the residual form: the rise part of ½‖r‖² is the mean of the penalty over scenarios
    u0, _ = space.initial_u(v0)
    ro = obj.with_residual_scales(u0)
    u1, _ = space.initial_u(v1)
    r = np.asarray(jax.jit(ro.residuals)(u1))
    n_mu = r.size - sc.size  # mu_e's samples first, then one rise residual per scenario
    np.testing.assert_allclose(0.5 * np.sum(r[n_mu:] ** 2), np.mean(expect), rtol=1e-9)


@pytest.mark.slow
def test_smoothed_adam_logs_the_estimators_cosine(problem):
    space, sc, obj = problem
    sm = tuning.Smoothing(sigma=0.02, samples=2)
    r = tuning.tune(obj, method="adam", steps=2, mode="forward", smoothing=sm, progress=False)
    assert r.history["evals"] == [5, 10]  # u and 2 antithetic pairs per step
    assert all(-1.0 <= c <= 1.0 for c in r.history["cosine"])
    assert all(0.0 <= a <= 1.0 for a in r.history["fo_weight"])
    assert r.loss < 0.95 * r.initial_loss  # measured 0.86 ×
    assert _loss_at(obj, r.values) == pytest.approx(r.loss, rel=1e-9)
    with pytest.raises(ValueError, match="smoothing applies to the gradient methods"):
        tuning.tune(obj, method="lm", steps=1, smoothing=sm, progress=False)
    with pytest.raises(ValueError, match="samples must be an integer"):
        tuning.tune(obj, method="adam", steps=1, smoothing=(0.1, 1), progress=False)


@pytest.mark.slow
def test_lbfgs_with_its_line_search_lowers_the_loss(problem):
    space, sc, obj = problem
    r = tuning.tune(obj, method="lbfgs", steps=3, mode="forward", progress=False)
    assert r.method == "lbfgs" and r.loss < r.initial_loss and r.stats["rejected"] == 0
    lo, hi = space.lo, space.hi
    assert all(lo[j] < r.values[n] < hi[j] for j, n in enumerate(space.names))
