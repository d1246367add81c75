"""Many starts for any solver: rank them in one batch, run the solver from the best ones."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._blackbox import sample_uniform
from ._budget import Budget, Clock
from ._solver import AbstractSolver, Step, as_steps, tagged


@dataclasses.dataclass
class MultiStartState:
    """The ranked starts, which run is going, its solver state and when it began."""

    starts: np.ndarray
    run: int
    inner: Any
    seed: int
    budget: Budget
    began: Clock | None  #: the driver's clock at this run's first step (None before it)
    run_stats: list
    origin: Clock | None = None  #: the driver's clock at the first step of the first run


@dataclasses.dataclass(frozen=True)
class MultiStart(AbstractSolver):
    """``solver`` from the best ``runs`` of ``starts`` points (the start and ``starts − 1``
    uniform points of the space, ranked in one vmapped batch), one after the other, each for
    an equal share of the budget (a run that terminates early passes its time on).

    Attributes:
        solver: any solver.
        starts: points ranked (≥ 1; 1 = the start only).
        runs: how many of the best starts the solver runs from (1 ≤ runs ≤ starts).
    """

    solver: AbstractSolver
    starts: int = 8
    runs: int = 1

    def __post_init__(self):
        if not isinstance(self.solver, AbstractSolver):
            raise ValueError(f"solver must be a solver object; got {self.solver!r}")
        if not (isinstance(self.starts, int) and self.starts >= 1):
            raise ValueError(f"starts must be an integer ≥ 1; got {self.starts!r}")
        if not (isinstance(self.runs, int) and 1 <= self.runs <= self.starts):
            raise ValueError(f"runs must be an integer in [1, starts={self.starts}]; got "
                             f"{self.runs!r}")

    @property
    def name(self) -> str:
        return self.solver.name

    def _run_budget(self, state: MultiStartState) -> Budget:
        left = self.runs - state.run
        spent = Clock() if state.began is None else state.began.since(state.origin)
        rest = state.budget.left(spent)
        return rest.share(1.0 / left) if left > 1 else rest

    def init(self, problem, u0, seed, budget):
        steps: list[Step] = []
        if self.starts == 1:
            U = np.asarray(u0)[None]
        else:
            rng = np.random.default_rng(seed)
            U = np.concatenate([np.asarray(u0)[None],
                                sample_uniform(problem.space, u0, self.starts - 1, rng)])
            f = problem.batch(self.starts)(U)
            steps.append(Step(np.asarray(u0), float(f[0]), self.starts,
                              int((~np.isfinite(f)).sum())))
            order = np.argsort(np.where(np.isfinite(f), f, np.inf), kind="stable")
            U = U[order[: self.runs]] if np.isfinite(f).any() else U[:1]
        state = MultiStartState(U, 0, None, seed, budget, None, [])
        state.inner, s = self.solver.init(problem, U[0], seed, self._run_budget(state))
        return state, steps + as_steps(s)

    def step(self, problem, state, clock):
        if state.began is None:  # inside a staged run the clock did not start at 0
            state.began = state.origin = clock
        run_budget = self._run_budget(state)
        done = (not run_budget.allows(*_since(clock, state.began))
                or self.solver.terminate(state.inner))
        if done and state.run + 1 < len(state.starts):
            state.run_stats.append(self.solver.stats(state.inner))
            state.run, state.began = state.run + 1, clock
            state.inner, s = self.solver.init(problem, state.starts[state.run],
                                              state.seed + state.run, self._run_budget(state))
            if s:
                return state, tagged(s, run=state.run)
        state.inner, s = self.solver.step(problem, state.inner, clock)
        return state, tagged(s, run=state.run)

    def terminate(self, state):
        return state.run + 1 >= len(state.starts) and self.solver.terminate(state.inner)

    def final(self, problem, state):
        return self.solver.final(problem, state.inner)

    def stats(self, state):
        inner = self.solver.stats(state.inner)
        if self.runs == 1:
            return inner
        return {**inner, "runs": [*state.run_stats, inner]}


def _since(clock: Clock, began: Clock) -> tuple[int, float]:
    d = clock.since(began)
    return d.steps, d.seconds
