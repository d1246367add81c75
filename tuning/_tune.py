"""``tune(objective, method=…)``: the solvers by name, with ``tune``'s keyword options.

A thin table over :func:`tuning.minimise` and the solver objects (:mod:`tuning.solvers`):
``tune(obj, method="cmaes", popsize=8, time_budget=40)`` is
``minimise(obj, CMAES(popsize=8), budget=Budget(seconds=40))``.
"""

from __future__ import annotations

import optax

from . import _checkpoint as ckpt
from .solvers import Budget, TuneResult, minimise
from .solvers._table import METHODS, solver_for

__all__ = ["METHODS", "TuneResult", "tune"]


def tune(
    objective,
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
    sigma0: float | None = None,
    seed: int = 0,
    progress=True,
    starts: int = 1,
    jacobian: str = "auto",
    smoothing=None,
    backtrack: float | None = None,
    checkpointer: ckpt.Checkpointer | None = None,
) -> TuneResult:
    """Minimise ``objective`` over its parameter space with the solver named ``method``.

    Args:
        objective: from :func:`make_objective`.
        method: one of :data:`METHODS`: "adam" (default), "sgd", "adabelief" (gradient;
            ``optimizer`` overrides the transformation), "lbfgs" (``optax.lbfgs`` with its zoom
            line search), "lm" (Levenberg–Marquardt on the residuals, steps accepted only when
            the true loss falls), "hybrid" (CMA-ES for :data:`HYBRID_GLOBAL_SHARE` of the
            budget, then "lm" from its best point), "cmaes", "mf-cmaes" (CMA-ES on one
            scenario per task first, then on the whole objective; docs/tuning.md, round D),
            "sep-cmaes" (diagonal covariance),
            "random".
        steps: solver steps (≥ 1); time_budget: wall seconds after compilation (either stops).
        learning_rate: of adam/sgd/adabelief in the unconstrained coordinates.
        clip_norm: ``optax.clip_by_global_norm`` threshold (None = off).
        mode: "auto" (forward for ≤ 6 parameters), "reverse" or "forward"; checkpoint: the
            reverse mode's remat chunk ("auto" = ⌈√N⌉ for loops over 2000 steps).
        values0: starting values ``(k,)`` (default: the objective's base controller values).
        fd_check: compare the gradient with central differences at the start (``stats``).
        popsize, sigma0: population size and initial step of the black-box methods (None:
            the solver's default, see :class:`tuning.CMAES`).
        seed: of every random choice.
        progress: True (a bar on a terminal, a line every 10 s otherwise), False or a meter.
        starts: "lm": rank this many starts (``values0`` and ``starts − 1`` random points) in
            one vmapped batch and refine the best (:class:`tuning.MultiStart`).
        jacobian: "lm"/"hybrid": "dense", "matrix-free" or "auto" (dense up to 16 parameters).
        smoothing: adam/sgd/adabelief: a :class:`Smoothing` (σ in u, antithetic pairs, blend).
        backtrack: adam/sgd/adabelief: reject a point whose loss is above this multiple (> 1)
            of the best so far and go back to the best with half the step.
        checkpointer: see :func:`tuning.minimise`.
    """
    budget = Budget(steps, time_budget)
    solver = solver_for(method, learning_rate=learning_rate, optimizer=optimizer,
                        clip_norm=clip_norm, mode=mode, checkpoint=checkpoint, fd_check=fd_check,
                        popsize=popsize, sigma0=sigma0, starts=starts, jacobian=jacobian,
                        smoothing=smoothing, backtrack=backtrack)
    return minimise(objective, solver, budget=budget, values0=values0, seed=seed,
                    progress=progress, checkpointer=checkpointer)

