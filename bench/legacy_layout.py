"""The weighted sums' state in the layout before issue 22, kept as a reference: kernels identical
to the library's ``Exact``, ``Soe`` and ``Taps`` but for their state's layout, the rings as
``(h_max, n)`` (read as ``window @ buf``) and the soe state as ``(K, n)`` (the code of commit
2c306b6, verbatim). ``tests/test_kernel_layout.py`` compares the library against them and
``bench/bench_layout.py`` times both in one process.
"""

import dataclasses

import jax
import jax.numpy as jnp

import fpic_jax as fj
from fpic_jax import Ring, SoeState

__all__ = ["OldExact", "OldSoe", "OldTaps"]


def _old_ring(h_max, n, dtype):
    return Ring(jnp.zeros((h_max, n), dtype), jnp.zeros((n,), dtype))


def _old_push(ring, x, i, first):
    """The old ``ring_push``: step i's sample written as row ``i mod h_max``."""
    buf = jax.lax.dynamic_update_slice(ring.buf, x[None].astype(ring.buf.dtype),
                                       (i % ring.buf.shape[0], jnp.zeros_like(i)))
    return Ring(buf, jnp.where(first, x, ring.first))


def _old_exact_sum(aux, ring, x, i, first):
    """The old ``ring_push`` + ``ring_weighted_sum``: ``window @ buf`` over rows."""
    ring = _old_push(ring, x, i, first)
    h = ring.buf.shape[0]
    window = jax.lax.dynamic_slice(aux.doubled, (h - 1 - i % h,), (h,))
    return ring, window @ ring.buf + aux.tail[jnp.minimum(i, h - 1)] * ring.first


@dataclasses.dataclass(frozen=True)
class OldExact(fj.Exact):
    def init(self, h_max, n, dtype):
        return _old_ring(h_max, n, dtype)

    push_sum = staticmethod(_old_exact_sum)


@dataclasses.dataclass(frozen=True)
class OldTaps(fj.Taps):
    def init(self, h_max, n, dtype):
        return _old_ring(self.M, n, dtype)

    push_sum = staticmethod(_old_exact_sum)


@dataclasses.dataclass(frozen=True)
class OldSoe(fj.Soe):
    def init(self, h_max, n, dtype):
        return SoeState(_old_ring(h_max + 1, n, dtype), jnp.zeros((self.K, n), dtype))

    def push_sum(self, aux, state, x, i, first):
        ring = _old_push(state.ring, x, i, first)
        d = i - aux.H
        row = jax.lax.dynamic_slice_in_dim(ring.buf, jnp.maximum(d, 0) % ring.buf.shape[0], 1, 0)
        delayed = jnp.where(d < 0, ring.first, row[0])
        x = x.astype(state.s.dtype)
        s = jnp.where(first, aux.geo[:, None] * x[None, :],
                      aux.rates[:, None] * state.s + x[None, :]
                      - aux.rates_H[:, None] * delayed[None, :])
        return SoeState(ring, s), aux.weights @ s
