"""Two solvers in turn: ``first`` for a share of the budget, ``then`` from its best point.

On one objective this is the hybrid (CMA-ES, then Levenberg–Marquardt). With ``coarse``, the
first solver searches a small family (say the 7 parametric gains with the paper's kernel), and
its best point is lifted into the objective's large one (a free ``taps(M)`` kernel:
:func:`tuning.lift_values`) for the second: sampling finds the basin in a few dimensions, the
gradient then moves the many parameters that sampling cannot (docs/tuning.md).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from ._budget import Budget, Clock
from ._solver import AbstractSolver, Step, as_steps, tagged


@dataclasses.dataclass
class StagedState:
    """The phase (0, 1), the running solver's state, the first phase's best, its stats and
    where the second phase started."""

    phase: int
    inner: Any
    seed: int
    budget: Budget
    u0: np.ndarray
    best_u: np.ndarray | None = None
    best_loss: float = np.inf
    first_stats: dict | None = None
    switched: Clock | None = None
    lifted: np.ndarray | None = None
    first_evals: int = 0
    first_values: dict | None = None
    lifted_loss: float | None = None
    alone: bool = False  #: a rule kept every scenario: the first solver runs the whole budget
    kept: list | None = None  #: with a rule: per task, the labels of the first phase's scenarios


@dataclasses.dataclass(frozen=True)
class Staged(AbstractSolver):
    """``first`` for ``share`` of the budget (steps and seconds), then ``then`` for the rest,
    from the first phase's best point.

    Attributes:
        first, then: solvers.
        share: the first phase's share of the budget, in (0, 1).
        first_evals_per_param: the first phase also ends once it has spent this many
            evaluations per tuned parameter (> 0; None: only its share). The switch then does
            not depend on the budget, so a run's loss after t seconds is the same for every
            budget it fits in (an anytime curve: the peers bench reads several budgets from one
            run).
        coarse: an objective for the first phase (its loss units may differ: its steps are in
            the history, not in the best so far); or a rule ``(objective, u0) -> objective``
            on the same space (e.g. :class:`tuning.ScenarioSubset`: a few scenarios, built at
            the start, the first phase's best the second's start as it is; a rule that keeps
            every scenario, ``rule.covers(objective)``, leaves nothing cheaper: then ``first``
            runs alone for the whole budget); or None (the same objective).
        lift: ``(values, objective) -> values (k,)``, the coarse best values as a start of the
            objective (default :func:`tuning.lift_values`); only with a coarse objective.
        label: the solver's name.
    """

    first: AbstractSolver
    then: AbstractSolver
    share: float = 0.3
    first_evals_per_param: float | None = None
    coarse: Any = None
    lift: Callable | None = None
    label: str = "staged"

    def __post_init__(self):
        for name in ("first", "then"):
            if not isinstance(getattr(self, name), AbstractSolver):
                raise ValueError(f"{name} must be a solver object; got "
                                 f"{getattr(self, name)!r}")
        if not (isinstance(self.share, numbers.Real) and 0 < self.share < 1):
            raise ValueError(f"share must be in (0, 1); got {self.share!r}")
        n = self.first_evals_per_param
        if n is not None and not (isinstance(n, numbers.Real) and math.isfinite(n) and n > 0):
            raise ValueError(f"first_evals_per_param must be a finite number > 0 or None; "
                             f"got {n!r}")

    @property
    def name(self) -> str:
        return self.label

    @property
    def _rule(self) -> bool:
        return callable(self.coarse)

    def _first_problem(self, problem, u0):
        if self.coarse is None:
            return problem
        build = ((lambda: problem.derive(self.coarse(problem.objective, u0))) if self._rule
                 else (lambda: problem.derive(self.coarse)))
        return problem.memo(("staged-coarse", id(self.coarse)), build)

    def _tag(self, out, phase: int) -> list[Step]:
        comparable = phase == 1 or self.coarse is None  # a coarse phase's loss is another's
        return [s._replace(comparable=s.comparable and comparable)
                for s in tagged(out, stage=phase)]

    def _alone(self, problem) -> bool:
        covers = getattr(self.coarse, "covers", None)
        objective = getattr(problem, "objective", None)  # a HostProblem has none: derive refuses
        return self._rule and covers is not None and objective is not None and covers(objective)

    def init(self, problem, u0, seed, budget):
        if self._alone(problem):
            inner, s = self.first.init(problem, u0, seed, budget)
            return StagedState(0, inner, seed, budget, np.asarray(u0), alone=True), \
                tagged(s, stage=0)
        p1 = self._first_problem(problem, u0)
        if self.coarse is not None and not self._rule:
            from ._driver import start_point

            u0 = start_point(self.coarse, None)[0]
        inner, s = self.first.init(p1, u0, seed, budget.share(self.share))
        state = StagedState(0, inner, seed, budget, np.asarray(u0))
        self._track(state, s)
        if not self._rule:
            return state, self._tag(s, 0)
        state.kept = [list(t.scenarios.labels) for t in p1.objective.tasks]
        # the start on the objective itself: the run's initial loss (the subset's is another)
        from ._populations import evaluate_start

        popsize = getattr(self.then, "popsize", None) or getattr(self.first, "popsize", 1)
        return state, [*tagged(evaluate_start(problem, u0, popsize), stage=0), *self._tag(s, 0)]

    def _track(self, state, out):
        for s in as_steps(out):
            state.first_evals += s.evals
            if s.u is not None and np.isfinite(s.loss) and s.loss < state.best_loss:
                state.best_u, state.best_loss = np.array(s.u), float(s.loss)

    def _start_of_then(self, problem, state):
        space = problem.space if self.coarse is None or self._rule else self.coarse.space
        values = space.as_dict(space.to_values(state.best_u))
        state.first_values = values
        if self.coarse is None or self._rule:
            return state.best_u
        from .._staged import lift_values

        lifted = (self.lift or lift_values)(values, problem.objective)
        return problem.space.initial_u(np.asarray(lifted, np.float64))[0]

    def step(self, problem, state, clock):
        if state.alone:
            state.inner, s = self.first.step(problem, state.inner, clock)
            return state, tagged(s, stage=0)
        if state.phase == 0:
            phase_budget = state.budget.share(self.share)
            if phase_budget.allows(clock.steps, clock.seconds) \
                    and not self.first.terminate(state.inner) and not self._first_spent(state):
                state.inner, s = self.first.step(self._first_problem(problem, state.u0),
                                                 state.inner, clock)
                self._track(state, s)
                return state, self._tag(s, 0)
            # switch: the second solver from the first phase's best point
            state.first_stats = self.first.stats(state.inner)
            state.phase, state.switched = 1, clock
            if state.best_u is None:  # nothing finite: the first phase's start
                state.best_u = state.u0
            state.lifted = self._start_of_then(problem, state)
            state.inner, s = self.then.init(problem, state.lifted, state.seed,
                                            state.budget.left(clock))
            if s:
                return state, self._tag_then(state, s)
        state.inner, s = self.then.step(problem, state.inner, clock)
        return state, self._tag_then(state, s)

    def _first_spent(self, state) -> bool:
        n = self.first_evals_per_param
        return n is not None and state.first_evals >= n * state.u0.size

    def _tag_then(self, state, out):
        steps = self._tag(out, 1)
        if state.lifted_loss is None and steps:
            state.lifted_loss = float(steps[0].loss)
        return steps

    def terminate(self, state):
        if state.alone:
            return self.first.terminate(state.inner)
        return state.phase == 1 and self.then.terminate(state.inner)

    def final(self, problem, state):
        if state.alone:
            return self.first.final(problem, state.inner)
        if state.phase == 1:
            return self.then.final(problem, state.inner)
        if self.coarse is None:
            return self.first.final(problem, state.inner)
        # stopped in the coarse phase: its best, lifted, is the run's only point
        state.best_u = state.u0 if state.best_u is None else state.best_u
        u = self._start_of_then(problem, state)
        objective = problem.objective
        loss = float(objective.jit_evaluate_values(objective.space.to_values(u))[0])
        return Step(u, loss, 1, int(not np.isfinite(loss)))

    def stats(self, state):
        if state.alone:
            first = self.first.stats(state.inner)
            return {"stages": [{"solver": self.first.name, **first, "alone": True}], **first}
        first = state.first_stats if state.phase == 1 else self.first.stats(state.inner)
        then = self.then.stats(state.inner) if state.phase == 1 else {}
        return {"stages": [
            {"solver": self.first.name, **first, "loss": state.best_loss,
             **({"scenarios": state.kept} if state.kept is not None else {}),
             "values": state.first_values, "evals": state.first_evals,
             "steps": None if state.switched is None else state.switched.steps,
             "time": None if state.switched is None else state.switched.seconds},
            {"solver": self.then.name, **then, "lifted_loss": state.lifted_loss,
             "start_u": None if state.lifted is None else np.asarray(state.lifted).tolist()},
        ], **{k: v for k, v in then.items() if k in ("gradients", "jacobian", "rejected")}}
