"""Coarse to fine: a global search in a small family, then a gradient method in a large one.

:func:`tune_staged` runs a black-box method on a ``coarse`` objective (say the 7 parametric
parameters Λ, λ, p, λ_a, f_c, ε, q̈_max with the paper's kernel), lifts its best point into the
space of a ``fine`` objective (the same loop with a free ``taps(M)`` kernel: the logits
``taps_logits(p, ε, M)``, Eq. 34) and refines it there with a gradient method. Sampling finds
the basin in a few dimensions, where a population of 8 covers the space; the gradient then
moves the many parameters that sampling cannot (measured in ``docs/tuning.md``).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping

import numpy as np

import fpic_jax as fj

from ._defaults import HYBRID_GLOBAL_SHARE
from ._objective import Objective
from ._space import TAPS, split_joint
from .solvers import Budget, Staged, TuneResult, minimise
from .solvers._table import DEFAULT_OPTIONS, solver_for

#: Methods of the global phase (no gradient) and of the refinement (a gradient or residuals).
GLOBAL_METHODS = ("cmaes", "sep-cmaes", "random")
LOCAL_METHODS = ("adam", "sgd", "lbfgs", "lm")


def parametric_names(names) -> tuple[str, ...]:
    """The parametric family of a free kernel's space: ``names`` without the logits
    ``taps@j``, with p and ε in their place (unchanged when no logit is named)."""
    plain = tuple(n for n in names if split_joint(n)[0] != TAPS)
    if len(plain) == len(tuple(names)):
        return plain
    return plain + tuple(n for n in ("p", "eps") if n not in plain)


def lift_values(values: Mapping[str, float], fine: Objective) -> np.ndarray:
    """``values`` ({name: value}, e.g. a coarse result) as a start ``(k,)`` of ``fine``'s space.

    A name of both is copied; a free kernel's logit ``taps@j`` becomes ``taps_logits(p, ε,
    M)[j]``, the paper's kernel of that p and ε (from ``values``, else ``fine``'s base); any
    other name keeps ``fine``'s base value."""
    base = fine.base_knobs[0]
    start = fine.space.initial(base)
    M = None if base.kernel is None or not hasattr(base.kernel, "logits") else \
        int(np.shape(base.kernel.logits)[-1])
    p = values.get("p", float(np.asarray(base.control.p)))
    eps = values.get("eps", float(np.asarray(base.control.eps)))
    logits = None if M is None else np.asarray(fj.taps_logits(p, eps, M))
    out = np.array(start, dtype=np.float64)
    for i, name in enumerate(fine.space.names):
        stem, j = split_joint(name)
        if name in values:
            out[i] = float(values[name])
        elif stem == TAPS and logits is not None:
            out[i] = float(logits[j])
    return out


def staged_solver(coarse: Objective | None, *, global_share: float = HYBRID_GLOBAL_SHARE,
                  global_method: str = "cmaes", local_method: str = "adam",
                  lift: Callable | None = None, popsize: int = 8, **local_options) -> Staged:
    """The :class:`tuning.Staged` solver of :func:`tune_staged` (every option checked)."""
    if global_method not in GLOBAL_METHODS:
        raise ValueError(f"global_method must be one of {', '.join(GLOBAL_METHODS)}; got "
                         f"{global_method!r}")
    if local_method not in LOCAL_METHODS:
        raise ValueError(f"local_method must be one of {', '.join(LOCAL_METHODS)}; got "
                         f"{local_method!r}")
    if not (isinstance(global_share, numbers.Real) and 0 < global_share < 1):
        raise ValueError(f"global_share must be in (0, 1); got {global_share!r}")
    for key in ("method", "values0", "steps", "time_budget"):
        if key in local_options:
            raise ValueError(f"tune_staged sets the refinement's {key!r} itself")
    unknown = sorted(set(local_options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ValueError(f"unknown keyword(s) of the refinement: {', '.join(unknown)} (tune's "
                         "keywords)")
    first = solver_for(global_method, popsize=popsize)
    then = solver_for(local_method, popsize=popsize, **local_options)
    return Staged(first, then, share=global_share, coarse=coarse, lift=lift or lift_values)


def tune_staged(
    coarse: Objective,
    fine: Objective,
    *,
    steps: int | None = None,
    time_budget: float | None = None,
    global_share: float = HYBRID_GLOBAL_SHARE,
    global_method: str = "cmaes",
    local_method: str = "adam",
    lift: Callable[[Mapping[str, float], Objective], np.ndarray] = lift_values,
    seed: int = 0,
    popsize: int = 8,
    progress=True,
    checkpointer=None,
    **local_options,
) -> TuneResult:
    """``global_method`` on ``coarse`` for ``global_share`` of the budget, then
    ``local_method`` on ``fine`` from ``lift(coarse_best_values, fine)`` for the rest:
    ``minimise(fine, Staged(first, then, share, coarse=coarse), ...)``.

    Args:
        coarse, fine: objectives over the same scenarios (from :func:`make_objective`); their
            costs may be normalised differently, so the result reports ``fine``'s.
        steps: total steps (populations, then gradient steps); time_budget: total wall seconds
            after compilation (either stops; at least one); the first phase takes
            ``global_share`` of each.
        global_share: in (0, 1).
        global_method: "cmaes", "sep-cmaes" or "random"; local_method: "adam", "sgd", "lbfgs"
            or "lm".
        lift: ``(values, fine) -> (k,)`` start of ``fine`` (default :func:`lift_values`).
        seed, popsize, progress, checkpointer: as :func:`tune`; ``local_options``: further
            keywords of :func:`tune` for the refinement (``learning_rate``, ``backtrack``,
            ``mode``...).

    Returns:
        ``fine``'s :class:`TuneResult` (method "staged"): its history holds both phases
        (``stage`` 0 and 1; the first phase's ``loss`` in ``coarse``'s units, kept out of
        ``best_loss``), ``initial_loss`` is ``fine``'s at the lifted point, and
        ``stats["stages"]`` describes each phase.
    """
    solver = staged_solver(coarse, global_share=global_share, global_method=global_method,
                           local_method=local_method, lift=lift, popsize=popsize,
                           **local_options)
    return minimise(fine, solver, budget=Budget(steps, time_budget), seed=seed,
                    progress=progress, checkpointer=checkpointer)
