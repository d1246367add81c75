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

from ._blackbox import cmaes, random_search
from ._gradient import GradientTuner, finite_difference_check, resolve_mode, with_checkpoint
from ._objective import Objective

METHODS = ("adam", "sgd", "cmaes", "random")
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
        method: "adam", "sgd", "cmaes", "random"; mode: "forward"/"reverse" (gradients) or None.
        n_rejected: non-finite steps rejected (gradient) / failed candidates (black box).
        compile_time: seconds spent compiling before the clock started.
        fd_check: finite-difference report (``fd_check=True``) or None.
        moved: starting values moved inside their bounds (see ``ParamSpace.initial_u``).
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


def _check_budget(steps, time_budget):
    if steps is not None and not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be an integer ≥ 1; got {steps!r}")
    if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be a number of seconds > 0; got {time_budget!r}")
    if steps is None and time_budget is None:
        raise ValueError("give a budget: steps and/or time_budget")


def _bar(total, enabled, desc):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=True)


def _fmt(x) -> str:
    return format(float(x), ".4g")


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
) -> TuneResult:
    """Minimise ``objective`` over its parameter space.

    Args:
        objective: from :func:`make_objective`.
        method: "adam" (default) or "sgd" (gradient; ``optimizer`` overrides either), "cmaes",
            "random".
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
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    _check_budget(steps, time_budget)
    if not (isinstance(popsize, int) and popsize >= 2):
        raise ValueError(f"popsize must be an integer ≥ 2; got {popsize!r}")
    if not (np.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0; got {learning_rate!r}")
    space = objective.space
    if values0 is None:
        values0 = space.initial(objective.base_knobs[0])
    u0, moved = space.initial_u(np.asarray(values0, dtype=np.float64))
    max_steps = steps if steps is not None else 10**9

    def budget(step, now):
        return step < max_steps and (time_budget is None or now < time_budget)

    if method in ("adam", "sgd"):
        return _tune_gradient(
            objective, method, optimizer, learning_rate, clip_norm, mode, checkpoint, u0, moved,
            fd_check, budget, max_steps if steps is not None else None, progress,
        )
    return _tune_blackbox(objective, method, u0, moved, popsize, sigma0, seed, budget,
                          steps, progress)


def _tune_gradient(objective, method, optimizer, lr, clip_norm, mode, checkpoint, u0, moved,
                   fd_check, budget, total, progress):
    mode = resolve_mode(mode, objective.space.size)
    if mode == "reverse" and checkpoint is not None:
        longest = max(t.scenarios.loop.n_steps for t in objective.tasks)
        if checkpoint == "auto":
            if longest > CHECKPOINT_MIN_STEPS:
                objective = with_checkpoint(objective)
        elif int(checkpoint) > 0:
            objective = with_checkpoint(objective, int(checkpoint))
    opt = optimizer or (optax.adam(lr) if method == "adam" else optax.sgd(lr))
    tuner = GradientTuner(objective, opt, mode, clip_norm)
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
    hist["values"] = []
    bar = _bar(total, progress, f"tune {method} ({mode})")
    start = time.perf_counter()
    initial_loss = None
    best = np.inf
    step = 0
    while True:
        state, info = compiled(state)
        loss = float(info.loss)
        initial_loss = loss if initial_loss is None else initial_loss
        ok = bool(info.accepted)
        if ok:
            best = min(best, loss)
        now = time.perf_counter() - start
        for k, v in (("time", now), ("loss", loss), ("best_loss", best), ("evals", step + 1),
                     ("grad_norm", float(info.grad_norm)), ("accepted", ok),
                     ("scale", float(info.scale))):
            hist[k].append(v)
        hist["values"].append(np.asarray(info.values).tolist())
        step += 1
        if bar is not None:
            w = info.worst[0]
            bar.set_postfix_str(
                f"loss={_fmt(loss)} best={_fmt(best)} |g|={_fmt(info.grad_norm)} "
                f"mu_e={_fmt(w['mu_e'])} e_max={_fmt(w['e_max'])}"
                + ("" if ok else " REJECTED"),
                refresh=False,
            )
            bar.update(1)
        if not budget(step, now):
            break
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
    batch = jax.jit(jax.vmap(objective.value))
    U0 = jnp.asarray(np.repeat(u0[None], popsize, axis=0))
    t0 = time.perf_counter()
    compiled = batch.lower(U0).compile()
    compile_time = time.perf_counter() - t0
    initial_loss = float(np.asarray(compiled(U0))[0])
    bar = _bar(steps, progress, f"tune {method}")

    def on_step(run):
        if bar is not None:
            bar.set_postfix_str(
                f"best={_fmt(run.best_loss)} evals={run.evals} failed={run.failed}", refresh=False
            )
            bar.update(1)

    if method == "cmaes":
        import cma  # noqa: F401  (imported before the clock starts)

    start = time.perf_counter()
    clock = lambda: time.perf_counter() - start
    f = lambda U: np.asarray(compiled(jnp.asarray(U)))
    search = cmaes if method == "cmaes" else random_search
    kw = {"sigma0": sigma0} if method == "cmaes" else {}
    run = search(f, objective.space, u0, popsize=popsize, budget=budget, seed=seed, clock=clock,
                 on_step=on_step, **kw)
    if bar is not None:
        bar.close()
    best_u = run.best_u if run.best_u is not None else u0
    values = objective.space.as_dict(objective.space.to_values(best_u))
    return TuneResult(values, np.asarray(best_u), float(run.best_loss), initial_loss,
                      run.history, method, None, run.failed, compile_time, None, moved)
