"""Randomised smoothing of a rough loss: first- and zeroth-order gradient estimates from one
vmapped batch, blended by inverse variance (Suh, Simchowitz, Zhang, Tedrake, ICML 2022).

The loss of a quantised closed loop is piecewise constant at the encoder's count scale; its
expectation under small Gaussian perturbations ``u + σε`` of the parameters (and over the dither
draws and noise seeds the scenario batch already holds) is smooth. Two unbiased-in-principle
estimates of that expectation's gradient come from the same ``2S`` antithetic points:

- first order  ``g₁ = mean_i ½(∇L(u + σεᵢ) + ∇L(u − σεᵢ))`` (the AD gradient, averaged);
- zeroth order ``g₀ = mean_i (L(u + σεᵢ) − L(u − σεᵢ)) / (2σ) · εᵢ`` (antithetic).

``g₁`` has low variance but is biased where the loss jumps (AD sees no jump); ``g₀`` sees the
jumps but is noisy. The blend ``α g₁ + (1 − α) g₀`` with ``α = V₀ / (V₀ + V₁)`` (V the trace of
each estimate's covariance, from the sample) minimises the variance; when the two disagree by
more than ``guard`` standard deviations of their difference the first-order one is taken to be
biased and ``α = 0`` (the paper's bias check). :class:`SmoothedGradient` reports both estimates,
α and their cosine, so a log shows where AD can be trusted.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

BLENDS = ("inverse-variance", "first", "zeroth")


class SmoothedGradient(NamedTuple):
    """One smoothed estimate at ``u`` (k parameters).

    loss: mean loss over the finite perturbed points (the smoothed loss); grad (k,): the blend;
    first_order, zeroth_order (k,); weight: α on the first-order estimate; cosine between the
    two estimates; var_first, var_zero: trace of each estimate's covariance; n_finite: pairs
    whose two losses and gradients are finite (only those are used).
    """

    loss: Any
    grad: Any
    first_order: Any
    zeroth_order: Any
    weight: Any
    cosine: Any
    var_first: Any
    var_zero: Any
    n_finite: Any


class Smoothing(NamedTuple):
    """Options of a smoothed gradient tuner (see :func:`smoothed_gradient`): sigma (std of the
    perturbations, in u), samples (antithetic pairs), blend, guard."""

    sigma: float = 0.05
    samples: int = 8
    blend: str = "inverse-variance"
    guard: float = 3.0

    def check(self) -> Smoothing:
        check_smoothing(self.sigma, self.samples, self.blend, self.guard)
        return self


def check_smoothing(sigma: float, samples: int, blend: str, guard: float) -> None:
    """``ValueError`` naming the bad argument of :func:`smoothed_gradient`."""
    if not (isinstance(sigma, (int, float)) and 0 < sigma < math.inf):
        raise ValueError(f"smoothing sigma must be a finite number > 0 (in u); got {sigma!r}")
    if not (isinstance(samples, int) and samples >= 2):
        raise ValueError(f"smoothing samples must be an integer ≥ 2 (antithetic pairs); "
                         f"got {samples!r}")
    if blend not in BLENDS:
        raise ValueError(f"blend must be one of {', '.join(BLENDS)}; got {blend!r}")
    if not (guard > 0):
        raise ValueError(f"guard must be > 0 standard deviations; got {guard!r}")


def _mean_and_var(rows, w, n):
    """Masked mean ``(k,)`` of ``rows`` ``(S, k)`` and the trace of the mean's covariance."""
    mean = jnp.sum(rows * w[:, None], axis=0) / n
    dev = (rows - mean) * w[:, None]
    var = jnp.sum(dev * dev) / jnp.maximum(n - 1.0, 1.0) / n
    return mean, var


def smoothed_gradient(value_and_grad_fn, u, key, *, sigma: float = 0.05, samples: int = 8,
                      blend: str = "inverse-variance", guard: float = 3.0) -> SmoothedGradient:
    """Blended first/zeroth-order gradient of the σ-smoothed loss at ``u`` (pure, jit-able).

    Args:
        value_and_grad_fn: ``u (k,) -> (loss, grad (k,))``, vmapped over the points.
        u: ``(k,)`` unconstrained parameters; key: PRNG key of the perturbations.
        sigma: perturbation std in u; samples: antithetic pairs S (2S evaluations).
        blend: "inverse-variance" (default), "first" or "zeroth" (α = 1 or 0).
        guard: bias check: ``‖g₁ − g₀‖ > guard·√(V₀ + V₁)`` sets α = 0.
    """
    check_smoothing(sigma, samples, blend, guard)
    eps = jax.random.normal(key, (samples, u.shape[0]), u.dtype)
    points = jnp.concatenate([u + sigma * eps, u - sigma * eps])
    losses, grads = jax.vmap(value_and_grad_fn)(points)
    lp, lm = losses[:samples], losses[samples:]
    gp, gm = grads[:samples], grads[samples:]
    ok = (jnp.isfinite(lp) & jnp.isfinite(lm) & jnp.all(jnp.isfinite(gp), axis=1)
          & jnp.all(jnp.isfinite(gm), axis=1))
    w = ok.astype(u.dtype)
    n = jnp.sum(w)
    safe = lambda a: jnp.where(jnp.isfinite(a), a, 0.0)  # noqa: E731
    fo_rows = 0.5 * (safe(gp) + safe(gm))
    zo_rows = (safe(lp) - safe(lm))[:, None] / (2.0 * sigma) * eps
    g1, v1 = _mean_and_var(fo_rows, w, n)
    g0, v0 = _mean_and_var(zo_rows, w, n)
    if blend == "first":
        alpha = jnp.ones((), u.dtype)
    elif blend == "zeroth":
        alpha = jnp.zeros((), u.dtype)
    else:
        alpha = v0 / jnp.maximum(v0 + v1, 1e-300)
        diff = jnp.sqrt(jnp.sum((g1 - g0) ** 2))
        alpha = jnp.where(diff > guard * jnp.sqrt(v0 + v1), 0.0, alpha)
    grad = alpha * g1 + (1.0 - alpha) * g0
    cos = jnp.sum(g1 * g0) / jnp.maximum(jnp.linalg.norm(g1) * jnp.linalg.norm(g0), 1e-300)
    loss = jnp.sum(safe(0.5 * (lp + lm)) * w) / n
    nan = jnp.asarray(jnp.nan, u.dtype)
    fail = n < 2  # too few finite pairs for a variance: an explicit non-finite estimate
    pick = lambda x: jnp.where(fail, nan, x)  # noqa: E731
    return SmoothedGradient(pick(loss), jnp.where(fail, nan, grad), g1, g0, pick(alpha),
                            pick(cos), v1, v0, n.astype(jnp.int32))
