"""What is identified: :class:`PlantSpec` (a plant, its start values, what to fit and to hold),
the identifiable :class:`Combination` s to report, and the two specs the project ships.

The motor rig (:func:`motor_spec`): from position and PWM only, every torque and the inertia
scale together (``J + θ_w``, ``τ_s``, ``b``, ``τ_c``, ``D_s``: dividing Eq. 37 by ``J + θ_w``
leaves ``τ_s/(J+θ_w)``, ``(τ_s/ω₀ + b)/(J+θ_w)``, ``τ_c/(J+θ_w)``, ``D_s/(J+θ_w)`` and ``v_s``).
So ``τ_s`` is held at its datasheet value (the anchor), ``θ_w`` is tied into ``J`` (only the sum
acts) and ``b`` into ``ω₀`` (only ``τ_s/ω₀ + b`` acts); the fitted ``J``, ``ω₀``, ``τ_c``, ``D_s``
are relative to that anchor, and the four ratios above are reported with their errors: those are
what the logs determine. A plant with these values reproduces the identified dynamics exactly.

The arm (:func:`puma_spec`): Eq. 33 is linear in its base parameters
(:data:`PUMA_COMBINATIONS`), reported with their errors.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import fpic_jax as fj


class Combination(NamedTuple):
    """An identifiable combination: ``name`` (ASCII key), ``text`` (with units), ``fn(params)``."""

    name: str
    text: str
    fn: Callable


@dataclasses.dataclass(frozen=True, eq=False)
class PlantSpec:
    """What is identified: a plant and its start/nominal parameters.

    Attributes:
        plant: any :class:`fpic_jax.Plant` (``accel(params, q, qd, Q)``).
        params: its parameters, a NamedTuple of scalars (start values; the fixed ones stay).
        name: the plant's name (the model file's ``plant``).
        default_fit: the parameters fitted when ``identify(fit=None)``.
        fix_priority: which parameter to hold first when a direction is invisible.
        held: reasons for the parameters that ``default_fit`` leaves out (reported).
        combinations: identifiable combinations to report (:class:`Combination`).
        plant_dt: integration step [s] (sub-steps per log period ``round(dt/plant_dt)``).
        u_limit: the input's full scale (the logs are checked against it), or None.
        resolution: the encoder count [rad] the logs should show, or None.
        extras: other fields for the model file (``{"load": "1"}``).
        known: held parameters known exactly (the PWM full scale, gravity): left out of the
            "relative to a held parameter" statements (their sensitivities are still in
            ``fit["held_sensitivity"]``).
        scan: parameters whose cost has a narrow valley and plateaus beside it (the
            backlash: an error of its size shifts every reversal's impact, and beyond ±15 %
            the fit's gradient no longer points back); when fitted, :func:`identify` first
            tries each on a grid around its start (:data:`tuning.identification.SCAN`) with
            a few steps of the whole fit, and starts from the best.
    """

    plant: Any
    params: Any
    name: str
    default_fit: tuple[str, ...] = ()
    fix_priority: tuple[str, ...] = ()
    held: Mapping[str, str] = dataclasses.field(default_factory=dict)
    combinations: tuple[Combination, ...] = ()
    plant_dt: float | None = None
    u_limit: float | None = None
    resolution: float | None = None
    extras: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    known: tuple[str, ...] = ()
    scan: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.params) if isinstance(self.params, Mapping) else tuple(
            self.params._fields)


def _replace(params, values: Mapping):
    """``params`` (a NamedTuple or a dict of scalars) with ``values`` replaced."""
    if isinstance(params, Mapping):
        return {**params, **values}
    return params._replace(**values)


def _get(params, name: str):
    return params[name] if isinstance(params, Mapping) else getattr(params, name)


def check_plausible(spec: PlantSpec, params, positions=()) -> None:
    """``ValueError`` naming the parameter or the state when ``params`` cannot be a physical
    plant: each of the plant's registered parameters (the registry's part ``spec.name``) inside
    its interval (what such a plant can have), and the plant's own ``check_state(params, q)``
    (a :class:`fpic_jax.LagrangianPlant`: ``M(q)`` positive definite) at each of
    ``positions`` ``(n,)`` [rad] (e.g. each log's first)."""
    for name in fj.PARAMS.names("plant", spec.name):
        if name in spec.names:
            fj.check_param(name, _get(params, name))
    check = getattr(spec.plant, "check_state", None)
    if check is not None:
        for q in positions:
            check(params, q)


def _inertia(P):
    return P.J + P.theta_w


#: The motor's identifiable combinations (Eq. 37 divided by the inertia).
MOTOR_COMBINATIONS = (
    Combination("tau_s/(J+theta_w)", "τ_s/(J+θ_w) [rad/s² at full duty]",
                lambda P: P.tau_s / _inertia(P)),
    Combination("(tau_s/omega0+b)/(J+theta_w)", "(τ_s/ω₀ + b)/(J+θ_w) [1/s]",
                lambda P: (P.tau_s / P.omega0 + P.b) / _inertia(P)),
    Combination("tau_c/(J+theta_w)", "τ_c/(J+θ_w) [rad/s²]", lambda P: P.tau_c / _inertia(P)),
    Combination("D_s/(J+theta_w)", "D_s/(J+θ_w) [1/(m²·s²)]", lambda P: P.D_s / _inertia(P)),
)

MOTOR_HELD = {
    "tau_s": "the anchor: every torque and the inertia scale together without changing q(t) "
             "(τ_s, b, τ_c, D_s, J + θ_w); τ_s stays at its datasheet value and J, τ_c, D_s "
             "are relative to it",
    "theta_w": "only J + θ_w acts (Eq. 37): J carries the sum",
    "b": "only τ_s/ω₀ + b acts (the velocity damping): ω₀ carries it",
    "v_s": "the tanh smoothing speed is below what the encoder resolves",
    "l_e": "known geometry", "l_t": "known geometry", "l_r0": "known geometry",
    "u_max": "the PWM full scale (known)",
    "D_s": "no spring mounted (D_s = 0)",
    # the bench's actuator effects (issue 24): fitted when asked (--params deadband,...) from a
    # start value > 0 (--set deadband=8): the fit works in log space
    "deadband": "effect not fitted (--params deadband with a start --set deadband=… > 0)",
    "tau_st": "effect not fitted (--params tau_st with a start --set tau_st=… > 0)",
    "v_st": "the Stribeck speed: fitted only with tau_st",
    "sag": "effect not fitted (--params sag with a start --set sag=… > 0)",
    "i_lim": "the driver's current limit (known from its datasheet, 0 = none)",
    "backlash": "effect not fitted (--params backlash with a start --set backlash=… > 0)",
    "k_g": "the gear mesh's stiffness: a smoothing of the backlash plant, below what the "
           "encoder resolves",
    "c_g": "the gear mesh's damping: a smoothing of the backlash plant",
    "sharpness": "the effects' smoothing (a model choice, not a property of the rig)",
}


def motor_spec(load: str = "none", **overrides) -> PlantSpec:
    """The rig (:class:`fpic_jax.DCMotor`; the two-mass plant when ``backlash`` > 0) with
    ``load`` mounted, start values from the registry (``overrides``: MotorParams fields). Fits
    ``J, omega0, tau_c`` (and ``D_s`` when a spring is mounted); see the module docstring for
    why the others are held."""
    params = fj.motor_params(load, **overrides)
    fit = ("J", "omega0", "tau_c") + (("D_s",) if float(params.D_s) > 0 else ())
    held = {k: v for k, v in MOTOR_HELD.items() if k not in fit}
    combos = tuple(c for c in MOTOR_COMBINATIONS
                   if float(params.D_s) > 0 or not c.name.startswith("D_s"))
    return PlantSpec(
        fj.motor_plant(params), params, "dc-motor", default_fit=fit,
        fix_priority=("theta_w", "tau_s", "b", "u_max", "v_s", "l_r0", "l_t", "l_e",
                      "sharpness", "c_g", "k_g", "i_lim", "v_st", "sag", "tau_st",
                      "deadband", "backlash", "omega0", "D_s", "tau_c", "J"),
        held=held, combinations=combos, plant_dt=float(fj.PARAMS["plant_dt"].default),
        u_limit=float(params.u_max), resolution=float(fj.SensingParams().resolution),
        extras={"load": str(load)}, known=("u_max",), scan=("backlash",),
    )


#: The arm's base parameters (Eq. 33 is linear in them): what its torques and motion determine.
PUMA_COMBINATIONS = (
    Combination("Theta1", "Θ₁ [kg·m²]", lambda P: P.Theta1),
    Combination("m2*L2", "m₂L₂ (link 2's gravity) [kg·m]", lambda P: P.m2 * P.L2),
    Combination("m3*L2", "m₃L₂ [kg·m]", lambda P: P.m3 * P.L2),
    Combination("m3*L3", "m₃L₃ (link 3's gravity) [kg·m]", lambda P: P.m3 * P.L3),
    Combination("m2*L2^2", "m₂L₂² [kg·m²]", lambda P: P.m2 * P.L2**2),
    Combination("m3*L2^2", "m₃L₂² [kg·m²]", lambda P: P.m3 * P.L2**2),
    Combination("m3*L3^2", "m₃L₃² [kg·m²]", lambda P: P.m3 * P.L3**2),
    Combination("m3*L2*L3", "m₃L₂L₃ [kg·m²]", lambda P: P.m3 * P.L2 * P.L3),
)


def puma_spec(start=None) -> PlantSpec:
    """The PUMA arm (:data:`fpic_jax.puma3`), started from ``start`` (default: Table I's
    approximate model with g = 9.81 m/s², gravity being known); fits ``Theta1, L2, L3, m2, m3``
    and reports the base parameters (:data:`PUMA_COMBINATIONS`: Eq. 33 is linear in them).
    Inputs: the joint torques [N·m]."""
    params = fj.PUMA_APPROX._replace(g=fj.PUMA_EXACT.g) if start is None else start
    return PlantSpec(fj.puma3, params, "puma3", default_fit=("Theta1", "L2", "L3", "m2", "m3"),
                     fix_priority=("g", "Theta1"), held={"g": "gravity (known)"},
                     known=("g",), combinations=PUMA_COMBINATIONS)
