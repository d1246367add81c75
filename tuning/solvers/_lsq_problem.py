"""A :class:`LeastSquaresProblem`: residuals and their Jacobian, without an objective, for
:class:`tuning.LevenbergMarquardt` under :func:`tuning.minimise` (identification's
multiple-shooting fit is one).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .._lsq import LMKernel
from ._problem import Problem


class LeastSquaresProblem(Problem):
    """Minimise ``½‖residuals(u)‖²`` from ``u0``.

    Args:
        residuals: ``u (K,) -> r (m,)``, traceable (a jitted function is fine).
        u0: the default start ``(K,)`` (``minimise(values0=…)`` gives another, as a ``(K,)``
            vector in the same coordinates).
        jacobian: optional ``u (K,) -> J (m, K)`` (e.g. a known block structure); default
            the kernel's own (forward mode or matrix-free, the solver's ``jacobian``).
        values: optional ``u -> {name: value}``, a result's ``values`` (default ``{}``).
        label: the progress meter's name of a run.

    Only :class:`tuning.LevenbergMarquardt` solves it (it has no objective for the others).
    """

    def __init__(self, residuals: Callable, u0, *, jacobian: Callable | None = None,
                 values: Callable[[np.ndarray], Mapping[str, float]] | None = None,
                 label: str = "least squares"):
        super().__init__(None)
        self.residuals, self.jacobian, self._values = residuals, jacobian, values
        self.u0 = np.asarray(u0, np.float64)
        self.label = label

    @property
    def space(self):
        raise ValueError("a LeastSquaresProblem has no parameter space: solve it with "
                         "tuning.LevenbergMarquardt")

    @property
    def size(self) -> int:
        return int(self.u0.size)

    def start(self, values0) -> tuple[np.ndarray, tuple[str, ...]]:
        u = self.u0 if values0 is None else np.asarray(values0, np.float64)
        if u.shape != self.u0.shape:
            raise ValueError(f"values0 must have shape {self.u0.shape}; got {u.shape}")
        return u.copy(), ()

    def values(self, u) -> dict[str, float]:
        return {} if self._values is None else dict(self._values(np.asarray(u)))

    def kernel(self, options: Mapping) -> LMKernel:
        """The kernel of ``options`` (:class:`tuning.LMKernel`'s) on these residuals."""
        return LMKernel(self.residuals, jac=self.jacobian, **options)

    def lm_functions(self, options: Mapping, u0) -> tuple[Callable, Callable]:
        """``(init(u) -> LMState, update(state) -> (LMState, LMInfo))`` of the kernel of
        ``options``. With a ``jacobian``: composed on the host from the given residuals and
        Jacobian (:func:`composed_lm`: no graph holds them twice); without: the kernel's
        update compiled whole once per options (timed as compilation)."""
        key = tuple(sorted(options.items()))
        if self.jacobian is not None:
            return composed_lm(self.residuals, self.jacobian, key)
        kernel = self.memo(("lsq-kernel", key), lambda: self.kernel(options))
        u = jnp.asarray(u0, jnp.float64)
        init = self.compile(("lsq-init", key), kernel.init, u)
        update = self.compile(("lsq-update", key), kernel.update, init(u))
        return init, update

    def batch(self, popsize):
        raise ValueError("a LeastSquaresProblem is solved by tuning.LevenbergMarquardt only")

    def derive(self, objective):
        raise ValueError("a LeastSquaresProblem has no objective to derive from")


@functools.lru_cache(maxsize=8)
def _lm_graphs(options: tuple) -> tuple[Callable, Callable, Callable]:
    """The compiled ``start``, ``propose`` and ``accept`` of the kernel of ``options`` (sorted
    ``(name, value)`` pairs); they hold only the step's linear algebra, so every problem (any
    residuals, any shape) shares them."""
    kernel = LMKernel(_no_residuals, **dict(options))
    return jax.jit(kernel.start), jax.jit(kernel.propose), jax.jit(kernel.accept)


def _no_residuals(u):
    raise AssertionError("composed_lm's kernel never evaluates residuals itself")


def composed_lm(residuals: Callable, jacobian: Callable, options: tuple
                ) -> tuple[Callable, Callable]:
    """``(init, update)`` of :class:`tuning.LMKernel` of ``options`` (sorted ``(name, value)``
    pairs) on ``residuals(u) -> (m,)`` and ``jacobian(u) -> (m, K)``, both already compiled:
    each update calls ``jacobian`` at the state's point, :meth:`LMKernel.propose`, the
    ``residuals`` at the candidate and :meth:`LMKernel.accept`, so the residuals and Jacobian
    are compiled once (shared with whatever else calls them: identification's standard
    errors) and not again inside an update graph. The same steps as the kernel's ``update``
    with ``jac``; the loss is ``½‖r‖²``."""
    start, propose, accept = _lm_graphs(options)

    def init(u):
        u = jax.device_put(np.asarray(u, np.float64))  # no per-shape copy compiled
        return start(u, residuals(u))

    def update(state):
        proposal = propose(state, jacobian(state.u))
        return accept(state, proposal, residuals(proposal.u))

    return init, update
