"""CMA-ES (the ``cma`` package) on the batched objective, with restarts."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._blackbox import FAILED_LOSS, sample_uniform
from ._populations import population_step
from ._solver import AbstractSolver, Step

#: CMA-ES restarts after this many generations without a new best (or on cma's own stop).
CMA_PATIENCE = 12


@dataclasses.dataclass
class CMAState:
    """A ``cma.CMAEvolutionStrategy`` and the restart bookkeeping (pickles whole)."""

    es: Any
    seed: int
    u0: np.ndarray
    start_loss: float
    restarts: int = 0
    since: int = 0
    best: float = math.inf
    best_u: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class CMAES(AbstractSolver):
    """CMA-ES from the start with step size ``sigma0`` in u; ``diagonal``: sep-CMA-ES (a
    diagonal covariance, O(k) per sample: for many parameters).

    Restarts: after ``patience`` generations without a new best, or when cma stops (tolfun,
    tolx), a fresh strategy (another seed) starts from the best point so far with half the
    previous step size; while nothing has beaten the start, from a uniform point of the space
    with ``sigma0``.

    Attributes:
        popsize: candidates per generation (≥ 2), evaluated in one vmapped batch.
        sigma0: the initial step in u (> 0).
        diagonal: sep-CMA-ES.
        patience: generations without a new best before a restart (≥ 1).
    """

    popsize: int = 8
    sigma0: float = 1.0
    diagonal: bool = False
    patience: int = CMA_PATIENCE

    def __post_init__(self):
        if not (isinstance(self.popsize, int) and self.popsize >= 2):
            raise ValueError(f"popsize must be an integer ≥ 2; got {self.popsize!r}")
        if not (isinstance(self.sigma0, (int, float)) and math.isfinite(self.sigma0)
                and self.sigma0 > 0):
            raise ValueError(f"sigma0 must be > 0 (in u); got {self.sigma0!r}")
        if not (isinstance(self.patience, int) and self.patience >= 1):
            raise ValueError(f"patience must be an integer ≥ 1; got {self.patience!r}")

    @property
    def name(self) -> str:
        return "sep-cmaes" if self.diagonal else "cmaes"

    def _strategy(self, x, sigma, seed, restarts):
        import cma

        x = np.asarray(x, np.float64)
        opts: dict[str, Any] = {"popsize": int(self.popsize), "verbose": -9,
                                "seed": int(seed) + 1 + 1000 * restarts}
        if self.diagonal:
            opts["CMA_diagonal"] = True
        if x.size == 1:  # cma needs ≥ 2 dimensions: pad with a dummy coordinate
            x = np.concatenate([x, [0.0]])
        return cma.CMAEvolutionStrategy(x, sigma, opts)

    def init(self, problem, u0, seed, budget):
        f0 = float(problem.batch(self.popsize)(np.repeat(u0[None], self.popsize, axis=0))[0])
        state = CMAState(self._strategy(u0, self.sigma0, seed, 0), seed, np.asarray(u0), f0)
        return state, Step(np.asarray(u0), f0, 0)

    def step(self, problem, state, clock):
        X = np.asarray(state.es.ask())
        U = X[:, : state.u0.size]
        f = problem.batch(self.popsize)(U)
        state.es.tell(list(X), list(np.where(np.isfinite(f), f, FAILED_LOSS)))
        s = population_step(U, f)
        if np.isfinite(s.loss) and s.loss < state.best:
            state.best, state.best_u, state.since = s.loss, s.u, 0
        else:
            state.since += 1
        stop = state.es.stop()
        if state.since >= self.patience or stop.get("tolfun") or stop.get("tolx"):
            # restart: from the best point with a finer step, or, while nothing has beaten
            # the start, from a uniform point of the space with the first step size
            state.restarts, state.since = state.restarts + 1, 0
            if state.best < state.start_loss:
                state.es = self._strategy(state.best_u, self.sigma0 * 0.5 ** state.restarts,
                                          state.seed, state.restarts)
            else:
                rng = np.random.default_rng([int(state.seed), state.restarts])
                x = sample_uniform(problem.space, state.u0, 1, rng)[0]
                state.es = self._strategy(x, self.sigma0, state.seed, state.restarts)
        return state, s._replace(info={"restarts": state.restarts})

    def stats(self, state):
        return {"restarts": state.restarts}
