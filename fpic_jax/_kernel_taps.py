"""``taps(M)``: M free taps of a weighted sum, a traced parameter vector (free-kernel tuning).

The taps are ``C_ℓ = S·m_ℓ e^{θ_ℓ} / Σ_k m_k e^{θ_k}`` for ``ℓ < M`` (zero beyond), with logits
``θ`` ``(M,)`` (:class:`TapsParams`, the field ``LoopParams.kernel``), the mask
``m_ℓ = [ℓ < min(H, M)]`` and ``S`` the exact kernel's sum over those taps (1 for the normalised
forgetting weights of Eq. 34): positive and normalised by construction, any real θ valid. With
the paper's logits (:func:`taps_logits`) taps(M) is the exact kernel of memory min(H, M). The
sum runs on a ring of M samples padded with the first sample, as the exact kernel's.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ._weights import Ring, ring_init, ring_push_sum, ring_weights


class TapsParams(NamedTuple):
    """Traced parameters of a ``taps(M)`` kernel: ``logits`` ``(M,)`` (any real numbers)."""

    logits: Any


def taps_logits(p, eps, M: int):
    """The paper's kernel as taps(M) logits ``(M,)``: ``θ_ℓ = −p·log((ε+ℓ)/ε)`` (Eq. 34, up to
    a constant; ``θ_0 = 0``). Differentiable in p and ε."""
    dtype = jnp.result_type(p, eps, float)
    ell = jnp.arange(M, dtype=dtype)
    return -p * (jnp.log(eps + ell) - jnp.log(eps))


def taps_second_differences(logits, H=None):
    """``(M − 2,)`` second differences ``θ_{ℓ+1} − 2θ_ℓ + θ_{ℓ−1}`` of taps logits ``(M,)``,
    0 outside the taps in use (``ℓ + 1 < min(H, M)``) when ``H`` is given: the residuals whose
    sum of squares is :func:`taps_roughness`."""
    d2 = logits[2:] - 2.0 * logits[1:-1] + logits[:-2]
    if H is None:
        return d2
    ell = jnp.arange(2, logits.shape[-1], dtype=jnp.result_type(float))
    return jnp.where(ell < H, d2, 0.0)


def taps_roughness(logits, H=None):
    """Second-difference roughness ``Σ_ℓ (θ_{ℓ+1} − 2θ_ℓ + θ_{ℓ−1})²`` of taps logits ``(M,)``
    (over the taps in use, ``ℓ + 1 < min(H, M)``, when ``H`` is given): a smoothness cost term
    for free-kernel tuning, 0 for logits linear in ℓ (a geometric kernel)."""
    return jnp.sum(taps_second_differences(logits, H) ** 2)


def taps_from_logits(logits, H, total=1.0):
    """``(M,)`` taps ``C_ℓ`` of the logits (masked ``ℓ < H``, summing to ``total``)."""
    M = logits.shape[-1]
    mask = jnp.arange(M, dtype=jnp.result_type(logits)) < H
    z = jnp.where(mask, logits, -jnp.inf)
    c = jnp.where(mask, jax.nn.softmax(z), 0.0)
    return total * c


@dataclasses.dataclass(frozen=True)
class Taps:
    """``taps(M)``: M free taps (see :mod:`fpic_jax._kernel_taps`); ``M ≤ h_max``."""

    M: int = 16
    name: str = "taps"
    traced = True  #: reads ``LoopParams.kernel`` (:class:`TapsParams`)

    def __post_init__(self):
        if isinstance(self.M, bool) or not isinstance(self.M, int) or self.M < 1:
            raise ValueError(f"taps_M (number of free taps) must be an integer ≥ 1; got {self.M!r}")

    def default_params(self, law) -> TapsParams:
        """The logits that reproduce ``law`` (the exact kernel) up to M taps."""
        return TapsParams(law.logits(self.M))

    def check_params(self, kernel_params, h_max: int) -> None:
        """``ValueError`` unless ``kernel_params`` is a :class:`TapsParams` with ``(M,)`` logits
        (leading batch axes allowed) and ``M ≤ h_max``."""
        if self.M > h_max:
            raise ValueError(f"taps_M (number of free taps) must be in [1, h_max={h_max}]; "
                             f"got {self.M}: raise h_max")
        logits = getattr(kernel_params, "logits", None)
        if not isinstance(kernel_params, TapsParams) or logits is None:
            raise ValueError(
                f"kernel=taps({self.M}) reads LoopParams.kernel = TapsParams(logits=(M,)); got "
                f"{type(kernel_params).__name__} (fj.default_kernel_params(loop, control) "
                "builds the paper's logits)"
            )
        if jnp.shape(logits)[-1:] != (self.M,):
            raise ValueError(f"kernel.logits must have shape ({self.M},) for taps({self.M}); got "
                             f"shape {jnp.shape(logits)}")

    def init(self, h_max, n, dtype) -> Ring:
        return ring_init(self.M, n, dtype)

    def weights(self, law, h_max, kernel_params=()):
        """The ``(M,)`` taps ``C_ℓ`` of the logits (``prepare``'s, before their ring form)."""
        self.check_params(kernel_params, h_max)
        H = jnp.minimum(law.H, self.M)
        logits = jnp.asarray(kernel_params.logits)
        return taps_from_logits(logits, H, law.total(H))

    def prepare(self, law, h_max, kernel_params=()):
        return ring_weights(self.weights(law, h_max, kernel_params))

    def residual_values(self, h_max: int, width: int) -> int:
        """Values the reverse pass saves per step: the M-tap window and its weights."""
        return self.M * (width + 1)

    def push_sum(self, aux, state: Ring, x, i, first):
        return ring_push_sum(state, aux, x, i, first)
