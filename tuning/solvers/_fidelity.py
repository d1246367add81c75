"""Cheaper stand-ins of an objective for the first phase of a search (multi-fidelity).

A robust objective runs every candidate on every scenario (loads, mismatch draws, noise seeds)
and aggregates. Far from the optimum the scenarios rank candidates alike (on ``fpic tune``'s
default objective, Spearman ρ ≥ 0.999 between one load's cost and the whole loss over 64 points
around the start: docs/tuning.md, "Round D"), so a search can find the basin on a subset of the
scenarios at a fraction of the cost, and finish on the whole objective:
``Staged(CMAES(), CMAES(sigma0=…), coarse=ScenarioSubset())``.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

PICKS = ("first", "worst", "best")


@dataclasses.dataclass(frozen=True)
class ScenarioSubset:
    """Each task of the objective on ``count`` of its scenarios (all of them where it has no
    more), chosen at the start ``u0``.

    Attributes:
        count: scenarios kept per task (≥ 1).
        pick: "first" (default: the set's order; for ``fpic tune``'s motor sets the first load,
            then its draws), "worst" (the highest cost at the start), "best" (the lowest).

    ``rule(objective, u0) -> Objective`` (:meth:`tuning.Objective.take`): the same space and
    the kept scenarios' own normalisation, so its best point is a start of the objective as it
    is. A task's cost at the start decides "worst" and "best" (one evaluation, only for those).
    """

    count: int = 1
    pick: str = "first"

    def __post_init__(self):
        if not (isinstance(self.count, numbers.Integral) and self.count >= 1):
            raise ValueError(f"count must be an integer ≥ 1; got {self.count!r}")
        if self.pick not in PICKS:
            raise ValueError(f"pick must be one of {', '.join(PICKS)}; got {self.pick!r}")

    def keep(self, objective, u0) -> tuple[tuple[int, ...], ...]:
        """Per task, the indices of the kept scenarios."""
        sizes = [t.scenarios.size for t in objective.tasks]
        if self.pick == "first":
            return tuple(tuple(range(min(self.count, b))) for b in sizes)
        _, ev = objective.jit_evaluate_values(objective.space.to_values(np.asarray(u0)))
        out = []
        for cost, b in zip(ev.costs, sizes, strict=True):
            c = np.nan_to_num(np.asarray(cost, np.float64), nan=np.inf)  # a failed run: worst
            order = np.argsort(-c if self.pick == "worst" else c, kind="stable")
            out.append(tuple(sorted(int(i) for i in order[:min(self.count, b)])))
        return tuple(out)

    def covers(self, objective) -> bool:
        """Whether the subset is the whole objective (no task has more than ``count``)."""
        return all(t.scenarios.size <= self.count for t in objective.tasks)

    def __call__(self, objective, u0):
        return objective.take(self.keep(objective, u0))
