"""Kernels of the weighted sums ``Σ_{ℓ<H} C_ℓ x_{t−ℓ}`` (Eq. 30b, Eq. 12, the FO-CTC's Eq. 9–10).

A kernel is a small frozen dataclass (static structure, hashable), a field of the block that has
the weighted sum (``WSPD(kernel=Soe(48))``; the block is part of :class:`~fpic_jax.ClosedLoop`),
with three pure functions:

* ``init(h_max, n, dtype) -> state``;
* ``prepare(law, h_max, kernel_params) -> aux``: per-run constants from the block's kernel law
  (:class:`PowerLaw` of Eq. 34 or :class:`FractionalLaw` of Eq. 10) and the kernel's traced
  parameters (``LoopParams.kernel``: ``()``, or :class:`~fpic_jax.TapsParams` for ``taps``);
* ``push_sum(aux, state, x, i, first) -> (state, Σ_ℓ C_ℓ x_{i−ℓ})``: push step i's sample
  ``x`` ``(n,)`` and return the sum; history before step 0 is the first sample.

Kernels: :class:`Exact` (the ring buffer, O(H) per step: the reference and the default),
:class:`~fpic_jax.Soe` (``soe(K)``: K windowed exponential sums, O(K) per step) and
:class:`~fpic_jax.Taps` (``taps(M)``: M free taps, traced logits).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import gammaln

from ._kernel_soe import Soe, fractional_nodes, power_law_nodes
from ._kernel_taps import Taps, TapsParams, taps_logits
from ._spec import KERNELS
from ._weights import (
    Ring,
    forgetting_weights,
    fractional_weights,
    ring_init,
    ring_push_sum,
    ring_weights,
)

__all__ = ["KERNEL_NAMES", "Exact", "FractionalLaw", "PowerLaw", "Soe", "Taps", "TapsParams",
           "make_kernel", "soe_order"]


class PowerLaw(NamedTuple):
    """Eq. 34's normalised forgetting weights ``C_ℓ ∝ (ε+ℓ)^−p``, ``ℓ < H`` (traced)."""

    p: Any
    eps: Any
    H: Any

    def taps(self, h_max: int):
        return forgetting_weights(self.p, self.eps, self.H, h_max)

    def total(self, H=None):
        """Σ_{ℓ<H} C_ℓ = 1."""
        return jnp.ones((), jnp.result_type(self.p, self.eps, float))

    def logits(self, M: int):
        return taps_logits(self.p, self.eps, M)

    def soe_nodes(self, K: int):
        return power_law_nodes(self.p, self.eps, self.H, K)


class FractionalLaw(NamedTuple):
    """The FO-CTC's weights (Eq. 9–10) ``c_ℓ = δt^β/Γ(1+β)·((ℓ+1)^β − ℓ^β)``, β = 1 − α."""

    alpha: Any
    dt: Any
    H: Any

    def taps(self, h_max: int):
        return fractional_weights(self.alpha, self.dt, self.H, h_max)

    def total(self, H=None):
        """Σ_{ℓ<H} c_ℓ = δt^β H^β/Γ(1+β) (the cells telescope)."""
        H = self.H if H is None else H
        beta = 1.0 - self.alpha
        return jnp.exp(beta * (jnp.log(self.dt) + jnp.log(H)) - gammaln(1.0 + beta))

    def logits(self, M: int):
        c = fractional_weights(self.alpha, self.dt, M, M)
        return jnp.log(jnp.maximum(c / c[0], 1e-30))

    def soe_nodes(self, K: int):
        return fractional_nodes(self.alpha, self.H, K)


@dataclasses.dataclass(frozen=True)
class Exact:
    """``exact``: the ring buffer of the last h_max samples and the h_max weights (O(H) per step;
    the reference, and the default)."""

    name: str = "exact"

    def init(self, h_max, n, dtype) -> Ring:
        return ring_init(h_max, n, dtype)

    def weights(self, law, h_max, kernel_params=()):
        """The ``(h_max,)`` weights ``C_ℓ`` (``prepare``'s, before their ring form)."""
        return law.taps(h_max)

    def prepare(self, law, h_max, kernel_params=()):
        return ring_weights(self.weights(law, h_max, kernel_params))

    def push_sum(self, aux, state: Ring, x, i, first):
        return ring_push_sum(state, aux, x, i, first)

    def residual_values(self, h_max: int, width: int) -> int:
        """Values the reverse pass saves per step: the window and its weights."""
        return h_max * (width + 1)


#: The kernels by name (``--kernel``, the registry's ``kernel`` choices, in this order).
KERNEL_NAMES = KERNELS
EXACT = Exact()

#: soe_order's table: the largest ℓ1 kernel error Σ_ℓ|ΔC_ℓ| (relative to Σ C_ℓ) of soe(K), measured
#: over p ∈ [0, 4], ε ∈ [1e-3, 10], H ∈ {20, 200, 2000} (Eq. 34) and α_FO ∈ [0, 1] (Eq. 10)
#: by ``python bench/bench_kernels.py --sections table`` (rounded up; the worst case is p = 4,
#: ε = 10, H = 2000; at the default ε = 0.1 the error is 10–100× smaller).
SOE_ERRORS = {16: 8.0e-2, 24: 5.6e-3, 32: 2.1e-4, 40: 5.6e-6, 48: 1.5e-7, 56: 3.3e-9, 64: 2.0e-10,
              72: 1.7e-11}
#: Default tolerance of soe(K) on Σ_ℓ |ΔC_ℓ| (each weighted sum then errs by at most tol·max|x|).
SOE_TOL = 1e-7


def soe_order(tol: float = SOE_TOL) -> int:
    """The smallest K of :data:`SOE_ERRORS` whose measured ℓ1 kernel error is ≤ ``tol``
    (``ValueError`` when no K in the table reaches it)."""
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"soe_tol (kernel tolerance) must be a number > 0; got {tol!r}")
    for K, err in sorted(SOE_ERRORS.items()):
        if err <= tol:
            return K
    best = min(SOE_ERRORS.values())
    raise ValueError(f"soe_tol = {tol:g}: soe reaches {best:g} at best (K = "
                     f"{max(SOE_ERRORS)}); use kernel=exact")


def make_kernel(name: str = "exact", *, soe_K: int | None = None, soe_tol: float | None = None,
                taps_M: int | None = None, H: float | None = None):
    """A kernel by name: ``"exact"``, ``"soe"`` (``soe_K`` exponentials, default
    ``soe_order(soe_tol)``) or ``"taps"`` (``taps_M`` taps, default ``H``)."""
    if name not in KERNEL_NAMES:
        raise ValueError(f"kernel must be one of {', '.join(KERNEL_NAMES)}; got {name!r}")
    if name != "soe" and (soe_K is not None or soe_tol is not None):
        raise ValueError(f"soe_K/soe_tol apply to kernel=soe only (kernel={name})")
    if name != "taps" and taps_M is not None:
        raise ValueError(f"taps_M applies to kernel=taps only (kernel={name})")
    if name == "exact":
        return EXACT
    if name == "soe":
        if soe_K is not None and soe_tol is not None:
            raise ValueError("give soe_K or soe_tol, not both")
        return Soe(int(soe_K) if soe_K is not None else soe_order(
            SOE_TOL if soe_tol is None else soe_tol))
    M = taps_M if taps_M is not None else (int(round(float(H))) if H is not None else None)
    if M is None:
        raise ValueError("kernel=taps needs taps_M (number of free taps)")
    return Taps(int(M))


def kernel_label(kernel) -> str:
    """``"exact"``, ``"soe(48)"``, ``"taps(16)"``."""
    if isinstance(kernel, Soe):
        return f"soe({kernel.K})"
    if isinstance(kernel, Taps):
        return f"taps({kernel.M})"
    return kernel.name


def weighted_sums(kernel, law, h_max: int, xs, kernel_params=()):
    """``(N, n)`` weighted sums ``Σ_ℓ C_ℓ x_{t−ℓ}`` of a signal ``xs`` ``(N, n)`` by ``kernel``
    (``law``: its :class:`PowerLaw` / :class:`FractionalLaw`; ``kernel_params``: the kernel's
    traced parameters, :class:`TapsParams` for taps), step by step as a block computes them in
    the loop (the history before the first sample is that sample)."""
    aux = kernel.prepare(law, h_max, kernel_params)

    def body(state, a):
        i, x = a
        return kernel.push_sum(aux, state, x, i, i == 0)

    idx = jnp.arange(xs.shape[0], dtype=jnp.int32)
    return jax.lax.scan(body, kernel.init(h_max, xs.shape[1], xs.dtype), (idx, xs))[1]
