"""The 12 V DC gear motor rig with the spring load of paper Eq. 37 (SPEC §4).

Output-shaft model, input the PWM duty ``u ∈ [−u_max, u_max]``::

    (J + θ_w)·q̈ = τ_s·(sat(u)/u_max − q̇/ω₀) − b·q̇ − τ_c·tanh(q̇/v_s) − K(q),
    K(q) = D_s·l_e·l_t·sin q·(1 − l_r0/√(l_e² + l_t² − 2·l_e·l_t·cos q))

(the θ_w·q̈ part of Eq. 37's Q_L is moved to the left). Stand-in for DFRobot FIT0185 (131:1,
83 rpm no-load, 45 kg·cm stall), BTS7960 bridge. Friction b, τ_c, v_s, the inertias and the spring
geometry are our choices. Torque–speed margin: the paper's trajectory 4π·cos(0.2πt) peaks at
0.8π² ≈ 7.9 rad/s, 91 % of the no-load speed, so back-EMF alone takes 91 % of the duty there;
with Load 1 the worst point needs ≈ 96 % (tested), so the default rig can follow it, narrowly.

The bench's effects (issue 24; :mod:`fpic_jax._effects`, docs/choices.md "Rig effects"), off by
default: with ``DCMotor(effects=True)`` the drive term is ``τ_s·i(u, q̇)`` (deadband, supply sag,
current limit) and the friction gains the static excess ``τ_st·exp(−(q̇/v_st)²)·tanh(q̇/v_s)``;
``DCMotor(backlash=True)`` splits the inertia into the motor side J and the output θ_w, coupled
through a gear mesh with play β (:meth:`DCMotor.substep`). :func:`motor_plant` picks the
structure from the values.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from . import _trig as trig
from ._effects import deadzone_and_contact, drive_current, stribeck
from ._params import params_tuple
from ._spec import LOAD_NAMES
from ._validation import _concrete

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
    L = jnp.sqrt(P.l_e**2 + P.l_t**2 - 2.0 * P.l_e * P.l_t * trig.cos(q))
    return P.D_s * P.l_e * P.l_t * trig.sin(q) * (1.0 - P.l_r0 / L)


def friction(P: MotorParams, qd):
    """Friction torque at the speed ``q̇`` [N·m]: viscous, Coulomb (``tanh`` at ``v_s``) and the
    static excess of :func:`fpic_jax._effects.stribeck` (0 when ``τ_st`` = 0)."""
    t = jnp.tanh(qd / P.v_s)
    return P.b * qd + P.tau_c * t + stribeck(P, qd, t)


class MotorSide(NamedTuple):
    """The backlash plant's motor side: angle ``q_m`` and speed ``q̇_m`` ``(1,)`` [rad, rad/s],
    at the output shaft's scale (after the gear ratio)."""

    q: Any
    qd: Any


#: The memoryless effects the rigid plant runs when ``DCMotor.effects`` (traced; 0 = off).
MEMORYLESS_EFFECTS = ("deadband", "tau_st", "sag", "i_lim")


@dataclasses.dataclass(frozen=True)
class DCMotor:
    """The rig as a plant: one joint, input PWM duty, saturation at ``±u_max``.

    Static structure (:func:`fpic_jax.motor_plant` picks it from the parameters):

    * ``effects`` False: Eq. 37 as in the module docstring, today's arithmetic; True: with
      the bench's memoryless effects (deadband, τ_st, sag, i_lim of :mod:`fpic_jax._effects`),
      traced magnitudes whose 0 leaves that arithmetic unchanged (so a batch may mix effects
      on and off in this one structure);
    * ``backlash`` True: the two-mass plant of :meth:`substep` (motor side ``J``, output shaft
      ``θ_w`` with the encoder and the spring, coupled through a gear mesh with play β), the
      effects included.
    """

    n: int = 1
    name: str = "dc-motor"
    effects: bool = False
    backlash: bool = False

    def accel(self, P: MotorParams, q, qd, u):
        """``q̈`` ``(1,)`` for duty ``u`` ``(1,)`` (saturated here, as the bridge does) of the
        rigid drive train."""
        u = jnp.clip(u, -P.u_max, P.u_max)
        if not self.effects:
            torque = (
                P.tau_s * (u / P.u_max - qd / P.omega0)
                - P.b * qd
                - P.tau_c * jnp.tanh(qd / P.v_s)
                - spring_torque(P, q)
            )
            return torque / (P.J + P.theta_w)
        t = jnp.tanh(qd / P.v_s)
        torque = (
            P.tau_s * drive_current(P, u, qd)
            - P.b * qd
            - P.tau_c * t
            - stribeck(P, qd, t)
            - spring_torque(P, q)
        )
        return torque / (P.J + P.theta_w)

    def inverse(self, P: MotorParams, q, qd, qdd):
        """Duty needed for ``q̈`` at ``(q, q̇)`` without saturation (torque–speed margin checks;
        friction included, the actuator's deadband, sag and current limit not)."""
        torque = (P.J + P.theta_w) * qdd + friction(P, qd) + spring_torque(P, q)
        return P.u_max * (torque / P.tau_s + qd / P.omega0)

    def saturated(self, P: MotorParams, u):
        """Whether the duty request is beyond the bridge's range."""
        return jnp.any(jnp.abs(u) > P.u_max)

    # -- the backlash plant (backlash = True) ---------------------------------------------

    @property
    def n_hidden(self) -> int:
        """Hidden-state coordinates an estimator may set (``init_internal``'s ``hidden``): the
        backlash plant's place in its play (one joint), none for the rigid drive train."""
        return 1 if self.backlash else 0

    def init_internal(self, P: MotorParams, q, qd, hidden=None):
        """The motor side at the output's speed and at ``q + (β/2)·hidden`` (``hidden`` (1,):
        the place in the play, ±1 on a flank, beyond it the mesh's deflection; default 0: the
        mesh centred), or ``()`` for the rigid drive train."""
        if not self.backlash:
            return ()
        return MotorSide(q if hidden is None else q + 0.5 * P.backlash * hidden, qd)

    def hidden_of(self, P: MotorParams, q, internal):
        """The ``hidden`` coordinates (1,) of :meth:`init_internal` of the state ``internal`` at
        the output angle ``q``: ``(q_m − q)/(β/2)``."""
        return (internal.q - q) / (0.5 * P.backlash)

    def substep(self, P: MotorParams, q, qd, side, u, h):
        """One semi-implicit Euler step ``h`` [s] of the two-mass plant: ``(q, q̇, side)``.

        ``J·q̈_m = τ_s·i(u, q̇_m) − friction(q̇_m) − τ_g``, ``θ_w·q̈ = τ_g − K(q)`` with the mesh
        torque ``τ_g = k_g·dz(q_m − q, β/2) + c_g·c(q_m − q)·(q̇_m − q̇)`` (``dz`` the smooth dead
        zone, ``c`` ∈ [0, 1] its contact indicator, sharpness κ)."""
        u = jnp.clip(u, -P.u_max, P.u_max)
        gap, half = side.q - q, 0.5 * P.backlash
        dz, touch = deadzone_and_contact(gap, half, P.sharpness)
        mesh = P.k_g * dz + P.c_g * touch * (side.qd - qd)
        qdd_m = (P.tau_s * drive_current(P, u, side.qd) - friction(P, side.qd) - mesh) / P.J
        qdd = (mesh - spring_torque(P, q)) / P.theta_w
        qd_m, qd = side.qd + h * qdd_m, qd + h * qdd
        return q + h * qd, qd, MotorSide(side.q + h * qd_m, qd_m)

    def validate(self, P: MotorParams, loop, batch_dims: int = 0) -> None:
        """Backlash needs the two-mass plant, and its mesh must be stable at the sub-step:
        ``ValueError`` naming ``backlash``, ``theta_w``, ``k_g`` or ``c_g`` otherwise."""
        values = {k: _concrete(getattr(P, k)) for k in ("backlash", "k_g", "c_g", "J",
                                                         "theta_w")}
        beta = values["backlash"]
        if beta is not None and not self.backlash and np.any(beta > 0):
            raise ValueError(
                f"backlash (gearbox backlash β [rad]) = {np.max(beta):g} needs the two-mass "
                "plant: build the scenario with it (fj.motor_scenario(..., backlash=β), "
                "--set backlash=β) or use fj.motor_plant(params)")
        if not self.effects:
            for name in MEMORYLESS_EFFECTS:
                value = _concrete(getattr(P, name))
                if value is not None and np.any(value != 0):
                    raise ValueError(
                        f"{name} = {np.max(value):g} needs the plant with the bench's effects: "
                        f"build the scenario with it (fj.motor_scenario(..., {name}=…), --set "
                        f"{name}=…) or use fj.motor_plant(params)")
        if not self.backlash or any(v is None for v in values.values()):
            return
        theta = values["theta_w"]
        if np.any(theta <= 0):
            raise ValueError("theta_w (coupling inertia θ_w [kg·m²]) must be in (0, inf) in the "
                             f"backlash plant (the output shaft's inertia); got {np.min(theta):g}")
        h = loop.dt / loop.substeps
        m = values["J"] * theta / (values["J"] + theta)
        k_hi, c_hi = np.min(m) * (MESH_STABLE / h) ** 2, np.min(m) * MESH_STABLE / (2.0 * h)
        k_g, c_g = np.max(values["k_g"]), np.max(values["c_g"])
        if k_g >= k_hi:
            raise ValueError(f"k_g (gear mesh stiffness [N·m/rad]) must be in (0, {k_hi:.4g}) "
                             f"at the plant step {h:g} s (stability); got {k_g:g}")
        if c_g >= c_hi:
            raise ValueError(f"c_g (gear mesh damping [N·m·s/rad]) must be in [0, {c_hi:.4g}) "
                             f"at the plant step {h:g} s (stability); got {c_g:g}")


#: Largest ``ω_n·h`` (and ``c_g·h/m``·2) the mesh of the backlash plant may reach (the
#: semi-implicit Euler step is stable below 2; 1.5 keeps a margin).
MESH_STABLE = 1.5


dc_motor = DCMotor()
#: The rigid plant with the bench's memoryless effects (traced; 0 = off, bit for bit).
dc_motor_effects = DCMotor(effects=True)
#: The two-mass plant with gearbox backlash, every effect included.
dc_motor_backlash = DCMotor(effects=True, backlash=True)


def motor_plant(P: MotorParams) -> DCMotor:
    """The DC motor plant for the rig parameters ``P`` (concrete values): the two-mass plant
    when ``backlash`` > 0, the rigid one with the effects when any of
    :data:`MEMORYLESS_EFFECTS` ≠ 0, else today's model. A traced ``P`` gets today's model,
    whose ``validate`` refuses an effect it does not run, naming it."""
    def on(name):
        value = _concrete(getattr(P, name))
        return value is not None and bool(np.any(value != 0))

    if on("backlash"):
        return dc_motor_backlash
    return dc_motor_effects if any(on(k) for k in MEMORYLESS_EFFECTS) else dc_motor
