"""What a solver is to :func:`tuning.minimise`: ``init``, ``step``, ``terminate``, ``final``.

A solver is a frozen dataclass of options, checked at construction (``ValueError`` naming the
option and its range), and owns its stopping rule (``terminate``). Its state is whatever it
needs between steps and must pickle (numpy/JAX arrays, optax states, a CMA-ES engine): the
driver checkpoints it. Each step reports a :class:`Step`: the best point it evaluated and its
loss, how many evaluations it made, and its diagnostics; the driver keeps the history, the best
so far, the budget, the progress meter and the checkpoints, the same for every solver.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, NamedTuple

import numpy as np

from ._budget import Budget, Clock
from ._problem import Problem


class Step(NamedTuple):
    """What one solver step (or its ``init``/``final``) evaluated.

    Attributes:
        u: the best point evaluated ``(k,)`` (unconstrained), or None.
        loss: its loss (NaN when no evaluated point was finite).
        evals: objective evaluations made (a population counts each member); a solver's
            evaluation of the start in ``init`` is not counted (0), as it is not timed.
        failed: of those, the evaluations that were not finite (a failed run).
        info: scalar diagnostics for the history (``{"grad_norm": …}``).
        text: a short line for the progress meter.
        comparable: False when ``loss`` is another objective's (a staged run's coarse phase):
            the history keeps it, the best so far does not.
    """

    u: np.ndarray | None
    loss: float
    evals: int = 1
    failed: int = 0
    info: dict[str, Any] = {}
    text: str = ""
    comparable: bool = True


def as_steps(out) -> list[Step]:
    """A solver's report (a :class:`Step`, a list of them or None) as a list."""
    if out is None:
        return []
    return [out] if isinstance(out, Step) else list(out)


def tagged(out, **info) -> list[Step]:
    """A solver's report (see :func:`as_steps`) with ``info`` added to every step's (e.g. the
    phase of a composed solver)."""
    return [s._replace(info={**s.info, **info}) for s in as_steps(out)]


def fmt(x) -> str:
    """A number for a progress line (4 significant digits)."""
    return format(float(x), ".4g")


@dataclasses.dataclass(frozen=True)
class AbstractSolver(abc.ABC):
    """The base of every solver (see the module docstring)."""

    @property
    def name(self) -> str:
        """The solver's name in results and progress lines."""
        return type(self).__name__.lower()

    @abc.abstractmethod
    def init(self, problem: Problem, u0: np.ndarray, seed: int,
             budget: Budget) -> tuple[Any, Step | None]:
        """The state at ``u0``, and the evaluation of ``u0`` if the solver made one."""

    @abc.abstractmethod
    def step(self, problem: Problem, state: Any, clock: Clock) -> tuple[Any, Step]:
        """One update; ``clock``: the run so far (a staged solver switches phases by it)."""

    def terminate(self, state: Any) -> bool:
        """Whether the solver has converged or stalled (the budget aside)."""
        return False

    def final(self, problem: Problem, state: Any) -> Step | None:
        """An evaluation after the last step (e.g. of a gradient method's last iterate)."""
        return None

    def stats(self, state: Any) -> dict[str, Any]:
        """Solver-specific figures of the run (rejected steps, restarts, ...)."""
        return {}
