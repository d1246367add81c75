"""A :class:`LeastSquaresProblem`: residuals and their Jacobian, without an objective, for
:class:`tuning.LevenbergMarquardt` under :func:`tuning.minimise` (identification's
multiple-shooting fit is one).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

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
        ``options``, compiled once per options (timed as compilation). A subclass may give
        functions it compiled itself (e.g. shared by problems of one structure)."""
        key = tuple(sorted(options.items()))
        kernel = self.memo(("lsq-kernel", key), lambda: self.kernel(options))
        u = jnp.asarray(u0, jnp.float64)
        init = self.compile(("lsq-init", key), kernel.init, u)
        update = self.compile(("lsq-update", key), kernel.update, init(u))
        return init, update

    def batch(self, popsize):
        raise ValueError("a LeastSquaresProblem is solved by tuning.LevenbergMarquardt only")

    def derive(self, objective):
        raise ValueError("a LeastSquaresProblem has no objective to derive from")
