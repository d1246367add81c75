"""The kernel weights' gradient without storing the history per step (issue 22): a probe and
one FFT correlation.

A ring-buffer weighted sum ``s_t = Σ_{ℓ<h} c_ℓ x_{max(t−ℓ, 0)}`` (:func:`ring_weighted_sum`)
differentiated by plain autodiff saves the whole ring (and the weight window) every step, and
its reverse pass adds an outer product into ``c̄`` every step: O(h·width) memory and work a step.
Instead, :func:`weights_adjoint` runs the scan with the weights held constant and a zero probe
``δ_t`` ``(width,)`` added to each sum; after the reverse pass ``∂L/∂δ_t = ∂L/∂s_t`` and

    c̄_ℓ = Σ_t ∂L/∂s_t · x_{max(t−ℓ, 0)}

is one correlation of the ``(N, width)`` probe cotangents with the ``(N, width)`` pushed
samples, by FFT in O((N + h) log(N + h)·width). Exact (the same sum, other rounding). Reverse
mode only: a ``jax.custom_vjp`` cannot be differentiated in forward mode (``jax.jvp``,
``jacfwd``), so it is opt-in (``ClosedLoop.weights_adjoint``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class ProbedWeights(NamedTuple):
    """:class:`~fpic_jax._weights.RingWeights` plus a probe ``(width,)`` added to the sum."""

    doubled: Any
    tail: Any
    probe: Any


def _slide(doubled, k, h):
    return jax.lax.dynamic_slice(doubled, (h - 1 - k,), (h,))


@jax.custom_vjp
def constant_window_sum(doubled, buf, k):
    """``buf @ window_k`` (``buf`` ``(w, h)``, the window of ``doubled`` ``(2h,)`` at ``k``) with
    the weights held constant: the reverse pass recomputes the window from ``k`` instead of
    saving its h values every step (``doubled``, loop-invariant, is saved once); ``doubled``
    gets a zero cotangent (its gradient comes from :func:`correlate_history`)."""
    return buf @ _slide(doubled, k, buf.shape[1])


def _cws_fwd(doubled, buf, k):
    return constant_window_sum(doubled, buf, k), (doubled, k)


def _cws_bwd(res, g):
    doubled, k = res
    h = doubled.shape[0] // 2
    buf_bar = g[:, None] * _slide(doubled, k, h)[None, :]
    return jnp.zeros_like(doubled), buf_bar, None


constant_window_sum.defvjp(_cws_fwd, _cws_bwd)


def correlate_history(g, x, h: int):
    """``c̄`` ``(h,)``: ``c̄_ℓ = Σ_t Σ_j g[t, j]·x[max(t−ℓ, 0), j]`` for ``g``, ``x`` ``(N, w)``
    (samples before step 0 are ``x[0]``, as the ring pads them), by FFT."""
    N, w = x.shape
    xpad = jnp.concatenate([jnp.broadcast_to(x[:1], (h - 1, w)), x])  # xpad[t+h−1] = x[t]
    L = 1 << int(N + h - 1 - 1).bit_length()  # ≥ N + h − 1: no wrap-around
    G = jnp.fft.rfft(g, L, axis=0)
    X = jnp.fft.rfft(xpad, L, axis=0)
    r = jnp.fft.irfft(jnp.conj(G) * X, L, axis=0)[:h].sum(axis=1)  # r[k] = Σ_t g[t]·xpad[t+k]
    return r[::-1]  # ℓ = h − 1 − k


def weights_adjoint(run, probe_shape, dtype, h: int):
    """``f(c, args) = run(c, args, 0)[0]`` with ``c̄`` by :func:`correlate_history`.

    ``run(c, args, probes) -> (out, xs)``: the scan with weights ``c`` ``(h,)`` and probes
    ``(N, width)`` added to its sums, returning its outputs and the ``(N, width)`` samples it
    pushed. ``args``' cotangents come from ``jax.vjp`` of ``run`` with ``c`` held constant.
    """

    def zeros():
        return jnp.zeros(probe_shape, dtype)

    @jax.custom_vjp
    def f(c, args):
        return run(c, args, zeros())[0]

    def fwd(c, args):
        (out, xs), vjp = jax.vjp(lambda a, p: run(c, a, p), args, zeros())
        return out, (vjp, xs)

    def bwd(res, out_bar):
        vjp, xs = res
        args_bar, probes_bar = vjp((out_bar, jnp.zeros_like(xs)))
        # a step after a failure has a zero cotangent but may hold NaN: keep it out of the FFT
        xs = jnp.where(jnp.isfinite(xs), xs, 0.0)
        return correlate_history(probes_bar, xs, h).astype(dtype), args_bar

    f.defvjp(fwd, bwd)
    return f
