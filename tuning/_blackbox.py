"""What the black-box solvers (:class:`tuning.CMAES`, :class:`tuning.RandomSearch`) share:
uniform samples of the space and the loss given to a failed candidate."""

from __future__ import annotations

import numpy as np

from ._space import ParamSpace

#: Loss given to a failed candidate (ranked worst by CMA-ES; never the best).
FAILED_LOSS = 1e30


def finite_losses(losses) -> np.ndarray:
    f = np.asarray(losses, dtype=np.float64)
    return np.where(np.isfinite(f), f, FAILED_LOSS)


def sample_uniform(space: ParamSpace, u0, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random unconstrained points ``(n, k)``: uniform in each bounded interval (log-uniform
    for logsigmoid), and ``u0 ± N(0, 1)`` for half-bounded or unbounded parameters."""
    out = np.empty((n, space.size))
    for j, kind in enumerate(space.kinds):
        if kind in ("sigmoid", "logsigmoid"):
            s = rng.uniform(1e-6, 1 - 1e-6, n)
            out[:, j] = np.log(s) - np.log1p(-s)
        else:
            out[:, j] = u0[j] + rng.standard_normal(n)
    return out
