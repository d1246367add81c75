"""Discrete filters of the sensing chain: Butterworth biquad (bilinear) and the Eq. 35 filter."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np


class Biquad(NamedTuple):
    """Coefficients of ``y = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)·x``."""

    b0: Any
    b1: Any
    b2: Any
    a1: Any
    a2: Any


def butterworth_lowpass(f_c, dt) -> Biquad:
    """2nd-order Butterworth low-pass by the bilinear transform, prewarped at ``f_c`` [Hz].

    ``K = tan(π f_c δt)``; unity DC gain. Requires ``0 < f_c < 1/(2δt)``.
    """
    K = jnp.tan(jnp.pi * f_c * dt)
    s2 = jnp.sqrt(2.0)
    norm = 1.0 + s2 * K + K**2
    b0 = K**2 / norm
    return Biquad(b0, 2.0 * b0, b0, 2.0 * (K**2 - 1.0) / norm, (1.0 - s2 * K + K**2) / norm)


class BiquadState(NamedTuple):
    z1: Any
    z2: Any


def biquad_rest(c: Biquad, x0) -> BiquadState:
    """Transposed direct-form-II state at rest on the constant input ``x0`` (output = ``x0``)."""
    z2 = (c.b2 - c.a2) * x0
    return BiquadState((c.b1 - c.a1) * x0 + z2, z2)


def biquad_step(c: Biquad, s: BiquadState, x):
    """One sample of the biquad (transposed direct form II): returns ``(state, y)``."""
    y = c.b0 * x + s.z1
    return BiquadState(c.b1 * x - c.a1 * y + s.z2, c.b2 * x - c.a2 * y), y


class ThirdOrderState(NamedTuple):
    """Filtered ``q^s, q̇^s, q̈^s`` of Eq. 35, each ``(n,)``."""

    q: Any
    qd: Any
    qdd: Any


class ThirdOrder(NamedTuple):
    """Coefficients of Eq. 35b, ``q⃛ = k3·(q_obs − q) − k2·q̇ − k1·q̈`` (per-run constants)."""

    k3: Any  #: Λ_f³ [1/s³]
    k2: Any  #: 3Λ_f² [1/s²]
    k1: Any  #: 3Λ_f [1/s]


def third_order_coeffs(Lambda_f) -> ThirdOrder:
    """The Eq. 35 filter's coefficients at the pole ``Λ_f`` [1/s] (computed once per run)."""
    return ThirdOrder(Lambda_f**3, 3.0 * Lambda_f**2, 3.0 * Lambda_f)


def third_order_step(Lambda_f, s: ThirdOrderState, q_obs, dt) -> ThirdOrderState:
    """Eq. 35b, Euler-integrated once: q⃛ → q̈^s → q̇^s → q^s (each update uses the new value).

    ``Lambda_f``: the pole [1/s], or its :func:`third_order_coeffs` (the same values)."""
    c = Lambda_f if isinstance(Lambda_f, ThirdOrder) else third_order_coeffs(Lambda_f)
    jerk = c.k3 * (q_obs - s.q) - c.k2 * s.qd - c.k1 * s.qdd
    qdd = s.qdd + dt * jerk
    qd = s.qd + dt * qdd
    return ThirdOrderState(s.q + dt * qd, qd, qdd)


def third_order_spectral_radius(Lambda_f: float, dt: float) -> float:
    """Spectral radius of the discrete Eq. 35 filter at ``(Λ_f, δt)``; < 1 means stable (NumPy)."""
    L, h = float(Lambda_f), float(dt)
    # state (q, qd, qdd) -> new state, from third_order_step with q_obs = 0
    step_qdd = np.array([-h * L**3, -h * 3 * L**2, 1.0 - h * 3 * L])
    step_qd = np.array([0.0, 1.0, 0.0]) + h * step_qdd
    step_q = np.array([1.0, 0.0, 0.0]) + h * step_qd
    A = np.stack([step_q, step_qd, step_qdd])
    return float(np.max(np.abs(np.linalg.eigvals(A))))
