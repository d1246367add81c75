"""Black-box baselines on the same objective: random search and CMA-ES (the ``cma`` package).

Both see only a batch loss ``f(U (P, k)) -> (P,)`` (one vmapped, jitted evaluation per
population); a non-finite loss (a failed run) is ranked worst, never accepted as best. Both
save their whole state (the ``cma`` strategy or the generator, the run record, numpy's global
RNG, the step) to the current checkpointer (:mod:`tuning._checkpoint`) and resume from it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from . import _checkpoint as ckpt
from ._space import ParamSpace

#: Loss given to a failed candidate (ranked worst by CMA-ES; never the best).
FAILED_LOSS = 1e30


def _finite(losses) -> np.ndarray:
    f = np.asarray(losses, dtype=np.float64)
    return np.where(np.isfinite(f), f, FAILED_LOSS)


def sample_uniform(space: ParamSpace, u0, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random unconstrained points ``(n, k)``: uniform in each bounded interval (log-uniform
    for logsigmoid), and ``u0 ± N(0, 1)`` for half-bounded or unbounded parameters."""
    out = np.empty((n, space.size))
    for j, kind in enumerate(space.kinds):
        if kind in ("sigmoid", "logsigmoid"):
            s = rng.uniform(1e-6, 1 - 1e-6, n)
            out[:, j] = np.log(s) - np.log1p(-s)
        else:
            out[:, j] = u0[j] + rng.standard_normal(n)
    return out


class BlackBoxRun:
    """Mutable record of a black-box search: best point and the loss-vs-time history."""

    def __init__(self):
        self.best_u: np.ndarray | None = None
        self.best_loss = np.inf
        self.evals = 0
        self.failed = 0
        self.history: dict[str, list] = {"time": [], "loss": [], "best_loss": [], "evals": []}

    def record(self, U, f, t):
        f = np.asarray(f, dtype=np.float64)
        ok = np.isfinite(f)
        self.failed += int((~ok).sum())
        self.evals += len(f)
        if ok.any():
            i = int(np.argmin(np.where(ok, f, np.inf)))
            if f[i] < self.best_loss:
                self.best_loss, self.best_u = float(f[i]), np.array(U[i])
        h = self.history
        h["time"].append(t)
        h["loss"].append(float(np.min(np.where(ok, f, np.inf))) if ok.any() else np.nan)
        h["best_loss"].append(self.best_loss)
        h["evals"].append(self.evals)


def random_search(batch_loss: Callable, space: ParamSpace, u0, *, popsize: int, budget: Callable,
                  seed: int = 0, clock: Callable, on_step: Callable | None = None) -> BlackBoxRun:
    """Evaluate ``u0`` and then batches of uniform samples until ``budget(step, time)`` is False."""
    rng = np.random.default_rng(seed)
    run = BlackBoxRun()
    U = np.concatenate([np.asarray(u0)[None], sample_uniform(space, u0, popsize - 1, rng)])
    step = 0
    check, saved = ckpt.current(), ckpt.current().restore("random")
    if saved is not None:  # U: the next population (None: drawn after the budget check)
        rng, run, step, U, clock = (saved["rng"], saved["run"], saved["step"], saved["U"],
                                    _offset(clock, saved["time"]))
        if U is None:
            if not budget(step, clock()):
                return run
            U = sample_uniform(space, u0, popsize, rng)
    snap = lambda: {"rng": rng, "run": run, "step": step, "U": U, "time": clock()}
    while True:
        run.record(U, batch_loss(U), clock())
        if on_step:
            on_step(run)
        step += 1
        if not budget(step, clock()):
            check.save("random", step, lambda: {**snap(), "U": None}, force=True)
            return run
        U = sample_uniform(space, u0, popsize, rng)
        check.save("random", step, snap)


def _offset(clock: Callable, t0: float) -> Callable:
    """``clock`` continued from ``t0`` s (a resumed run's time goes on from the checkpoint's)."""
    c0 = clock()
    return lambda: clock() - c0 + t0


#: CMA-ES restarts after this many generations without a new best (or on cma's own stop).
CMA_PATIENCE = 12


def cmaes(batch_loss: Callable, space: ParamSpace, u0, *, popsize: int, budget: Callable,
          seed: int = 0, sigma0: float = 1.0, clock: Callable,
          on_step: Callable | None = None, diagonal: bool = False,
          start_loss: float = np.inf, patience: int = CMA_PATIENCE) -> BlackBoxRun:
    """CMA-ES (``cma.CMAEvolutionStrategy``) from ``u0`` with step size ``sigma0`` in ``u``;
    ``diagonal``: sep-CMA-ES (a diagonal covariance, O(k) per sample: for many parameters).

    Restarts: after ``patience`` generations without a new best, or when cma stops (tolfun,
    tolx) with budget left, a fresh strategy (another seed) starts from the best point so far
    with half the previous step size; while nothing has beaten ``start_loss`` (the loss at
    ``u0``), from a uniform point of the space with ``sigma0``. The run record goes on."""
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError("method 'cmaes' needs the cma package: pip install cma") from exc
    u0 = np.asarray(u0, dtype=np.float64)
    opts: dict[str, Any] = {"popsize": int(popsize), "seed": int(seed) + 1, "verbose": -9}
    if diagonal:
        opts["CMA_diagonal"] = True
    if u0.size == 1:  # cma needs ≥ 2 dimensions: pad with a dummy coordinate
        opts["popsize"] = max(int(popsize), 2)
    pad = (lambda x: x) if u0.size > 1 else (lambda x: np.concatenate([x, [0.0]]))

    def strategy(x, sigma, restarts):
        return cma.CMAEvolutionStrategy(pad(np.asarray(x, np.float64)), sigma,
                                        {**opts, "seed": int(seed) + 1 + 1000 * restarts})

    es = strategy(u0, sigma0, 0)
    run = BlackBoxRun()
    step, restarts, since, best = 0, 0, 0, np.inf
    check, saved = ckpt.current(), ckpt.current().restore("cmaes")
    if saved is not None:  # the strategy samples from numpy's global RNG: restored too
        es, run, step, clock = saved["es"], saved["run"], saved["step"], _offset(clock,
                                                                                 saved["time"])
        restarts, since, best = saved.get("restarts", 0), saved.get("since", 0), run.best_loss
        np.random.set_state(saved["np_random"])
    snap = lambda: {"es": es, "run": run, "step": step, "np_random": np.random.get_state(),
                    "time": clock(), "restarts": restarts, "since": since}
    stopped = lambda: es.stop().get("tolfun") or es.stop().get("tolx")
    if saved is not None and saved["end"] and not budget(step, clock()):
        return run
    while True:
        X = np.asarray(es.ask())
        U = X[:, : u0.size]
        f = batch_loss(U)
        es.tell(list(X), list(_finite(f)))
        run.record(U, f, clock())
        if on_step:
            on_step(run)
        step += 1
        since = 0 if run.best_loss < best else since + 1
        best = min(best, run.best_loss)
        if not budget(step, clock()):
            check.save("cmaes", step, lambda: {**snap(), "end": True}, force=True)
            return run
        if since >= patience or stopped():
            # restart: from the best point with a finer step, or, while nothing has beaten
            # the start, from a uniform point of the space with the first step size
            restarts, since = restarts + 1, 0
            if run.best_loss < start_loss:
                es = strategy(run.best_u, sigma0 * 0.5**restarts, restarts)
            else:
                rng = np.random.default_rng([int(seed), restarts])
                es = strategy(sample_uniform(space, u0, 1, rng)[0], sigma0, restarts)
        check.save("cmaes", step, lambda: {**snap(), "end": False})
