"""Adaptive deformation (SPEC §3): abstract rotation (Algorithm 1), linear FPI (Eq. 31), none.

A deformation is a static object with ``init(n, dtype) -> state`` and
``step(params, state, A, B, first) -> DeformationStep`` where ``A = q̈^Des(t_i)``,
``B = q̈^S(t_{i−1})`` and the state holds ``C = q̈^Def(t_{i−1})`` (contract:
:class:`fpic_jax.Deformation`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp

from . import _trig as trig
from ._math import safe_norm, safe_sqrt


class DeformationState(NamedTuple):
    qdd_def: Any  #: q̈^Def(t_{i−1}), (n,)


class DeformationStep(NamedTuple):
    """What a deformation's ``step`` returns."""

    state: Any  #: the deformation's next state
    qdd_def: Any  #: q̈^Def(t_i) (n,)
    angle: Any  #: () abstract-rotation angle λ_a·φ [rad] (0 without rotation)
    r_exceeded: Any  #: () bool: a norm reached the rotation radius R


def augment(x, R):
    """``x ↦ [x; √(R² − ‖x‖²)]`` ``(n+1,)``, and whether ``‖x‖ ≥ R`` (the root is then 0)."""
    s = R**2 - jnp.sum(x * x)
    return jnp.concatenate([x, safe_sqrt(jnp.maximum(s, 0.0))[None]]), ~(s > 0)


def _rotation_frame(Aa, Ba, R, eps_rot):
    """``e⊥``, ``e_B`` and ``φ`` of Algorithm 1 lines 6–9 for augmented ``Aa``, ``Ba``."""
    A_perp = Aa - (Ba @ Aa) / (Ba @ Ba) * Ba
    n_perp = safe_norm(A_perp)
    e_perp = A_perp / (eps_rot + n_perp)
    e_B = Ba / safe_norm(Ba)
    phi = jnp.arcsin(jnp.minimum(n_perp / R, 1.0))
    return e_perp, e_B, phi


def rotate(A, B, C, R, lambda_a, eps_rot):
    """Algorithm 1 lines 2–12: turn ``C`` by ``λ_a·φ`` in the plane of ``A`` and ``B``.

    Args:
        A, B, C: ``(n,)`` goal q̈^Des(t_i), response q̈^S(t_{i−1}), previous q̈^Def(t_{i−1}).
        R: augmented radius (> every norm); lambda_a: angle factor; eps_rot: singularity guard.

    Returns:
        ``(OC, angle, exceeded)``: the first n components of ``O·C`` (before the tanh limit), the
        applied angle ``λ_a·φ`` [rad] and whether any norm reached R.
    """
    Aa, xa = augment(A, R)
    Ba, xb = augment(B, R)
    Ca, xc = augment(C, R)
    e_perp, e_B, phi = _rotation_frame(Aa, Ba, R, eps_rot)
    theta = lambda_a * phi

    def G(x):  # (e⊥e_Bᵀ − e_Be⊥ᵀ)·x without forming the matrix
        return e_perp * (e_B @ x) - e_B * (e_perp @ x)

    GC = G(Ca)
    # 1 − cos θ written as 2 sin²(θ/2): the same number without cancellation at small θ.
    OC = Ca + trig.sin(theta) * GC + 2.0 * trig.sin(0.5 * theta) ** 2 * G(GC)
    n = A.shape[0]
    return OC[:n], theta, xa | xb | xc


def rotation_matrix(A, B, R, lambda_a, eps_rot=0.0):
    """The ``(n+1, n+1)`` matrix ``O`` of Algorithm 1 line 11 (for tests and plots)."""
    Aa, _ = augment(A, R)
    Ba, _ = augment(B, R)
    e_perp, e_B, phi = _rotation_frame(Aa, Ba, R, eps_rot)
    G = jnp.outer(e_perp, e_B) - jnp.outer(e_B, e_perp)
    th = lambda_a * phi
    return jnp.eye(Aa.shape[0], dtype=Aa.dtype) + G * jnp.sin(th) + G @ G * (1.0 - jnp.cos(th))


@dataclasses.dataclass(frozen=True)
class Rotation:
    """Abstract rotation (Algorithm 1 with A = q̈^Des(t_i)), output ``q̈_max·tanh(·/q̈_max)``."""

    name: str = "rotation"

    def init(self, n, dtype):
        return DeformationState(jnp.zeros((n,), dtype))

    def step(self, params, state, A, B, first):
        OC, angle, exceeded = rotate(A, B, state.qdd_def, params.R, params.lambda_a, params.eps_rot)
        limited = params.qdd_max * jnp.tanh(OC / params.qdd_max)
        qdd_def = jnp.where(first, A, limited)
        angle = jnp.where(first, 0.0, angle)
        return DeformationStep(DeformationState(qdd_def), qdd_def, angle, exceeded)


@dataclasses.dataclass(frozen=True)
class LinearFPI:
    """Eq. 31: q̈^Def(t_i) = q̈^Def(t_{i−1}) + α·(q̈^Des(t_i) − q̈^S(t_{i−1}))."""

    name: str = "linear"

    def init(self, n, dtype):
        return DeformationState(jnp.zeros((n,), dtype))

    def step(self, params, state, A, B, first):
        qdd_def = jnp.where(first, A, state.qdd_def + params.alpha * (A - B))
        return DeformationStep(
            DeformationState(qdd_def), qdd_def, jnp.zeros((), A.dtype), jnp.zeros((), bool)
        )


@dataclasses.dataclass(frozen=True)
class NoDeformation:
    """q̈^Def = q̈^Des."""

    name: str = "none"

    def init(self, n, dtype):
        return DeformationState(jnp.zeros((0,), dtype))

    def step(self, params, state, A, B, first):
        return DeformationStep(state, A, jnp.zeros((), A.dtype), jnp.zeros((), bool))


DEFORMATIONS = {d.name: d for d in (Rotation(), LinearFPI(), NoDeformation())}
