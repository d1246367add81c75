"""Nominal trajectories q^N(t); q̇^N and q̈^N come from ``jax.jvp``, so any smooth law works.

A reference is a static object with ``n`` and ``position(params, t) -> (n,)`` for a scalar ``t``
[s]; its parameters are a traced pytree (robustness batches can vary them). Contract:
:class:`fpic_jax.Reference`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import _trig as trig


class SinusoidParams(NamedTuple):
    """``q^N_j = c_j + a_j·(1 + t/t_grow)·sin(ω_j t)``; c, a [rad], ω [rad/s], t_grow [s]."""

    c: Any
    a: Any
    omega: Any
    t_grow: Any


#: SPEC §4 default for the PUMA arm (a sinusoid with increasing amplitude).
PUMA_TRAJECTORY = SinusoidParams(
    c=(0.2, 0.3, -0.2), a=(0.6, 0.5, 0.4), omega=(1.0, 1.3, 1.7), t_grow=5.0
)


@dataclasses.dataclass(frozen=True)
class GrowingSinusoid:
    n: int = 3
    name: str = "growing-sinusoid"

    def position(self, P: SinusoidParams, t):
        c, a, w = (jnp.asarray(x) for x in (P.c, P.a, P.omega))
        return c + a * (1.0 + t / P.t_grow) * trig.sin(w * t)


class CosineParams(NamedTuple):
    """``q^N = offset + amplitude·cos(ω t)`` [rad, rad/s]."""

    amplitude: Any
    omega: Any
    offset: Any


#: The rig's trajectory 4π·cos(0.2πt).
RIG_TRAJECTORY = CosineParams(amplitude=(4.0 * jnp.pi,), omega=(0.2 * jnp.pi,), offset=(0.0,))


@dataclasses.dataclass(frozen=True)
class Cosine:
    n: int = 1
    name: str = "cosine"

    def position(self, P: CosineParams, t):
        a, w, o = (jnp.asarray(x) for x in (P.amplitude, P.omega, P.offset))
        return o + a * trig.cos(w * t)


class SetpointParams(NamedTuple):
    """Piecewise-constant set-points: ``levels`` ``(K, n)`` [rad] from ``times`` ``(K,)`` [s] on."""

    levels: Any
    times: Any


#: Table III: 45°, 90°, −90°, each held 5 s.
RIG_SETPOINTS = SetpointParams(
    levels=((jnp.pi / 4,), (jnp.pi / 2,), (-jnp.pi / 2,)), times=(0.0, 5.0, 10.0)
)


@dataclasses.dataclass(frozen=True)
class Setpoints:
    n: int = 1
    name: str = "setpoints"

    def position(self, P: SetpointParams, t):
        levels, times = jnp.asarray(P.levels), jnp.asarray(P.times)
        k = jnp.clip(jnp.sum(t >= times) - 1, 0, levels.shape[0] - 1)
        return levels[k]


@dataclasses.dataclass(frozen=True)
class CustomReference:
    """A user's ``position(params, t) -> (n,)`` (must be differentiable twice in ``t``)."""

    n: int
    fn: Callable[[Any, Any], Any]
    name: str = "custom"

    def position(self, params, t):
        return self.fn(params, t)


def sample(reference, params, t):
    """``(q^N, q̇^N, q̈^N)`` at times ``t`` ``(N,)``, each ``(N, n)``, derivatives by forward mode."""

    def pos(s):
        return reference.position(params, s)

    def vel(s):
        return jax.jvp(pos, (s,), (jnp.ones_like(s),))

    def all3(s):
        (q, qd), (_, qdd) = jax.jvp(vel, (s,), (jnp.ones_like(s),))
        return q, qd, qdd

    return jax.vmap(all3)(t)
