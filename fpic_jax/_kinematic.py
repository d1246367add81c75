"""Kinematic blocks: each turns the measured error into a desired acceleration q̈^Des(t_i).

A block is a static (hashable) object with three pure functions:
``init(n, h_max, dtype) -> state``, ``prepare(params, dt, h_max) -> aux`` (per-run constants such as
the forgetting weights, computed once outside the scan) and
``step(params, aux, state, inp, dt) -> (state, qdd_des)`` (contract: :class:`fpic_jax.Block`).
A block with a weighted sum (WS, WSPD, FO-CTC) has a ``kernel`` field (:mod:`._kernels`:
``Exact()``, the default and today's ring buffer; ``Soe(K)``; ``Taps(M)``) that computes it;
its ``prepare`` then takes the kernel's traced parameters too (``kernel_params``, the field
``LoopParams.kernel``), passed by :func:`prepare_block`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp

from ._kernels import EXACT, FractionalLaw, PowerLaw, kernel_label


class BlockInput(NamedTuple):
    """What a block sees at step i (all ``(n,)`` but ``i`` and ``first``).

    Attributes:
        e, ed: measured error q^N − q and its rate q̇^N − q̇ at t_i.
        q: measured position at t_i.
        q_nom_next: q^N(t_{i+1}) (WS block).
        qdd_nom: q̈^N(t_i).
        i: step index (int32).
        first: True at i = 0 (histories then hold the first sample everywhere).
    """

    e: Any
    ed: Any
    q: Any
    q_nom_next: Any
    qdd_nom: Any
    i: Any
    first: Any


class PIDState(NamedTuple):
    e_int: Any  #: left-rectangle integral δt·Σ_{k<i} e_k, (n,)


class WSState(NamedTuple):
    e: Any  #: the kernel's state of past errors (exact: a Ring)
    q_prev: Any  #: (n,) measured q(t_{i−1})


class WSPDState(NamedTuple):
    hist: Any  #: the kernel's state of past [e, ė] side by side (exact: a Ring of (2n, h_max))


class FOCTCState(NamedTuple):
    e_int: Any
    ed: Any  #: the kernel's state of past error rates (exact: a Ring)


class _Kernelled:
    """Shared by the blocks with a weighted sum: the kernel's traced parameters and label."""

    def history_width(self, n: int) -> int:
        """Size of the summed signal per step (n; WSPD: 2n)."""
        return n

    @property
    def label(self) -> str:
        """``"wspd"``, ``"wspd/soe(48)"``."""
        return self.name if self.kernel == EXACT else f"{self.name}/{kernel_label(self.kernel)}"

    def default_kernel_params(self, params, dt, h_max):
        """The kernel's default traced parameters (``()``; taps: the paper's logits)."""
        make = getattr(self.kernel, "default_params", None)
        return () if make is None else make(self.law(params, dt))


@dataclasses.dataclass(frozen=True)
class PID:
    """Eq. 5: q̈^Des = q̈^N + Λ³·e_int + 3Λ²·e + 3Λ·ė."""

    name: str = "pid"

    def init(self, n, h_max, dtype):
        return PIDState(jnp.zeros((n,), dtype))

    def prepare(self, params, dt, h_max):
        return None

    def step(self, params, aux, state, inp: BlockInput, dt):
        L = params.Lambda
        qdd = inp.qdd_nom + L**3 * state.e_int + 3 * L**2 * inp.e + 3 * L * inp.ed
        return PIDState(state.e_int + dt * inp.e), qdd


@dataclasses.dataclass(frozen=True)
class WS(_Kernelled):
    """Eq. 12–13: e^Des(t_{i+1}) = e_i − δtΛ·ΣC_ℓ e_{i−ℓ}; q̈^Des by a second difference."""

    name: str = "ws"
    kernel: Any = EXACT

    def law(self, params, dt):
        return PowerLaw(params.p, params.eps, params.H)

    def init(self, n, h_max, dtype):
        return WSState(self.kernel.init(h_max, n, dtype), jnp.zeros((n,), dtype))

    def prepare(self, params, dt, h_max, kernel_params=()):
        return self.kernel.prepare(self.law(params, dt), h_max, kernel_params)

    def step(self, params, w, state, inp: BlockInput, dt):
        e_hist, e_sum = self.kernel.push_sum(w, state.e, inp.e, inp.i, inp.first)
        q_prev = jnp.where(inp.first, inp.q, state.q_prev)
        e_des_next = inp.e - dt * params.Lambda * e_sum
        q_des_next = inp.q_nom_next - e_des_next
        qdd = (q_des_next - 2.0 * inp.q + q_prev) / dt**2
        return WSState(e_hist, inp.q), qdd


@dataclasses.dataclass(frozen=True)
class WSPD(_Kernelled):
    """Eq. 30b: q̈^N + (λ+Λ)[ė − ΛδtΣC_ℓ ė_{i−ℓ}] + Λλ[e − ΛδtΣC_ℓ e_{i−ℓ}]."""

    name: str = "wspd"
    kernel: Any = EXACT

    def law(self, params, dt):
        return PowerLaw(params.p, params.eps, params.H)

    def history_width(self, n: int) -> int:
        return 2 * n  # [e, ė] side by side

    def init(self, n, h_max, dtype):
        return WSPDState(self.kernel.init(h_max, 2 * n, dtype))

    def prepare(self, params, dt, h_max, kernel_params=()):
        return self.kernel.prepare(self.law(params, dt), h_max, kernel_params)

    def step(self, params, w, state, inp: BlockInput, dt):
        n = inp.e.shape[0]
        x = jnp.concatenate([inp.e, inp.ed])
        hist, sums = self.kernel.push_sum(w, state.hist, x, inp.i, inp.first)
        L, lam = params.Lambda, params.lam
        e_term = inp.e - L * dt * sums[:n]
        ed_term = inp.ed - L * dt * sums[n:]
        qdd = inp.qdd_nom + (lam + L) * ed_term + L * lam * e_term
        return WSPDState(hist), qdd


@dataclasses.dataclass(frozen=True)
class FOCTC(_Kernelled):
    """Eq. 9–10: q̈^N + Λ³e_int + 3Λ²e + 3Λ₂·Σc_ℓ(α)·ė_{i−ℓ} (fractional-order CTC peer)."""

    name: str = "foctc"
    kernel: Any = EXACT

    def law(self, params, dt):
        return FractionalLaw(params.fo_alpha, dt, params.H)

    def init(self, n, h_max, dtype):
        return FOCTCState(jnp.zeros((n,), dtype), self.kernel.init(h_max, n, dtype))

    def prepare(self, params, dt, h_max, kernel_params=()):
        return self.kernel.prepare(self.law(params, dt), h_max, kernel_params)

    def step(self, params, w, state, inp: BlockInput, dt):
        ed_hist, memory = self.kernel.push_sum(w, state.ed, inp.ed, inp.i, inp.first)
        L = params.Lambda
        qdd = inp.qdd_nom + L**3 * state.e_int + 3 * L**2 * inp.e + 3 * params.Lambda2 * memory
        return FOCTCState(state.e_int + dt * inp.e, ed_hist), qdd


BLOCKS = {b.name: b for b in (PID(), WS(), WSPD(), FOCTC())}


def with_kernel(block, kernel):
    """``block`` computing its weighted sum with ``kernel`` (``ValueError`` for a block without
    one, e.g. PID, unless ``kernel`` is the exact one)."""
    if not hasattr(block, "kernel"):
        if kernel == EXACT:
            return block
        raise ValueError(f"kernel={kernel_label(kernel)}: controller {block.name} has no weighted "
                         "sum (kernels apply to ws, wspd, foctc)")
    return dataclasses.replace(block, kernel=kernel)


def block_kernel(block):
    """The block's kernel (``EXACT`` for a block without a weighted sum)."""
    return getattr(block, "kernel", EXACT)


def block_weights(block, params, dt, h_max):
    """The block's ring-kernel weights ``C_ℓ`` (exact ``(h_max,)``, taps ``(M,)``) from
    ``params`` (:class:`~fpic_jax.LoopParams`): what :func:`prepare_block` puts in ring form."""
    kernel = block_kernel(block)
    kp = params.kernel if getattr(kernel, "traced", False) else ()
    return kernel.weights(block.law(params.control, dt), h_max, kp)


def prepare_block(block, params, dt, h_max):
    """``block.prepare`` with the kernel's traced parameters (``params``: the
    :class:`~fpic_jax.LoopParams`) when the block's kernel reads them (taps), else as before."""
    if getattr(block_kernel(block), "traced", False):
        return block.prepare(params.control, dt, h_max, kernel_params=params.kernel)
    return block.prepare(params.control, dt, h_max)


def default_kernel_params(loop, control):
    """``LoopParams.kernel`` for ``loop``'s block kernel and ``control`` (:class:`ControlParams`):
    ``()`` for exact and soe; the paper's logits ``TapsParams((M,))`` for taps(M)."""
    make = getattr(loop.block, "default_kernel_params", None)
    return () if make is None else make(control, loop.dt, loop.h_max)


def ramp_gains(params, step):
    """Gain ramp of Eq. 36: Λ, λ (and the FO-CTC's Λ₂) ← g·tanh(S/S^max), S = step + 1.

    ``ramp_steps = 0`` switches it off.
    """
    on = params.ramp_steps > 0
    s_max = jnp.where(on, params.ramp_steps, 1.0)
    factor = jnp.where(on, jnp.tanh((step + 1) / s_max), 1.0)
    return params._replace(
        Lambda=params.Lambda * factor, lam=params.lam * factor, Lambda2=params.Lambda2 * factor
    )
