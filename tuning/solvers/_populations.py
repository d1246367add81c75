"""What the population-based solvers share: a generation's :class:`Step`."""

from __future__ import annotations

import numpy as np

from ._solver import Step


def evaluate_start(problem, u0, popsize: int) -> Step:
    """The start's loss from the population's compiled batch (``popsize`` copies: no second
    compilation for one point), as an uncounted evaluation (it precedes the clock)."""
    f0 = float(problem.batch(popsize)(np.repeat(np.asarray(u0)[None], popsize, axis=0))[0])
    return Step(np.asarray(u0), f0, 0)


def population_step(U, f) -> Step:
    """The best finite member of a generation ``U (P, k)`` with losses ``f (P,)``."""
    f = np.asarray(f, dtype=np.float64)
    ok = np.isfinite(f)
    if not ok.any():
        return Step(None, float("nan"), len(f), len(f))
    i = int(np.argmin(np.where(ok, f, np.inf)))
    return Step(np.array(U[i]), float(f[i]), len(f), int((~ok).sum()),
                text=f"failed={int((~ok).sum())}")


def evaluate_in_chunks(batch, U, chunk: int) -> np.ndarray:
    """``batch`` (compiled for ``chunk`` rows) over every row of ``U (P, k)``: blocks of
    ``chunk`` rows, the last padded with copies of its last row (so one compilation serves
    any population size)."""
    U = np.asarray(U, np.float64)
    out = []
    for i in range(0, len(U), chunk):
        block = U[i: i + chunk]
        pad = chunk - len(block)
        if pad:
            block = np.concatenate([block, np.repeat(block[-1:], pad, axis=0)])
        out.append(np.asarray(batch(block))[: chunk - pad])
    return np.concatenate(out)
