"""Robust aggregation of per-scenario costs ``(B,)`` into one scalar."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from fpic_jax import AGGREGATIONS


def aggregate(costs, how: str = "mean", *, temperature: float = 0.05, alpha: float = 0.5):
    """Aggregate ``costs`` ``(B,)`` over scenarios.

    * ``"mean"``: the expectation over the batch;
    * ``"smooth_max"``: log-mean-exp ``T·log(mean exp(J/T))``, between the mean and the max
      (→ max as T → 0); ``temperature`` T in the costs' units;
    * ``"cvar"``: CVaR_α, the mean of the worst ``ceil((1 − α)·B)`` costs (α ∈ [0, 1));
    * ``"max"``: the worst case (sub-gradient).

    A NaN cost (a failed run) propagates: the caller rejects the step.
    """
    costs = jnp.asarray(costs)
    if how == "mean":
        return jnp.mean(costs)
    if how == "smooth_max":
        m = jax.lax.stop_gradient(jnp.max(costs))
        m = jnp.where(jnp.isfinite(m), m, 0.0)
        return m + temperature * jnp.log(jnp.mean(jnp.exp((costs - m) / temperature)))
    if how == "cvar":
        k = max(1, math.ceil((1.0 - alpha) * costs.shape[0] - 1e-9))
        worst = jnp.sort(costs)[costs.shape[0] - k :]
        return jnp.mean(worst)
    if how == "max":
        return jnp.max(costs)
    raise ValueError(f"aggregation must be one of {', '.join(AGGREGATIONS)}; got {how!r}")


def check_aggregation(how: str, temperature: float, alpha: float) -> None:
    """``ValueError`` naming the bad setting (before anything runs)."""
    if how not in AGGREGATIONS:
        raise ValueError(f"aggregation must be one of {', '.join(AGGREGATIONS)}; got {how!r}")
    if not (math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature (smooth_max) must be > 0; got {temperature!r}")
    if not (0.0 <= alpha < 1.0):
        raise ValueError(f"alpha (cvar) must be in [0, 1); got {alpha!r}")
