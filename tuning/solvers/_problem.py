"""A :class:`Problem`: an objective with the compiled functions that solvers call on it.

Every compilation goes through :meth:`Problem.compile` (or :meth:`Problem.batch`), which times
it, so that :func:`tuning.minimise` can keep compilation out of the run's clock whenever it
happens (a staged run compiles its second solver when it switches to it).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable

import jax
import jax.numpy as jnp
import numpy as np

from .. import _distributed as dist
from .._objective import Objective


class _Timer:
    """Seconds spent compiling, shared by a problem and the problems derived from it."""

    def __init__(self):
        self.seconds = 0.0


class Problem:
    """``objective`` and its compiled functions (cached per key, compile time counted).

    Attributes:
        objective: the :class:`tuning.Objective`.
        compile_seconds: total compile time of this problem and those derived from it [s].
        label: the progress meter's name of a run on it (None: ``tune <solver>``).
    """

    label: str | None = None

    def __init__(self, objective: Objective, timer: _Timer | None = None):
        self.objective = objective
        self._timer = timer or _Timer()
        self._cache: dict[Hashable, Callable] = {}

    @property
    def compile_seconds(self) -> float:
        return self._timer.seconds

    @property
    def space(self):
        """The objective's :class:`tuning.ParamSpace`."""
        return self.objective.space

    @property
    def size(self) -> int:
        """The number of tuned parameters k."""
        return self.space.size

    def derive(self, objective: Objective) -> Problem:
        """A problem on another objective whose compile time counts with this one's."""
        return Problem(objective, self._timer)

    def memo(self, key: Hashable, build: Callable[[], object]):
        """``build()`` once per ``key`` (e.g. an objective derived from this one), timed as
        compilation (building one may compile)."""
        if key not in self._cache:
            t0 = time.perf_counter()
            self._cache[key] = build()
            self._timer.seconds += time.perf_counter() - t0
        return self._cache[key]

    def start(self, values0) -> tuple[np.ndarray, tuple[str, ...]]:
        """``(u0, moved)``: ``values0`` (default: the objective's base values) in the
        unconstrained space, moved inside the bounds where needed."""
        space = self.space
        if values0 is None:
            values0 = space.initial(self.objective.base_knobs[0])
        return space.initial_u(np.asarray(values0, dtype=np.float64))

    def values(self, u) -> dict[str, float]:
        """The parameter values ``{name: value}`` [their units] at ``u`` (a result's
        ``values``)."""
        space = self.space
        return space.as_dict(space.to_values(u))

    def compile(self, key: Hashable, fn: Callable, *examples) -> Callable:
        """``jax.jit(fn)`` compiled for ``examples`` once per ``key`` (timed)."""
        if key not in self._cache:
            t0 = time.perf_counter()
            self._cache[key] = jax.jit(fn).lower(*examples).compile()
            self._timer.seconds += time.perf_counter() - t0
        return self._cache[key]

    def batch(self, popsize: int) -> Callable[[np.ndarray], np.ndarray]:
        """``f(U (popsize, k)) -> losses (popsize,)`` (numpy), the vmapped objective compiled
        once per population size; on several processes each evaluates its block."""
        key = ("batch", int(popsize))
        if key not in self._cache:
            t0 = time.perf_counter()
            U0 = jnp.zeros((int(popsize), self.size), jnp.float64)
            compiled = dist.batch_evaluator(jax.vmap(self.objective.value), U0)
            self._cache[key] = lambda U: np.asarray(compiled(jnp.asarray(U, jnp.float64)),
                                                    dtype=np.float64)
            self._timer.seconds += time.perf_counter() - t0
        return self._cache[key]


class HostProblem(Problem):
    """A problem given as a host batch function ``batch_loss(U (P, k)) -> (P,)`` over a
    :class:`tuning.ParamSpace` (no objective: the black-box solvers only), e.g. to run our
    solvers on your own function or to test them on a cheap one."""

    def __init__(self, batch_loss: Callable, space, values0):
        super().__init__(None)
        self._batch, self._space, self._values0 = batch_loss, space, values0

    @property
    def space(self):
        return self._space

    def start(self, values0):
        v = self._values0 if values0 is None else values0
        return self._space.initial_u(np.asarray(v, dtype=np.float64))

    def batch(self, popsize):
        return lambda U: np.asarray(self._batch(np.asarray(U)), dtype=np.float64)

    def derive(self, objective):
        raise ValueError("a HostProblem has no objective to derive from")
