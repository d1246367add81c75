"""Reverse mode through a weighted sum without storing its history per step (issue 22):
``ClosedLoop.weights_adjoint``.

A weighted sum ``s_t = Σ_{ℓ<h} c_ℓ x_{max(t−ℓ, 0)}`` differentiated by plain autodiff saves its
whole history (the ring, or soe's K sums) every step, and its reverse pass adds an outer
product into the ring's cotangent every step: O(h·width) memory and work a step. Three pieces
replace that, each exact (the same values, other rounding):

* **The weights.** :func:`weights_adjoint` runs the scan with the weights held constant and a
  zero probe ``δ_t`` ``(width,)`` added to each sum; after the reverse pass
  ``∂L/∂δ_t = ∂L/∂s_t = ḡ_t`` and ``c̄_ℓ = Σ_t ḡ_t · x_{max(t−ℓ, 0)}`` is one correlation of the
  ``(N, width)`` probe cotangents with the pushed samples, by FFT (:func:`correlate_history`).
  soe's weights are those of the kernel it computes (``Soe.weights``), so the same ``c̄`` serves.
* **The history.** :func:`push_window_sum` keeps a ring's cotangent as a ring of the sums'
  cotangents, from which each step's sample cotangent is one dot product; :func:`push_read`
  runs soe's delay line backwards one column at a time.
* **The step.** The rollout rematerialises each step in the reverse pass from its carry
  without the history, packed as one row (``fpic_jax._loop``), the sum (:data:`RING_SUM`) and
  the status flags (:data:`STEP_FLAGS`); only the leaves being differentiated get cotangents
  (symbolic zeros).

A gradient costs about 2.5–3 forward passes, and what a step saves does not depend on H
(``bench/bench_adjoint.py``). Reverse mode only: a ``jax.custom_vjp`` cannot be differentiated
in forward mode (``jax.jvp``, ``jacfwd``), so it is opt-in (``ClosedLoop.weights_adjoint``;
``tuning.Reverse(adjoint="auto")`` turns it on for the tuners).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

#: The name the ring's weighted sum is saved under (``jax.ad_checkpoint.checkpoint_name``): the
#: one value per step, besides the small carry, that the rematerialised step keeps.
RING_SUM = "fpic_ring_sum"
#: The step's status flags (int32), saved likewise: the reverse pass does not recompute the
#: checks (finite record, divergence, saturation) to know which records were masked.
STEP_FLAGS = "fpic_step_flags"


class ProbedWeights(NamedTuple):
    """:class:`~fpic_jax._weights.RingWeights` plus a probe ``(width,)`` added to the sum and the
    weights in forward order, twice (``forward[m] = c_{m mod h}``, ``(2h,)``), which the
    reverse pass reads."""

    doubled: Any
    tail: Any
    probe: Any
    forward: Any


def _slide(doubled, k, h):
    return jax.lax.dynamic_slice(doubled, (h - 1 - k,), (h,))


def _push(buf, x, k):
    return jax.lax.dynamic_update_slice(buf, x[:, None].astype(buf.dtype), (jnp.zeros_like(k), k))


@jax.custom_vjp
def push_window_sum(doubled, forward, buf, x, k):
    """Write ``x`` ``(w,)`` as column ``k`` of the ring ``buf`` ``(w, h)`` and return the new ring
    and ``buf' @ window_k`` (``window_k`` of ``doubled`` ``(2h,)``), the weights held constant.

    The reverse pass keeps the ring's cotangent as a ring of the sums' cotangents: column
    ``j`` holds ``ḡ_t = ∂L/∂s_t`` of the latest step ``t ≡ j (mod h)`` seen so far. The true
    cotangent of the ring, ``Σ_t ḡ_t ⊗ window_t``, is never formed; a step reads what it needs
    from that ring: the pushed sample's cotangent ``x̄_k = Σ_{ℓ<h} c_ℓ ḡ_{t+ℓ}``, one dot product
    with the forward weights (O(w·h), as the forward sum), where plain autodiff adds an outer
    product into the whole ring every step. This is exact as long as the ring's only uses are
    this function's (the rollout cuts the final ring's derivative), and it saves nothing per
    step but ``k``. ``doubled`` and ``forward`` get zero cotangents (the weights' gradient comes
    from :func:`correlate_history`)."""
    buf = _push(buf, x, k)
    return buf, buf @ _slide(doubled, k, buf.shape[1])


def _pws_fwd(doubled, forward, buf, x, k):
    return push_window_sum(doubled, forward, buf, x, k), (forward, k)


def _pws_bwd(res, cotangents):
    forward, k = res
    ring_bar, g = cotangents  # ring_bar: the later steps' sum cotangents, one per column
    h = ring_bar.shape[1]
    ring_bar = _push(ring_bar, g, k)
    x_bar = ring_bar @ jax.lax.dynamic_slice(forward, (h - k,), (h,))  # Σ_ℓ c_ℓ ḡ_{t+ℓ}
    return None, None, ring_bar, x_bar, None  # the weights: constants here


push_window_sum.defvjp(_pws_fwd, _pws_bwd)


@jax.custom_vjp
def push_read(buf, x, k_write, k_read, read):
    """Write ``x`` ``(w,)`` as column ``k_write`` of the ring ``buf`` ``(w, slots)``, then read
    column ``k_read`` (≠ ``k_write``; ``read``: whether the column is used): ``(buf',
    column)``, a delay line of ``d < slots`` steps, sample ``x_j`` read once, at step ``j + d``.

    The reverse pass keeps the ring's cotangent as one pending cotangent per column: the read
    at step ``j + d`` sets ``x_j``'s column, the push at step ``j`` takes it. That is the plain
    transpose, one column at a time and in place, where autodiff's transpose of a dynamic
    slice and update touches the whole ring every step. Exact as long as the ring's only uses
    are this function's (the rollout cuts the final ring's derivative)."""
    buf = _push(buf, x, k_write)
    return buf, jax.lax.dynamic_slice_in_dim(buf, k_read, 1, 1)[:, 0]


def _pr_fwd(buf, x, k_write, k_read, read):
    return push_read(buf, x, k_write, k_read, read), (k_write, k_read, read)


def _pr_bwd(res, cotangents):
    k_write, k_read, read = res
    ring_bar, col_bar = cotangents
    kept = jax.lax.dynamic_slice_in_dim(ring_bar, k_read, 1, 1)[:, 0]
    ring_bar = _push(ring_bar, jnp.where(read, col_bar, kept), k_read)
    x_bar = jax.lax.dynamic_slice_in_dim(ring_bar, k_write, 1, 1)[:, 0]
    return ring_bar, x_bar, None, None, None


push_read.defvjp(_pr_fwd, _pr_bwd)


def correlate_history(g, x, h: int):
    """``c̄`` ``(h,)``: ``c̄_ℓ = Σ_t Σ_j g[t, j]·x[max(t−ℓ, 0), j]`` for ``g``, ``x`` ``(N, w)``
    (samples before step 0 are ``x[0]``, as the ring pads them), by FFT: the channels summed in
    the frequency domain (one inverse transform), a 5-smooth length ≥ N + h − 1 (no
    wrap-around)."""
    N, w = x.shape
    xpad = jnp.concatenate([jnp.broadcast_to(x[:1], (h - 1, w)), x])  # xpad[t+h−1] = x[t]
    L = _smooth_length(N + h - 1)
    G = jnp.fft.rfft(g, L, axis=0)
    X = jnp.fft.rfft(xpad, L, axis=0)
    r = jnp.fft.irfft(jnp.sum(jnp.conj(G) * X, axis=1), L)[:h]  # r[k] = Σ_t g[t]·xpad[t+k]
    return r[::-1]  # ℓ = h − 1 − k


def _smooth_length(n: int) -> int:
    """The smallest m ≥ n whose only prime factors are 2, 3 and 5 (a fast FFT length)."""
    m = n
    while True:
        k = m
        for prime in (2, 3, 5):
            while k % prime == 0:
                k //= prime
        if k == 1:
            return m
        m += 1


def weights_adjoint(run, probe_shape, dtype, h: int):
    """``f(c, args) = run(c, args, 0)[0]`` with ``c̄`` by :func:`correlate_history`.

    ``run(c, args, probes) -> (out, xs)``: the scan with weights ``c`` ``(h,)`` and probes
    ``(N, width)`` added to its sums, returning its outputs and the ``(N, width)`` samples it
    pushed. ``args``' cotangents come from ``jax.vjp`` of ``run`` with ``c`` held constant, taken
    in the leaves of ``args`` that the caller differentiates and in no other (symbolic zeros:
    the constants of a loop, its plant's masses say, get no reverse-pass accumulators).
    """

    def zeros():
        return jnp.zeros(probe_shape, dtype)

    @jax.custom_vjp
    def f(c, args):
        return run(c, args, zeros())[0]

    def fwd(c, args):
        is_primal = lambda z: isinstance(z, CustomVJPPrimal)
        flat, tree = jax.tree_util.tree_flatten(args, is_leaf=is_primal)
        values = [z.value for z in flat]
        moved = tuple(i for i, z in enumerate(flat) if z.perturbed)

        def run_moved(moving, probes):
            leaves = list(values)
            for i, v in zip(moved, moving, strict=True):
                leaves[i] = v
            return run(c.value, tree.unflatten(leaves), probes)

        (out, xs), vjp = jax.vjp(run_moved, [values[i] for i in moved], zeros())

        def cotangents(moving_bar, probes_bar, xs):
            leaves = [None] * len(values)
            for i, v in zip(moved, moving_bar, strict=True):
                leaves[i] = v
            if not c.perturbed:
                return None, tree.unflatten(leaves)
            # a step after a failure has a zero cotangent but may hold NaN: keep it out of the FFT
            xs = jnp.where(jnp.isfinite(xs), xs, 0.0)
            return correlate_history(probes_bar, xs, h).astype(dtype), tree.unflatten(leaves)

        return out, (vjp, xs, jax.tree_util.Partial(cotangents))

    def bwd(res, out_bar):
        vjp, xs, cotangents = res
        out_bar = jax.tree_util.tree_map(_instantiate, out_bar,
                                         is_leaf=lambda z: isinstance(z, SymbolicZero))
        moving_bar, probes_bar = vjp((out_bar, jnp.zeros_like(xs)))
        return cotangents(moving_bar, probes_bar, xs)

    f.defvjp(fwd, bwd, symbolic_zeros=True)
    return f


def _instantiate(z):
    """A symbolic zero cotangent as an array of zeros (others unchanged)."""
    if isinstance(z, SymbolicZero):
        return jnp.zeros(z.shape, z.dtype)
    return z
