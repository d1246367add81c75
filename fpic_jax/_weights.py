"""Normalised forgetting weights of the weighted-sum blocks (paper Eq. 34, SPEC §1)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name
from jax.scipy.special import gammaln

from ._adjoint import RING_SUM, push_window_sum


def history_mask(H, h_max: int, dtype=None):
    """``(h_max,)`` boolean mask ``ℓ < H``; ``H`` may be a traced float (integer-valued)."""
    ell = jnp.arange(h_max, dtype=dtype if dtype is not None else jnp.result_type(float))
    return ell < H


def forgetting_weights(p, eps, H, h_max: int):
    """Normalised weights ``C_ℓ = w_ℓ / Σ_k w_k``, ``w_ℓ = ((ε + ℓ)δt)^(−p)``, ``ℓ < H``.

    Args:
        p: forgetting sharpness (≥ 0), scalar, differentiable.
        eps: offset ε > 0 of Eq. 34 (default 0.1).
        H: memory length, ``1 ≤ H ≤ h_max``; entries ``ℓ ≥ H`` are masked to zero.
        h_max: static buffer length.

    Returns:
        ``(h_max,)`` weights, non-negative, decreasing, summing to 1. δt cancels.
    """
    dtype = jnp.result_type(p, eps, float)
    ell = jnp.arange(h_max, dtype=dtype)
    # w_ℓ / w_0 = exp(-p (log(ε+ℓ) - log ε)) ∈ (0, 1]: no overflow for any p ≥ 0.
    rel = jnp.exp(-p * (jnp.log(eps + ell) - jnp.log(eps)))
    w = jnp.where(history_mask(H, h_max, dtype), rel, 0.0)
    return w / jnp.sum(w)


def fractional_weights(alpha, dt, H, h_max: int):
    """Weights of the FO-CTC memory term (paper Eq. 9–10), ``(h_max,)``.

    ``c_ℓ = δt^(1−α)/Γ(2−α) · ((ℓ+1)^(1−α) − ℓ^(1−α))`` is the integral of the Riemann–Liouville
    kernel ``(t−ξ)^(−α)/Γ(1−α)`` over cell ℓ, with ``0^(1−α) := 0`` so that ``α = 1`` gives
    ``c = (1, 0, …)`` (the integer-order derivative). ``α ∈ [0, 1]``; masked for ``ℓ ≥ H``.
    """
    dtype = jnp.result_type(alpha, dt, float)
    ell = jnp.arange(h_max, dtype=dtype)
    beta = 1.0 - alpha
    upper = (ell + 1.0) ** beta
    lower = jnp.where(ell > 0, jnp.where(ell > 0, ell, 1.0) ** beta, 0.0)
    scale = jnp.exp(beta * jnp.log(dt) - gammaln(1.0 + beta))
    return jnp.where(history_mask(H, h_max, dtype), scale * (upper - lower), 0.0)


class Ring(NamedTuple):
    """History of one signal as a ring buffer: ``buf`` ``(n, h_max)``, the history axis innermost
    (column ``i mod h_max`` holds step i; never-written columns are 0), and ``first`` ``(n,)``,
    the first sample. History innermost makes the weighted sum ``buf @ window`` n contiguous dot
    products that vectorise (issue 22; ``bench/bench_layout.py`` times it against the old
    ``(h_max, n)`` ring). Their summation order is XLA's vector-lane order, not ℓ = 0, 1, …:
    a sum may differ from the old layout's in its last bits."""

    buf: Any
    first: Any


class RingWeights(NamedTuple):
    """Per-run constants for :func:`ring_weighted_sum` (from :func:`ring_weights`)."""

    doubled: Any  #: (2·h_max,) reversed weights, twice
    tail: Any  #: (h_max,) tail[i] = Σ_{ℓ>i} c_ℓ


def ring_init(h_max: int, n: int, dtype) -> Ring:
    """An empty ring of ``h_max`` samples of ``(n,)``: ``buf`` ``(n, h_max)`` zeros."""
    return Ring(jnp.zeros((n, h_max), dtype), jnp.zeros((n,), dtype))


def ring_weights(c) -> RingWeights:
    """Precompute the rotated-window form of weights ``c`` ``(h_max,)`` (done once per run)."""
    rev = c[::-1]
    tail = jnp.concatenate([jnp.cumsum(rev)[::-1][1:], jnp.zeros((1,), c.dtype)])
    return RingWeights(jnp.concatenate([rev, rev]), tail)


def ring_push(ring: Ring, x, i, first) -> Ring:
    """Write step ``i``'s sample ``x`` ``(n,)`` as column ``i mod h_max`` (O(n), in place inside
    a scan)."""
    h_max = ring.buf.shape[1]
    buf = jax.lax.dynamic_update_slice(
        ring.buf, x[:, None].astype(ring.buf.dtype), (jnp.zeros_like(i), i % h_max)
    )
    return Ring(buf, jnp.where(first, x, ring.first))


def ring_weighted_sum(ring: Ring, w: RingWeights, i):
    """``Σ_{ℓ<h_max} c_ℓ·x_{i−ℓ}`` with ``x_k = x_0`` for ``k < 0`` (history filled with the first
    sample), in O(h_max) without moving the buffer: the weights window slides instead."""
    h_max = ring.buf.shape[1]
    window = jax.lax.dynamic_slice(w.doubled, (h_max - 1 - i % h_max,), (h_max,))
    return ring.buf @ window + _padding(ring, w, i)


def _padding(ring: Ring, w, i):
    """The weight of the samples before step 0 (the tail past step ``i``) times the first."""
    return w.tail[jnp.minimum(i, ring.buf.shape[1] - 1)] * ring.first


def ring_push_sum(ring: Ring, w, x, i, first):
    """:func:`ring_push` then :func:`ring_weighted_sum`: ``(ring', Σ_ℓ c_ℓ x_{i−ℓ})``.

    With :class:`~fpic_jax._adjoint.ProbedWeights` (``ClosedLoop.weights_adjoint``) the push
    and the sum are one :func:`~fpic_jax._adjoint.push_window_sum` (weights constant, the
    ring's cotangent kept as a ring of the sums' cotangents), the sum is saved for the
    rematerialised step (:data:`~fpic_jax._adjoint.RING_SUM`) and the probe is added; the
    value is the same.
    """
    if not hasattr(w, "probe"):
        ring = ring_push(ring, x, i, first)
        return ring, ring_weighted_sum(ring, w, i)
    buf, s = push_window_sum(w.doubled, w.forward, ring.buf, x, i % ring.buf.shape[1])
    ring = Ring(buf, jnp.where(first, x, ring.first))
    return ring, checkpoint_name(s, RING_SUM) + _padding(ring, w, i) + w.probe
