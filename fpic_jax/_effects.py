"""The bench's actuator effects as smooth functions (issue 24): deadband, Stribeck friction,
supply sag, the driver's current limit, the backlash's dead zone.

Each is *off* at magnitude 0 with the arithmetic of the model without it unchanged (a term
``0·x`` added, ``u − 0``, a factor ``1 − 0``), so a rollout with every magnitude 0 equals the
plain model bit for bit while every magnitude stays a traced value (``grad``, ``identify``,
``vmap`` over it). The hard effects are the limits of the smooth ones as the sharpness κ grows
(the transition is ``magnitude/κ`` wide): ``soft_clip → clip``, ``soft_deadzone → u − clip``.
The dead zones smooth ``|y|`` to ``√(y² + ε²)``: a square root where a softplus form would cost
an ``exp`` and a ``log1p`` (the backlash plant evaluates four per sub-step).
"""

from __future__ import annotations

import jax.numpy as jnp


def _hyperbolas(x, d, sharpness):
    """``√((x ± d)² + ε²)`` with ``ε = d/κ`` (``κ`` = ``sharpness``; ε = 1 at d = 0, where the
    two are equal and their difference exactly 0, its gradient finite)."""
    eps = jnp.where(d > 0, d / sharpness, 1.0)
    e2 = eps * eps
    return jnp.sqrt((x + d) ** 2 + e2), jnp.sqrt((x - d) ** 2 + e2)


def soft_clip(x, d, sharpness):
    """Smooth ``clip(x, −d, d) = (|x + d| − |x − d|)/2`` for ``d ≥ 0``, each ``|y|`` smoothed to
    ``√(y² + ε²)``, ``ε = d/κ`` (error ≤ ε). Exactly 0 at ``d = 0``."""
    a, b = _hyperbolas(x, d, sharpness)
    return 0.5 * (a - b)


def soft_deadzone(x, d, sharpness):
    """Smooth dead zone ``x − clip(x, −d, d)``: 0 for ``|x| ≤ d``, ``x ∓ d`` beyond. ``x``
    exactly at ``d = 0``."""
    return x - soft_clip(x, d, sharpness)


def deadzone_and_contact(x, d, sharpness):
    """:func:`soft_deadzone` and its slope ``contact`` ∈ [0, 1] (0 inside the gap ``|x| < d``,
    1 in contact) from the same two square roots."""
    a, b = _hyperbolas(x, d, sharpness)
    return x - 0.5 * (a - b), 1.0 - 0.5 * ((x + d) / a - (x - d) / b)


def contact(x, d, sharpness):
    """The slope ``d soft_deadzone/dx`` ∈ [0, 1] of :func:`deadzone_and_contact`."""
    return deadzone_and_contact(x, d, sharpness)[1]


def stribeck(P, qd, t):
    """The static friction's excess over Coulomb [N·m]: ``τ_st·exp(−(q̇/v_st)²)·t`` with ``t``
    the Coulomb term's ``tanh(q̇/v_s)`` (so the breakaway torque is ``τ_c + τ_st``, reached
    within a few ``v_s`` of rest, and the friction falls to ``τ_c`` beyond ``v_st``)."""
    r = qd / P.v_st
    return P.tau_st * jnp.exp(-(r * r)) * t


def drive_current(P, u, qd):
    """The armature current as a fraction of the stall current at full duty, for the duty
    ``u`` (saturated) [PWM] at the speed ``q̇`` [rad/s]: the deadband (``u`` − ``soft_clip``),
    the supply sag (one fixed-point pass of ``V/V₀ = 1 − s_V·|a·i|``, the supply current
    ``a·i`` from the sag-free current; its error is O(s_V²)) and the current limit
    (``clip(i, ±i_lim)``, as hard as the bridge's PWM saturation; 0 = none). All off: exactly
    ``u/u_max − q̇/ω₀``."""
    a = (u - soft_clip(u, P.deadband, P.sharpness)) / P.u_max
    w = qd / P.omega0
    i0 = a - w
    volts = 1.0 - P.sag * jnp.abs(a * i0)
    i = a * volts - w
    return jnp.where(P.i_lim > 0, jnp.clip(i, -P.i_lim, P.i_lim), i)
