"""Random search: batches of uniform points of the space (the start first)."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from .._blackbox import sample_uniform
from ._populations import evaluate_start, population_step
from ._solver import AbstractSolver


class RandomState(NamedTuple):
    rng: Any
    u0: np.ndarray
    first: bool


@dataclasses.dataclass(frozen=True)
class RandomSearch(AbstractSolver):
    """``popsize`` points a step, uniform in each bounded interval (log-uniform for
    log-sigmoid parameters, ``u0 ± N(0, 1)`` for unbounded ones); the first batch holds the
    start."""

    popsize: int = 8

    def __post_init__(self):
        if not (isinstance(self.popsize, int) and self.popsize >= 2):
            raise ValueError(f"popsize must be an integer ≥ 2; got {self.popsize!r}")

    @property
    def name(self) -> str:
        return "random"

    def init(self, problem, u0, seed, budget):
        return (RandomState(np.random.default_rng(seed), np.asarray(u0), True),
                evaluate_start(problem, u0, self.popsize))

    def step(self, problem, state, clock):
        n = self.popsize - 1 if state.first else self.popsize
        U = sample_uniform(problem.space, state.u0, n, state.rng)
        if state.first:
            U = np.concatenate([state.u0[None], U])
        s = population_step(U, problem.batch(self.popsize)(U))
        return state._replace(first=False), s
