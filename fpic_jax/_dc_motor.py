"""The 12 V DC gear motor rig with the spring load of paper Eq. 37 (SPEC §4).

Output-shaft model, input the PWM duty ``u ∈ [−u_max, u_max]``::

    (J + θ_w)·q̈ = τ_s·(sat(u)/u_max − q̇/ω₀) − b·q̇ − τ_c·tanh(q̇/v_s) − K(q),
    K(q) = D_s·l_e·l_t·sin q·(1 − l_r0/√(l_e² + l_t² − 2·l_e·l_t·cos q))

(the θ_w·q̈ part of Eq. 37's Q_L is moved to the left). Stand-in for DFRobot FIT0185 (131:1,
83 rpm no-load, 45 kg·cm stall), BTS7960 bridge. Friction b, τ_c, v_s, the inertias and the spring
geometry are our choices. Torque–speed margin: the paper's trajectory 4π·cos(0.2πt) peaks at
0.8π² ≈ 7.9 rad/s, 91 % of the no-load speed, so back-EMF alone takes 91 % of the duty there;
with Load 1 the worst point needs ≈ 96 % (tested), so the default rig can follow it, narrowly.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ._params import params_tuple
from ._spec import LOAD_NAMES

#: Rig parameters (SI units at the output shaft); fields and defaults from fpic_jax.PARAMS.
MotorParams = params_tuple(
    "MotorParams", "plant", "dc-motor", doc="Rig parameters (SI units at the output shaft)."
)


#: Spring constants of the paper's loads [N/m] (1.611 N/mm and 0.822 N/mm).
LOADS = dict(zip(LOAD_NAMES, (0.0, 1611.0, 822.0), strict=True))


def motor_params(load: str = "none", **overrides) -> MotorParams:
    """Default rig parameters with ``load`` ∈ {"none", "1", "2"} mounted."""
    key = str(load)
    if key not in LOADS:
        raise ValueError(f"load must be one of {sorted(LOADS)}, got {load!r}")
    return MotorParams(D_s=LOADS[key], **overrides)


def spring_torque(P: MotorParams, q):
    """Static spring torque ``K(q)`` of Eq. 37 [N m]."""
    L = jnp.sqrt(P.l_e**2 + P.l_t**2 - 2.0 * P.l_e * P.l_t * jnp.cos(q))
    return P.D_s * P.l_e * P.l_t * jnp.sin(q) * (1.0 - P.l_r0 / L)


@dataclasses.dataclass(frozen=True)
class DCMotor:
    """The rig as a plant: one joint, input PWM duty, saturation at ``±u_max``."""

    n: int = 1
    name: str = "dc-motor"

    def accel(self, P: MotorParams, q, qd, u):
        """``q̈`` ``(1,)`` for duty ``u`` ``(1,)`` (saturated here, as the bridge does)."""
        u = jnp.clip(u, -P.u_max, P.u_max)
        torque = (
            P.tau_s * (u / P.u_max - qd / P.omega0)
            - P.b * qd
            - P.tau_c * jnp.tanh(qd / P.v_s)
            - spring_torque(P, q)
        )
        return torque / (P.J + P.theta_w)

    def inverse(self, P: MotorParams, q, qd, qdd):
        """Duty needed for ``q̈`` at ``(q, q̇)`` without saturation (torque–speed margin checks)."""
        torque = (
            (P.J + P.theta_w) * qdd
            + P.b * qd
            + P.tau_c * jnp.tanh(qd / P.v_s)
            + spring_torque(P, q)
        )
        return P.u_max * (torque / P.tau_s + qd / P.omega0)

    def saturated(self, P: MotorParams, u):
        """Whether the duty request is beyond the bridge's range."""
        return jnp.any(jnp.abs(u) > P.u_max)


dc_motor = DCMotor()
