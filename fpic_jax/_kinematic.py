"""Kinematic blocks: each turns the measured error into a desired acceleration q̈^Des(t_i).

A block is a static (hashable) object with three pure functions:
``init(n, h_max, dtype) -> state``, ``prepare(params, dt, h_max) -> aux`` (per-run constants such as
the forgetting weights, computed once outside the scan) and
``step(params, aux, state, inp, dt) -> (state, qdd_des)`` (contract: :class:`fpic_jax.Block`).
Weighted sums run on ring buffers (:mod:`._weights`): O(n) writes per step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp

from ._weights import (
    Ring,
    forgetting_weights,
    fractional_weights,
    ring_init,
    ring_push,
    ring_weighted_sum,
    ring_weights,
)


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
    e: Ring  #: past errors
    q_prev: Any  #: (n,) measured q(t_{i−1})


class WSPDState(NamedTuple):
    hist: Ring  #: past [e, ė] side by side, (h_max, 2n): one window, one dot per step


class FOCTCState(NamedTuple):
    e_int: Any
    ed: Ring  #: past error rates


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
class WS:
    """Eq. 12–13: e^Des(t_{i+1}) = e_i − δtΛ·ΣC_ℓ e_{i−ℓ}; q̈^Des by a second difference."""

    name: str = "ws"

    def init(self, n, h_max, dtype):
        return WSState(ring_init(h_max, n, dtype), jnp.zeros((n,), dtype))

    def prepare(self, params, dt, h_max):
        return ring_weights(forgetting_weights(params.p, params.eps, params.H, h_max))

    def step(self, params, w, state, inp: BlockInput, dt):
        e_hist = ring_push(state.e, inp.e, inp.i, inp.first)
        q_prev = jnp.where(inp.first, inp.q, state.q_prev)
        e_des_next = inp.e - dt * params.Lambda * ring_weighted_sum(e_hist, w, inp.i)
        q_des_next = inp.q_nom_next - e_des_next
        qdd = (q_des_next - 2.0 * inp.q + q_prev) / dt**2
        return WSState(e_hist, inp.q), qdd


@dataclasses.dataclass(frozen=True)
class WSPD:
    """Eq. 30b: q̈^N + (λ+Λ)[ė − ΛδtΣC_ℓ ė_{i−ℓ}] + Λλ[e − ΛδtΣC_ℓ e_{i−ℓ}]."""

    name: str = "wspd"

    def init(self, n, h_max, dtype):
        return WSPDState(ring_init(h_max, 2 * n, dtype))

    def prepare(self, params, dt, h_max):
        return ring_weights(forgetting_weights(params.p, params.eps, params.H, h_max))

    def step(self, params, w, state, inp: BlockInput, dt):
        n = inp.e.shape[0]
        hist = ring_push(state.hist, jnp.concatenate([inp.e, inp.ed]), inp.i, inp.first)
        sums = ring_weighted_sum(hist, w, inp.i)
        L, lam = params.Lambda, params.lam
        e_term = inp.e - L * dt * sums[:n]
        ed_term = inp.ed - L * dt * sums[n:]
        qdd = inp.qdd_nom + (lam + L) * ed_term + L * lam * e_term
        return WSPDState(hist), qdd


@dataclasses.dataclass(frozen=True)
class FOCTC:
    """Eq. 9–10: q̈^N + Λ³e_int + 3Λ²e + 3Λ₂·Σc_ℓ(α)·ė_{i−ℓ} (fractional-order CTC peer)."""

    name: str = "foctc"

    def init(self, n, h_max, dtype):
        return FOCTCState(jnp.zeros((n,), dtype), ring_init(h_max, n, dtype))

    def prepare(self, params, dt, h_max):
        return ring_weights(fractional_weights(params.fo_alpha, dt, params.H, h_max))

    def step(self, params, w, state, inp: BlockInput, dt):
        ed_hist = ring_push(state.ed, inp.ed, inp.i, inp.first)
        L = params.Lambda
        memory = ring_weighted_sum(ed_hist, w, inp.i)
        qdd = inp.qdd_nom + L**3 * state.e_int + 3 * L**2 * inp.e + 3 * params.Lambda2 * memory
        return FOCTCState(state.e_int + dt * inp.e, ed_hist), qdd


BLOCKS = {b.name: b for b in (PID(), WS(), WSPD(), FOCTC())}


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
