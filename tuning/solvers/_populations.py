"""What the population-based solvers share: a generation's :class:`Step`."""

from __future__ import annotations

import numpy as np

from ._solver import Step


def population_step(U, f) -> Step:
    """The best finite member of a generation ``U (P, k)`` with losses ``f (P,)``."""
    f = np.asarray(f, dtype=np.float64)
    ok = np.isfinite(f)
    if not ok.any():
        return Step(None, float("nan"), len(f), len(f))
    i = int(np.argmin(np.where(ok, f, np.inf)))
    return Step(np.array(U[i]), float(f[i]), len(f), int((~ok).sum()),
                text=f"failed={int((~ok).sum())}")
