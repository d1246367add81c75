"""``soe(K)``: a weighted sum Σ_{ℓ<H} C_ℓ x_{t−ℓ} as K exactly windowed sums of exponentials.

The kernel data are ``(H, rates r_k ∈ (0, 1], weights w_k)``, ``k < K``; the approximate kernel
is ``C_ℓ = S · Σ_k w_k r_k^ℓ / Z`` for ``ℓ < H`` with ``Z = Σ_k w_k Σ_{ℓ<H} r_k^ℓ`` (exact
normalisation; ``r_k = 1`` gives H) and S the exact kernel's own sum (1 for the normalised
forgetting weights of Eq. 34, ``δt^β H^β/Γ(1+β)`` for the FO-CTC's). Each state
``s_k = Σ_{ℓ<H} r_k^ℓ x_{t−ℓ}`` obeys

    s_k ← r_k·s_k + x_t − r_k^H·x_{t−H}

(the only approximation is C_ℓ ≈ Σ_k w_k r_k^ℓ), from ``s_k = x_0·Σ_{ℓ<H} r_k^ℓ`` at step 0
(samples before the start are x_0, as the exact ring buffer pads them). The delayed sample
``x_{t−H}`` comes from a ring of raw samples (one read and one write per step), so the per-step
work and the reverse pass's residuals are O(K·n), independent of H.

Rates and weights (:func:`soe_nodes`) come from a trapezoid rule on a logarithmic grid of the
kernel's Laplace representation, e.g. ``(ε+ℓ)^−p = Γ(p)^−1 ∫ s^{p−1} e^{−(ε+ℓ)s} ds`` with
``s = e^u``: node u_j has the rate ``r_j = exp(−e^{u_j})`` and the weight
``h·e^{p u_j − ε e^{u_j}}`` (Γ(p) cancels in the normalisation). Every ingredient is a smooth
function of (p, ε, δt, H) (``grad`` reaches them; H stays traced):

* ``K − 2`` nodes, step ``h = (u_top − u_lo)/(K − 3)``, from ``u_lo = log(DELTA/(H + ε))``
  (below it ``r^ℓ ≈ 1 − ℓe^u`` for every ℓ < H) to ``u_top = log(U_TOP/(1 + ε))`` (above it
  ``r^ℓ < e^−U_TOP`` for ℓ ≥ 1: only ℓ = 0 sees the node);
* the infinitely many nodes below ``u_lo``, summed in closed form (geometric series), become one
  node whose rate matches their first moment; at p = 0 this node has rate 1 and holds all the
  weight: the uniform kernel, exactly;
* the nodes above ``u_top`` become one node of rate ``exp(−TOP_RATE)`` whose weight makes
  ``C_0`` exact (it absorbs the quadrature's error at ℓ = 0 too).

Weights are scaled by ``1 − e^{−κh}`` (κ = p; α for the FO-CTC) so that κ → 0 stays finite; the
scale cancels in the normalisation. How K follows from a tolerance: :func:`fpic_jax.soe_order`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name
from jax.scipy.special import gammaln

from ._adjoint import RING_SUM, push_read
from ._weights import Ring, ring_init, ring_push

#: Upper end of the grid: nodes with (1+ε)e^u > U_TOP have r^ℓ < e^−U_TOP for ℓ ≥ 1.
U_TOP = 40.0
#: The lumped top node's decay rate: r = exp(−TOP_RATE) (it reaches ℓ = 0 only).
TOP_RATE = 60.0
#: Lower end: (H + ε)·e^{u_lo} = DELTA; the lumped lower nodes' error is second order in it.
DELTA = 1e-4
#: Fewest exponentials: the two lumped nodes and two grid nodes.
MIN_K = 4


def _em(kappa, h):
    """``(1 − e^{−κh})/κ`` (→ h at κ = 0), smooth for κ ≥ 0."""
    small = kappa < 1e-8
    k = jnp.where(small, 1.0, kappa)
    return jnp.where(small, h * (1.0 - 0.5 * kappa * h), -jnp.expm1(-k * h) / k)


def geometric_sum(lam, H):
    """``Σ_{ℓ<H} e^{−λℓ} = (1 − e^{−λH})/(1 − e^{−λ})`` (→ H at λ = 0), stable for small λ."""
    small = lam < 1e-12
    safe = jnp.where(small, 1.0, lam)
    ratio = jnp.expm1(-safe * H) / jnp.expm1(-safe)
    return jnp.where(small, H * (1.0 - 0.5 * lam * (H - 1.0)), ratio)


def soe_nodes(kappa, log_phi, c, zero_fn, H, K: int, scale=1.0, shift=0.0):
    """Decay rates ``λ_k = −log r_k`` ``(K,)`` and unnormalised weights ``w_k`` ``(K,)``.

    The kernel is ``∫ g_ℓ(u) du`` with ``g_ℓ = scale·e^{κu}·φ(u)·e^{−ℓe^u}``; ``log_phi(u)``
    is ``log φ`` (``φ ≈ 1 − c·e^u`` as u → −∞), ``zero_fn(h, em)`` the exact ℓ = 0 value times
    ``κ·em = 1 − e^{−κh}``, ``shift`` moves the top end (ε of Eq. 34). ``K ≥ 4`` is static.
    """
    if not isinstance(K, int) or K < MIN_K:
        raise ValueError(f"soe_K (number of exponentials) must be an integer ≥ {MIN_K}; got {K!r}")
    dtype = jnp.result_type(kappa, H, float)
    n_mid = K - 2
    u_lo = jnp.log(DELTA / (H + c))
    u_top = math.log(U_TOP) - jnp.log1p(shift)
    h = (u_top - u_lo) / (n_mid - 1)
    u = u_lo + h * jnp.arange(n_mid, dtype=dtype)
    em = _em(kappa, h)
    scaled = kappa * em  # 1 − e^{−κh}
    w_mid = scale * scaled * h * jnp.exp(kappa * u + log_phi(u))
    # Nodes u_lo − j·h, j ≥ 1: Σ_j e^{κu_j} and Σ_j e^{(κ+1)u_j} in closed form, one node at
    # their mean rate m (first moment), φ ≈ e^{−c·m}.
    q1 = jnp.exp(-(kappa + 1.0) * h)
    m = jnp.exp(u_lo - h) * scaled / (1.0 - q1)
    w_low = scale * h * jnp.exp(kappa * (u_lo - h)) * jnp.exp(-c * m)
    w_top = zero_fn(h, em) - jnp.sum(w_mid) - w_low
    lam = jnp.concatenate([m[None], jnp.exp(u), jnp.full((1,), TOP_RATE, dtype)])
    w = jnp.concatenate([w_low[None], w_mid, w_top[None]])
    return lam, w


def power_law_nodes(p, eps, H, K: int):
    """Nodes of ``(ε+ℓ)^−p`` (Eq. 34): ``κ = p``, ``φ = e^{−εe^u}``, ℓ = 0 value ``Γ(p)ε^−p``."""

    def zero(h, em):
        return jnp.exp(gammaln(1.0 + p) - p * jnp.log(eps)) * em

    return soe_nodes(p, lambda u: -eps * jnp.exp(u), eps, zero, H, K, shift=eps)


def fractional_nodes(alpha, H, K: int):
    """Nodes of the FO-CTC cells ``(ℓ+1)^β − ℓ^β = β∫_0^1 (ℓ+τ)^−α dτ`` (β = 1 − α), i.e.
    ``∫ s^{α−2}(1 − e^{−s}) e^{−ℓs} ds`` scaled by β so that α = 1 (ℓ = 0 only) stays finite;
    ℓ = 0 value ``Γ(α)/(1 − α)``."""

    def log_phi(u):
        return jnp.log(-jnp.expm1(-jnp.exp(u))) - u

    def zero(h, em):
        return jnp.exp(gammaln(1.0 + alpha)) * em

    return soe_nodes(alpha, log_phi, 0.5, zero, H, K, scale=1.0 - alpha)


class SoeState(NamedTuple):
    """``ring``: raw samples (the delay line x_{t−H}), ``s``: ``(n, K)`` exponential sums (K
    innermost: the update and ``s @ weights`` vectorise over K)."""

    ring: Ring
    s: Any


class SoeAux(NamedTuple):
    """Per-run constants of :class:`Soe` (from :meth:`Soe.prepare`), all ``(K,)`` but ``H``."""

    rates: Any  #: r_k
    rates_H: Any  #: r_k^H
    geo: Any  #: Σ_{ℓ<H} r_k^ℓ (the state after a constant history)
    weights: Any  #: S·w_k/Z: the output is s @ weights
    H: Any  #: int32 memory length


class ProbedSoe(NamedTuple):
    """:class:`SoeAux` held constant (``stop_gradient``) plus a probe ``(width,)`` added to the sum
    (``ClosedLoop.weights_adjoint``; the weights' gradient comes from :meth:`Soe.weights`)."""

    rates: Any
    rates_H: Any
    geo: Any
    weights: Any
    H: Any
    probe: Any


def probed_soe(aux: SoeAux, probe) -> ProbedSoe:
    """:class:`ProbedSoe` of ``aux`` (its derivatives cut) and ``probe``."""
    return ProbedSoe(*jax.lax.stop_gradient(tuple(aux)), probe)


@dataclasses.dataclass(frozen=True)
class Soe:
    """``soe(K)``: K exactly windowed exponential sums (see :mod:`fpic_jax._kernel_soe`); the
    default K is ``fj.soe_order()`` (tolerance ``fj.SOE_TOL`` on Σ|ΔC_ℓ|)."""

    K: int = 56
    name: str = "soe"

    def __post_init__(self):
        if isinstance(self.K, bool) or not isinstance(self.K, int) or self.K < MIN_K:
            raise ValueError(f"soe_K (number of exponentials) must be an integer ≥ {MIN_K}; "
                             f"got {self.K!r}")

    def init(self, h_max, n, dtype) -> SoeState:
        # h_max + 1 slots: x_{i−H} (H ≤ h_max) is read after x_i is written, from another slot.
        return SoeState(ring_init(h_max + 1, n, dtype), jnp.zeros((n, self.K), dtype))

    def terms(self, law):
        """``(rates, weights, Z)`` of the spec for ``law`` (weights unnormalised)."""
        lam, w = law.soe_nodes(self.K)
        # Rates rounded to the working dtype first: r^H and Σr^ℓ are those of the rates used.
        r = jnp.exp(-lam)
        lam_used = -jnp.log(r)
        Z = jnp.sum(w * geometric_sum(lam_used, law.H))
        return r, w, Z

    def prepare(self, law, h_max, kernel_params=()) -> SoeAux:
        r, w, Z = self.terms(law)
        lam_used = -jnp.log(r)
        H = law.H
        return SoeAux(r, jnp.exp(-lam_used * H), geometric_sum(lam_used, H),
                      law.total() * w / Z, jnp.round(H).astype(jnp.int32))

    def weights(self, law, h_max, kernel_params=()):
        """The kernel soe(K) computes, ``C_ℓ = S·Σ_k w_k r_k^ℓ / Z`` for ``ℓ < H`` (0 beyond),
        ``(h_max,)``: the sum's exact weights, through which ``ClosedLoop.weights_adjoint``
        differentiates (the states' recursion is this kernel's convolution, exactly)."""
        aux = self.prepare(law, h_max)
        ell = jnp.arange(h_max, dtype=aux.rates.dtype)
        powers = jnp.exp(jnp.log(aux.rates)[:, None] * ell[None, :])  # (K, h_max) r_k^ℓ
        return jnp.where(ell < law.H, aux.weights @ powers, 0.0)

    def residual_values(self, h_max: int, width: int) -> int:
        """Values the reverse pass saves per step: the K states and their products, O(K·n)
        (independent of H: the ring's read and write are linear, nothing of it is saved)."""
        return 2 * self.K * width

    def push_sum(self, aux: SoeAux, state: SoeState, x, i, first):
        """``(state, Σ_ℓ C_ℓ x_{i−ℓ})`` after step ``i``'s sample ``x`` ``(n,)``."""
        # Write x_i, then read x_{i−H} from the updated ring (a true dependency: XLA updates
        # the ring in place, no copy of it per step); before the start the history is x_0.
        slots = state.ring.buf.shape[1]
        d = i - aux.H
        if isinstance(aux, ProbedSoe):  # reverse mode only: the delay line's own reverse pass
            buf, col = push_read(state.ring.buf, x, i % slots, jnp.maximum(d, 0) % slots, d >= 0)
            ring = Ring(buf, jnp.where(first, x, state.ring.first))
        else:
            ring = ring_push(state.ring, x, i, first)
            col = jax.lax.dynamic_slice_in_dim(ring.buf, jnp.maximum(d, 0) % slots, 1, 1)[:, 0]
        delayed = jnp.where(d < 0, ring.first, col)
        x = x.astype(state.s.dtype)
        if isinstance(aux, ProbedSoe):  # weights_adjoint: constants, the sum saved, a probe
            s, total = soe_update(state.s, x, delayed, first, aux)
            return SoeState(ring, s), checkpoint_name(total, RING_SUM) + aux.probe
        s = _update(state.s, x, delayed, first, aux)
        return SoeState(ring, s), s @ aux.weights


def _update(s, x, delayed, first, aux):
    """The states' recursion ``s ← r·s + x − r^H·x_{t−H}`` (``x ⊗ Σr^ℓ`` at the first step)."""
    return jnp.where(
        first,
        x[:, None] * aux.geo[None, :],
        s * aux.rates[None, :] + x[:, None] - delayed[:, None] * aux.rates_H[None, :],
    )


@jax.custom_vjp
def soe_update(s, x, delayed, first, aux):
    """``(s', s' @ weights)`` of :func:`_update` with ``aux`` (:class:`ProbedSoe`) constant.

    The same values; the reverse pass is two small products: ``s̄ = r·s̄'`` and ``(x̄,
    x̄_{t−H}) = s̄' @ [a, b]`` with ``a = 1``, ``b = −r^H`` (``a = Σr^ℓ``, ``b = 0`` at the first
    step), where autodiff reduces each broadcast over K on its own."""
    s = _update(s, x, delayed, first, aux)
    return s, s @ aux.weights


def _soe_update_fwd(s, x, delayed, first, aux):
    return soe_update(s, x, delayed, first, aux), (first, aux)


def _soe_update_bwd(res, cotangents):
    first, aux = res
    s_bar, total_bar = cotangents
    s_bar = s_bar + total_bar[:, None] * aux.weights[None, :]
    a = jnp.where(first, aux.geo, jnp.ones_like(aux.geo))
    x_bar = s_bar @ a
    delayed_bar = jnp.where(first, 0.0, -(s_bar @ aux.rates_H))
    s_prev_bar = jnp.where(first, 0.0, s_bar * aux.rates[None, :])
    return s_prev_bar, x_bar, delayed_bar, None, None  # aux: constants


soe_update.defvjp(_soe_update_fwd, _soe_update_bwd)
