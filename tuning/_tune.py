"""``tune``: one harness for the gradient tuner and the black-box baselines, same objective.

The budget is a number of steps (gradient steps or populations) and/or wall time [s]; the clock
starts after compilation (reported separately), so methods compare at equal run time.
"""

from __future__ import annotations

import sys
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import _checkpoint as ckpt
from . import _distributed as dist
from ._blackbox import cmaes, random_search, sample_uniform
from ._defaults import HYBRID_GLOBAL_SHARE
from ._gradient import (
    GradientTuner,
    check_backtrack,
    finite_difference_check,
    resolve_mode,
    with_checkpoint,
)
from ._lsq import JACOBIANS, LevenbergMarquardt, check_start
from ._objective import Objective
from ._smoothing import Smoothing

METHODS = ("adam", "sgd", "lbfgs", "lm", "hybrid", "cmaes", "sep-cmaes", "random")
#: Reverse mode checkpoints loops longer than this many steps (``checkpoint="auto"``).
CHECKPOINT_MIN_STEPS = 2000


class TuneResult(NamedTuple):
    """Result of :func:`tune`.

    Attributes:
        values: best parameter values ``{name: value}`` [their units].
        u: best unconstrained vector ``(k,)``.
        loss: the objective at ``values``; initial_loss: at the start.
        history: ``{"time" [s], "loss", "best_loss", "evals", ...}`` lists, one entry per step
            (gradient runs add ``grad_norm`` and ``accepted``).
        method: "adam", "sgd", "lm", "hybrid", "cmaes", "random"; mode: "forward"/"reverse"
            (gradients), the Jacobian ("dense"/"matrix-free", least squares) or None.
        n_rejected: non-finite steps rejected (gradient) / failed candidates (black box).
        compile_time: seconds spent compiling before the clock started.
        fd_check: finite-difference report (``fd_check=True``) or None.
        moved: starting values moved inside their bounds (see ``ParamSpace.initial_u``).
        partial: a stop request (Ctrl-C under :func:`tuning.interruptible`) ended the run
            early; the values are the best so far.
        stages: the results of the phases of :func:`tuning.tune_staged` (else empty).
    """

    values: dict[str, float]
    u: np.ndarray
    loss: float
    initial_loss: float
    history: dict[str, list]
    method: str
    mode: str | None
    n_rejected: int
    compile_time: float
    fd_check: dict[str, Any] | None
    moved: tuple[str, ...]
    partial: bool = False
    stages: tuple = ()


def _check_budget(steps, time_budget):
    if steps is not None and not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be an integer ≥ 1; got {steps!r}")
    if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be a number of seconds > 0; got {time_budget!r}")
    if steps is None and time_budget is None:
        raise ValueError("give a budget: steps and/or time_budget")


def check_arguments(method, steps, time_budget, *, popsize=8, learning_rate=0.05, starts=1,
                    jacobian="auto", smoothing=None, backtrack=None):
    """``ValueError``, naming the argument and its valid range, for what :func:`tune` refuses
    (called before anything runs); returns ``smoothing`` checked (a :class:`Smoothing`)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    _check_budget(steps, time_budget)
    if not (isinstance(popsize, int) and popsize >= 2):
        raise ValueError(f"popsize must be an integer ≥ 2; got {popsize!r}")
    if not (np.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0; got {learning_rate!r}")
    if not (isinstance(starts, int) and starts >= 1):
        raise ValueError(f"starts must be an integer ≥ 1; got {starts!r}")
    if jacobian not in JACOBIANS:
        raise ValueError(f"jacobian must be one of {', '.join(JACOBIANS)}; got {jacobian!r}")
    if smoothing is not None:
        if method not in ("adam", "sgd"):
            raise ValueError(f"smoothing applies to the gradient methods adam and sgd, not "
                             f"{method!r}")
        smoothing = Smoothing(*smoothing).check()
    if backtrack is not None and method not in ("adam", "sgd"):
        raise ValueError(f"backtrack applies to the gradient methods adam and sgd, not "
                         f"{method!r}")
    check_backtrack(backtrack)
    return smoothing


def _bar(total, enabled, desc):
    if not enabled or not dist.is_primary():
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=True)


def _fmt(x) -> str:
    return format(float(x), ".4g")


@ckpt.resumable
def tune(
    objective: Objective,
    *,
    method: str = "adam",
    steps: int | None = 100,
    time_budget: float | None = None,
    learning_rate: float = 0.05,
    optimizer: optax.GradientTransformation | None = None,
    clip_norm: float | None = 1.0,
    mode: str = "auto",
    checkpoint: str | int | None = "auto",
    values0=None,
    fd_check: bool = False,
    popsize: int = 8,
    sigma0: float = 1.0,
    seed: int = 0,
    progress: bool = True,
    starts: int = 1,
    jacobian: str = "auto",
    smoothing: Smoothing | None = None,
    backtrack: float | None = None,
) -> TuneResult:
    """Minimise ``objective`` over its parameter space.

    Args:
        objective: from :func:`make_objective`.
        method: "adam" (default) or "sgd" (gradient; ``optimizer`` overrides either), "lbfgs"
            (``optax.lbfgs`` with its zoom line search, on the scalar loss), "lm"
            (Levenberg–Marquardt on the objective's residuals, steps accepted only when the true
            loss falls: :mod:`tuning._lsq`), "hybrid" (CMA-ES for a share
            :data:`HYBRID_GLOBAL_SHARE` of the budget, then "lm" from its best point),
            "cmaes", "sep-cmaes" (diagonal covariance, for many parameters), "random".
        steps: gradient steps or populations (≥ 1); time_budget: wall seconds (either stops).
        learning_rate: of adam/sgd in the unconstrained coordinates.
        clip_norm: ``optax.clip_by_global_norm`` threshold (None = off).
        mode: "auto" (forward for ≤ 6 parameters), "reverse" or "forward".
        checkpoint: reverse-mode remat chunk; "auto" = ceil(√N) for loops over 2000 steps.
        values0: starting values ``(k,)`` (default: the objective's base controller values).
        fd_check: compare the gradient with central differences at the start (gradient methods).
        popsize, sigma0: population size and initial step (in u) of the black-box methods.
        seed: of the random search / CMA-ES.
        progress: tqdm bar on stderr with the loss, |g| and the worst μ_e/e_max.
        starts: "lm": evaluate this many starts (``values0`` and ``starts − 1`` random points
            of the space) in one vmapped batch and refine the best (multi-start).
        jacobian: "lm"/"hybrid": "dense" (forward mode), "matrix-free" (CG on JVP/VJP) or
            "auto" (dense up to 16 parameters).
        smoothing: adam/sgd: a :class:`Smoothing` (σ in u, antithetic pairs, blend): each step's
            gradient is the blend of the first- and zeroth-order estimates of the σ-smoothed
            loss (:mod:`tuning._smoothing`); the history logs their cosine and the blend weight.
        backtrack: adam/sgd: reject a point whose loss is above this multiple (> 1) of the best
            so far, go back to the best with half the step, and regrow the step on accepted
            ones (:class:`GradientTuner`); None (default): only non-finite points are rejected.
    """
    smoothing = check_arguments(method, steps, time_budget, popsize=popsize,
                                learning_rate=learning_rate, starts=starts, jacobian=jacobian,
                                smoothing=smoothing, backtrack=backtrack)
    space = objective.space
    if values0 is None:
        values0 = space.initial(objective.base_knobs[0])
    u0, moved = space.initial_u(np.asarray(values0, dtype=np.float64))
    max_steps = steps if steps is not None else 10**9

    def budget(step, now):
        return step < max_steps and (time_budget is None or now < time_budget)

    budget = ckpt.agreed_budget(budget)  # every process stops at the same step

    if method in ("adam", "sgd", "lbfgs"):
        return _tune_gradient(
            objective, method, optimizer, learning_rate, clip_norm, mode, checkpoint, u0, moved,
            fd_check, budget, max_steps if steps is not None else None, progress, smoothing,
            seed, backtrack,
        )
    if method == "lm":
        return _tune_lsq(objective, u0, moved, budget, steps, progress, jacobian, starts, seed)
    if method == "hybrid":
        return _tune_hybrid(objective, u0, moved, steps, time_budget, progress, jacobian,
                            popsize, sigma0, seed)
    return _tune_blackbox(objective, method, u0, moved, popsize, sigma0, seed, budget,
                          steps, progress)


def _tune_gradient(objective, method, optimizer, lr, clip_norm, mode, checkpoint, u0, moved,
                   fd_check, budget, total, progress, smoothing=None, seed=0, backtrack=None):
    mode = resolve_mode(mode, objective.space.size)
    if mode == "reverse" and checkpoint is not None:
        longest = max(t.scenarios.loop.n_steps for t in objective.tasks)
        if checkpoint == "auto":
            if longest > CHECKPOINT_MIN_STEPS:
                objective = with_checkpoint(objective)
        elif int(checkpoint) > 0:
            objective = with_checkpoint(objective, int(checkpoint))
    line_search = optimizer is None and method == "lbfgs"
    if line_search:  # optax.lbfgs: its zoom line search sets the step
        optimizer, clip_norm = optax.lbfgs(), None
    opt = optimizer or (optax.adam(lr) if method == "adam" else optax.sgd(lr))
    tuner = GradientTuner(objective, opt, mode, clip_norm, smoothing, seed,
                          line_search=line_search, backtrack=backtrack)
    update = jax.jit(tuner.update)
    state = tuner.init(u0)
    t0 = time.perf_counter()
    compiled = update.lower(state).compile()
    compile_time = time.perf_counter() - t0
    fd = None
    if fd_check:
        vfn = lambda u: objective.jit_evaluate_values(objective.space.to_values(u))[0]
        fd = finite_difference_check(
            objective, u0, value_fn=vfn, grad_fn=lambda x: _grad_from(compiled, tuner, x)
        )
    hist: dict[str, list] = {k: [] for k in ("time", "loss", "best_loss", "evals", "grad_norm",
                                             "accepted", "scale")}
    if smoothing is not None:
        hist.update(cosine=[], fo_weight=[])
    per_step = 1 if smoothing is None else 1 + 2 * smoothing.samples
    hist["values"] = []
    bar = _bar(total, progress, f"tune {method} ({mode})")
    start = time.perf_counter()
    initial_loss = None
    best = np.inf
    step = 0
    check, saved = ckpt.current(), ckpt.current().restore("gradient")
    if saved is not None:
        state, hist, best, step, initial_loss = (
            saved[k] for k in ("state", "hist", "best", "step", "initial_loss"))
        start -= saved["time"]
        if bar is not None:
            bar.update(step)
    snap = lambda: {"state": state, "hist": hist, "best": best, "step": step,
                    "initial_loss": initial_loss, "time": time.perf_counter() - start}
    finished = saved is not None and not budget(step, saved["time"])
    while not finished:
        state, info = compiled(state)
        loss = float(info.loss)
        initial_loss = loss if initial_loss is None else initial_loss
        ok = bool(info.accepted)
        if ok:
            best = min(best, loss)
        now = time.perf_counter() - start
        for k, v in (("time", now), ("loss", loss), ("best_loss", best),
                     ("evals", (step + 1) * per_step), ("grad_norm", float(info.grad_norm)),
                     ("accepted", ok), ("scale", float(info.scale))):
            hist[k].append(v)
        if smoothing is not None:
            hist["cosine"].append(float(info.cosine))
            hist["fo_weight"].append(float(info.fo_weight))
        hist["values"].append(np.asarray(info.values).tolist())
        step += 1
        if bar is not None:
            w = info.worst[0]
            bar.set_postfix_str(
                f"loss={_fmt(loss)} best={_fmt(best)} |g|={_fmt(info.grad_norm)} "
                f"mu_e={_fmt(w['mu_e'])} e_max={_fmt(w['e_max'])}"
                + ("" if smoothing is None else
                   f" cos={_fmt(info.cosine)} alpha={_fmt(info.fo_weight)}")
                + ("" if ok else " REJECTED"),
                refresh=False,
            )
            bar.update(1)
        if not budget(step, now):
            check.save("gradient", step, snap, force=True)
            break
        check.save("gradient", step, snap)
    if bar is not None:
        bar.close()
    # the final state's point has not been evaluated yet: evaluate it once
    final_loss = float(compiled(state)[1].loss)
    best_u, best_loss = np.asarray(state.best_u), float(state.best_loss)
    if np.isfinite(final_loss) and final_loss <= best_loss:
        best_u, best_loss = np.asarray(state.u), final_loss
    values = objective.space.as_dict(objective.space.to_values(best_u))
    return TuneResult(values, best_u, best_loss, float(initial_loss), hist, method, mode,
                      int(state.n_rejected), compile_time, fd, moved)


def _grad_from(compiled, tuner, u):
    """Gradient at ``u`` from one (discarded) tuner update: reuses the compiled step."""
    return compiled(tuner.init(u))[1].grad


def _tune_blackbox(objective, method, u0, moved, popsize, sigma0, seed, budget, steps, progress):
    batch = jax.vmap(objective.value)
    U0 = jnp.asarray(np.repeat(u0[None], popsize, axis=0))
    t0 = time.perf_counter()
    compiled = dist.batch_evaluator(batch, U0)  # the population split across processes
    compile_time = time.perf_counter() - t0
    initial_loss = float(np.asarray(compiled(U0))[0])
    bar = _bar(steps, progress, f"tune {method}")

    def on_step(run):
        if bar is not None:
            bar.set_postfix_str(
                f"best={_fmt(run.best_loss)} evals={run.evals} failed={run.failed}", refresh=False
            )
            bar.update(1)

    if method in ("cmaes", "sep-cmaes"):
        import cma  # noqa: F401  (imported before the clock starts)

    start = time.perf_counter()
    clock = lambda: time.perf_counter() - start
    f = lambda U: np.asarray(compiled(jnp.asarray(U)))
    search = random_search if method == "random" else cmaes
    kw = {} if method == "random" else {"sigma0": sigma0, "diagonal": method == "sep-cmaes",
                                         "start_loss": initial_loss}
    run = search(f, objective.space, u0, popsize=popsize, budget=budget, seed=seed, clock=clock,
                 on_step=on_step, **kw)
    if bar is not None:
        bar.close()
    best_u, best_loss = run.best_u, float(run.best_loss)
    if best_u is None or not best_loss <= initial_loss:  # never worse than the start
        best_u, best_loss = u0, initial_loss
    values = objective.space.as_dict(objective.space.to_values(best_u))
    return TuneResult(values, np.asarray(best_u), best_loss, initial_loss,
                      run.history, method, None, run.failed, compile_time, None, moved)


def _start_batch(objective, u0, starts, seed):
    """``(U, compiled)``: ``u0`` and ``starts − 1`` random points, and the compiled vmapped
    loss that ranks them in one batch (None for a single start)."""
    if starts == 1:
        return None, None
    rng = np.random.default_rng(seed)
    U = jnp.asarray(np.concatenate([u0[None], sample_uniform(objective.space, u0, starts - 1,
                                                             rng)]))
    return U, dist.batch_evaluator(jax.vmap(objective.value), U)  # split across processes


def _best_start(u0, U, compiled):
    """The best finite start of the batch ``U`` (``u0`` if none is finite)."""
    if U is None:
        return u0
    f = np.asarray(compiled(U))
    f = np.where(np.isfinite(f), f, np.inf)
    return np.asarray(U[int(np.argmin(f))]) if np.isfinite(f).any() else u0


def _tune_lsq(objective, u0, moved, budget, total, progress, jacobian, starts, seed,
              offset=(0.0, 0)):
    """Levenberg–Marquardt from the best of ``starts`` points; ``offset`` = (time, evals)
    already spent (the hybrid's global phase), added to the history."""
    objective = objective.with_residual_scales(u0)
    lm = LevenbergMarquardt(objective.residuals, objective.value, jacobian=jacobian)
    t0 = time.perf_counter()
    init = jax.jit(lm.init).lower(jnp.asarray(u0)).compile()
    state = init(jnp.asarray(u0))
    update = jax.jit(lm.update).lower(state).compile()
    U, batch = _start_batch(objective, u0, starts, seed)
    compile_time = time.perf_counter() - t0
    start = time.perf_counter()
    initial_loss = float(state.loss)
    u_start = _best_start(u0, U, batch)
    state = init(jnp.asarray(u_start)) if u_start is not u0 else state
    check_start(state)
    hist: dict[str, list] = {k: [] for k in ("time", "loss", "best_loss", "evals", "accepted",
                                             "mu", "grad_norm", "stalled")}
    bar = _bar(total, progress, f"tune lm ({'dense' if lm._use_dense(len(u0)) else 'cg'})")
    step = 0
    check, saved = ckpt.current(), ckpt.current().restore("lm")
    if saved is not None:
        state, hist, step, initial_loss = (saved[k] for k in ("state", "hist", "step",
                                                               "initial_loss"))
        start -= saved["time"]
    snap = lambda: {"state": state, "hist": hist, "step": step, "initial_loss": initial_loss,
                    "time": time.perf_counter() - start, "stalled": stalled}
    stalled = saved is not None and saved["stalled"]
    while not stalled and budget(step, time.perf_counter() - start + offset[0]):
        state, info = update(state)
        step += 1
        now = time.perf_counter() - start + offset[0]
        best = float(state.loss)
        for k, v in (("time", now), ("loss", float(info.loss)), ("best_loss", best),
                     ("evals", offset[1] + step), ("accepted", bool(info.accepted)),
                     ("mu", float(info.mu)), ("grad_norm", float(info.grad_norm)),
                     ("stalled", bool(info.stalled))):
            hist[k].append(v)
        if bar is not None:
            bar.set_postfix_str(f"best={_fmt(best)} mu={_fmt(info.mu)} |g|={_fmt(info.grad_norm)}"
                                + ("" if bool(info.accepted) else " refused"), refresh=False)
            bar.update(1)
        stalled = bool(info.stalled)
        check.save("lm", step, snap)
        if stalled:  # no step longer than min_step lowers the loss: done
            break
    check.save("lm", step, snap, force=True)
    if bar is not None:
        bar.close()
    u = np.asarray(state.u)
    values = objective.space.as_dict(objective.space.to_values(u))
    mode = "dense" if lm._use_dense(len(u0)) else "matrix-free"
    return TuneResult(values, u, float(state.loss), initial_loss, hist, "lm", mode,
                      int(state.n_rejected), compile_time, None, moved)


def _tune_hybrid(objective, u0, moved, steps, time_budget, progress, jacobian, popsize, sigma0,
                 seed):
    """CMA-ES for :data:`HYBRID_GLOBAL_SHARE` of the budget, then "lm" from its best point."""
    share = HYBRID_GLOBAL_SHARE
    g_steps = None if steps is None else max(1, round(share * steps))
    g_time = None if time_budget is None else share * time_budget
    g_max = g_steps if g_steps is not None else 10**9
    g = ckpt.current().restore("hybrid_global") or _tune_blackbox(
        objective, "cmaes", u0, moved, popsize, sigma0, seed,
        ckpt.agreed_budget(lambda s, now: s < g_max and (g_time is None or now < g_time)),
        g_steps, progress)
    if not ckpt.stopped():  # the global phase is done: a resumed run goes on with lm
        ckpt.current().save("hybrid_global", 0, lambda: g, force=True)
    spent = g.history["time"][-1] if g.history["time"] else 0.0
    l_steps = None if steps is None else max(1, steps - g_steps)
    l_max = l_steps if l_steps is not None else 10**9
    local = _tune_lsq(objective, np.asarray(g.u), moved,
                      ckpt.agreed_budget(
                          lambda s, now: s < l_max and (time_budget is None or now < time_budget)),
                      l_steps, progress, jacobian, 1, seed, (spent, g.history["evals"][-1]))
    pad = [None] * len(g.history["time"])  # the global phase has no μ, |g|, acceptance
    hist = {k: list(g.history.get(k, pad)) + v for k, v in local.history.items()}
    return local._replace(method="hybrid", initial_loss=g.initial_loss, history=hist,
                          compile_time=g.compile_time + local.compile_time,
                          n_rejected=g.n_rejected + local.n_rejected)
