"""The 3-DoF PUMA-type arm of paper Eq. 33a–c with the parameter sets of Table I."""

from __future__ import annotations

import jax.numpy as jnp

from . import _trig as trig
from ._params import params_tuple
from ._plant import LagrangianPlant
from ._spec import PARAMS

#: Physical parameters of the arm (SI units); fields from fpic_jax.PARAMS (no defaults).
PumaParams = params_tuple(
    "PumaParams", "plant", "puma3", doc="Physical parameters of the arm (SI units).",
    with_defaults=False,
)
#: Table I, "approximate model" (what the controller believes).
PUMA_APPROX = PumaParams(**PARAMS.defaults("plant", "puma3-model", part="puma3"))
#: Table I, "exact model" (the simulated plant).
PUMA_EXACT = PumaParams(**PARAMS.defaults("plant", "puma3", part="puma3"))


def mass_matrix(P: PumaParams, q):
    """Inertia matrix ``M(q)`` ``(3, 3)`` of Eq. 33, symmetric positive definite."""
    _, q2, q3 = q
    C2 = trig.cos(q2)
    C3 = trig.cos(q3)
    C23 = trig.cos(q2 + q3)
    m2, m3, L2, L3 = P.m2, P.m3, P.L2, P.L3
    M11 = (
        P.Theta1
        + 0.25 * m2 * L2**2 * C2**2
        + 0.25 * m3 * L3**2 * C23**2
        + m3 * L2**2 * C2**2
        + 0.5 * m3 * L2 * L3 * C23 * C2
    )
    M22 = 0.25 * m2 * L2**2 + 0.25 * m3 * L3**2 + m3 * L2**2 + 0.5 * m3 * L3 * L2 * C3
    M23 = 0.25 * m3 * L3**2 + 0.25 * m3 * L3 * L2 * C3
    M33 = 0.25 * m3 * L3**2 + jnp.zeros_like(M11)
    z = jnp.zeros_like(M11)
    return jnp.stack([jnp.stack([M11, z, z]), jnp.stack([z, M22, M23]), jnp.stack([z, M23, M33])])


def bias(P: PumaParams, q, qd):
    """Coriolis, centrifugal and gravity terms ``h(q, q̇)`` ``(3,)`` of Eq. 33 [N m]."""
    _, q2, q3 = q
    d1, d2, d3 = qd
    C2, S2 = trig.cos(q2), trig.sin(q2)
    S3 = trig.sin(q3)
    C23, S23 = trig.cos(q2 + q3), trig.sin(q2 + q3)
    m2, m3, L2, L3, g = P.m2, P.m3, P.L2, P.L3, P.g
    h1 = (
        -0.5 * m2 * L2**2 * C2 * S2 * d2
        - 0.5 * m3 * L3**2 * C23 * S23 * (d2 + d3)
        - 2.0 * m3 * L2**2 * C2 * S2 * d2
        - 0.5 * m3 * L2 * L3 * S23 * C2 * (d2 + d3)
        - 0.5 * m3 * L2 * L3 * C23 * S2 * d2
    ) * d1
    h2 = (
        -0.5 * m3 * L3 * L2 * S3 * d3 * d2
        - 0.25 * m3 * L3 * L2 * S3 * d3**2
        + 0.25 * m2 * L2**2 * C2 * S2 * d1**2
        + (
            0.25 * m3 * L3**2 * C23 * S23
            + m3 * L2**2 * C2 * S2
            + 0.25 * m3 * L2 * L3 * S23 * C2
            + 0.25 * m3 * L2 * L3 * C23 * S2
        )
        * d1**2
        + 0.5 * m2 * L2 * g * C2
        + m3 * g * L2 * C2
        + 0.5 * m3 * L3 * g * C23
    )
    h3 = (
        0.25 * m3 * L3**2 * C23 * S23 * d1**2
        + 0.25 * m3 * L3 * L2 * S23 * C2 * d1**2
        + 0.25 * m3 * L3 * L2 * S3 * d2**2
        + 0.5 * m3 * g * L3 * C23
    )
    return jnp.stack([h1, h2, h3])


def potential_energy(P: PumaParams, q):
    """Gravity potential ``V(q)`` [J] whose gradient is the gravity part of :func:`bias`."""
    _, q2, q3 = q
    return P.g * (
        0.5 * P.m2 * P.L2 * trig.sin(q2)
        + P.m3 * P.L2 * trig.sin(q2)
        + 0.5 * P.m3 * P.L3 * trig.sin(q2 + q3)
    )


#: The arm as a :class:`LagrangianPlant` (3 joints).
puma3 = LagrangianPlant(n=3, mass_matrix=mass_matrix, bias=bias, name="puma3")
