"""The budget of a run: a number of solver steps and/or wall seconds after compilation."""

from __future__ import annotations

import dataclasses
import math
import numbers


@dataclasses.dataclass(frozen=True)
class Budget:
    """Stop after ``steps`` solver steps or ``seconds`` of wall time, whichever comes first.

    A step is one solver update: a gradient step, a least-squares step, one population of a
    black-box search. The clock counts from the first step; compilation is excluded (and
    reported as ``TuneResult.compile_time``), so solvers compare at equal run time.

    Attributes:
        steps: integer ≥ 1, or None (no step limit).
        seconds: wall seconds > 0, or None (no time limit). At least one of the two.
    """

    steps: int | None = None
    seconds: float | None = None

    def __post_init__(self):
        if self.steps is not None and not (isinstance(self.steps, numbers.Integral)
                                           and not isinstance(self.steps, bool)
                                           and self.steps >= 1):
            raise ValueError(f"steps must be an integer ≥ 1; got {self.steps!r}")
        if self.seconds is not None and not (isinstance(self.seconds, numbers.Real)
                                             and math.isfinite(self.seconds)
                                             and self.seconds > 0):
            raise ValueError(f"time_budget must be a number of seconds > 0; got "
                             f"{self.seconds!r}")
        if self.steps is None and self.seconds is None:
            raise ValueError("give a budget: steps and/or time_budget")

    def allows(self, step: int, seconds: float) -> bool:
        """Whether a run that has taken ``step`` steps in ``seconds`` may take another."""
        return ((self.steps is None or step < self.steps)
                and (self.seconds is None or seconds < self.seconds))

    def left(self, spent: Clock) -> Budget:
        """What is left of this budget after ``spent`` (at least 1 step and 1 ns)."""
        steps = None if self.steps is None else max(1, self.steps - spent.steps)
        seconds = None if self.seconds is None else max(self.seconds - spent.seconds, 1e-9)
        return Budget(steps, seconds)

    def share(self, fraction: float) -> Budget:
        """``fraction`` of this budget (steps rounded, at least 1), e.g. a phase of a staged
        run."""
        steps = None if self.steps is None else max(1, round(fraction * self.steps))
        seconds = None if self.seconds is None else fraction * self.seconds
        return Budget(steps, seconds)


@dataclasses.dataclass(frozen=True)
class Clock:
    """Where a run stands: ``steps`` taken and ``seconds`` spent (compilation excluded)."""

    steps: int = 0
    seconds: float = 0.0

    def since(self, start: Clock) -> Clock:
        return Clock(self.steps - start.steps, self.seconds - start.seconds)
