"""The paper's scenarios as closed loops: the PUMA arm (Section 5) and the motor rig (Section 6).

Each constructor returns ``(loop, params)``; controller parameters can be overridden by name
(``Lambda=20.0``) and the result passed straight to :func:`fpic_jax.simulate`.
"""

from __future__ import annotations

import math
import warnings

import jax.numpy as jnp

from ._dc_motor import motor_params, motor_plant
from ._deformation import DEFORMATIONS
from ._kernels import make_kernel
from ._kinematic import BLOCKS, default_kernel_params, with_kernel
from ._loop import ClosedLoop
from ._memory import check_steps, check_substeps
from ._model import Identity, InverseDynamics
from ._params import ControlParams, LoopParams, SensingParams
from ._puma3 import PUMA_APPROX, PUMA_EXACT, puma3
from ._reference import (
    PUMA_TRAJECTORY,
    RIG_SETPOINTS,
    RIG_TRAJECTORY,
    Cosine,
    GrowingSinusoid,
    Setpoints,
)
from ._sensing import SENSING
from ._spec import EXPERIMENTS, PARAMS
from ._validation import check_param

CONTROLLERS = tuple(BLOCKS)
DEFORMATION_NAMES = tuple(DEFORMATIONS)

#: Table II (PUMA): Λ = 12, λ = 25, H = 200, p = 2, ε = 0.1, λ_a = 0.06 (fpic_jax.PARAMS).
PUMA_CONTROL = ControlParams(**PARAMS.defaults("control", "puma3"))
#: Section 6 (rig): WSPD Λ = 25, λ = 95, p = 1, H = 350, λ_a = 1; q̈^Def is the PWM duty.
MOTOR_CONTROL = ControlParams(**PARAMS.defaults("control", "dc-motor"))
#: The paper's control periods on the rig: 1.5 ms for PID, 4 ms for the memory blocks.
MOTOR_DT = {c: PARAMS["dt"].default_for("dc-motor", c) for c in CONTROLLERS}


def _check_choice(name, value, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")


def with_overrides(params: LoopParams, **overrides) -> LoopParams:
    """Replace parameters by name: controller, sensing and the plant's physical parameters
    (fields of ``params.plant``, e.g. ``J=0.03``); unknown names are a ``ValueError``."""
    parts = {"control": {}, "sensing": {}, "plant": {}}
    plant_fields = getattr(params.plant, "_fields", ())
    for key, value in overrides.items():
        group = PARAMS[key].group if key in PARAMS else None
        if group in ("control", "sensing") or (group == "plant" and key in plant_fields):
            parts[group][key] = value
        else:
            valid = ", ".join(ControlParams._fields + SensingParams._fields + plant_fields)
            raise ValueError(f"unknown parameter {key!r}; valid names: {valid}")
    return params._replace(
        control=params.control._replace(**parts["control"]),
        sensing=params.sensing._replace(**parts["sensing"]),
        plant=params.plant._replace(**parts["plant"]) if parts["plant"] else params.plant,
    )


def _n_steps(T: float, dt: float) -> int:
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise ValueError(f"T (horizon) must be a finite number > 0 s; got {T!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt (control period) must be a finite number > 0 s; got {dt!r}")
    n = check_steps(T, dt)
    if n < 1:
        raise ValueError(f"T = {T:g} s is shorter than one control period dt = {dt:g} s")
    return n


def _substeps(dt: float, plant_dt: float, n_steps: int) -> int:
    """Whole plant sub-steps per control period δt [s]; warns when ``plant_dt`` [s] is rounded.
    ``ValueError`` when the ``n_steps`` control steps would take more than ``MAX_STEPS`` plant
    steps (:func:`check_substeps`)."""
    if not (math.isfinite(plant_dt) and plant_dt > 0):
        raise ValueError(f"plant_dt (plant integration step) must be a finite number > 0 s; "
                         f"got {plant_dt!r}")
    check_substeps(n_steps, dt, max(1.0, dt / plant_dt))
    substeps = max(1, int(round(dt / plant_dt)))
    used = dt / substeps
    if not math.isclose(used, plant_dt, rel_tol=1e-9):
        warnings.warn(f"plant_dt = {plant_dt:g} s is not a whole fraction of dt = {dt:g} s: the "
                      f"plant is integrated in {substeps} sub-steps of {used:.3g} s", stacklevel=3)
    return substeps


def _h_max(h_max, H):
    if h_max is None and not math.isfinite(float(H)):
        check_param("H", H)  # the registry's message for a memory length of inf or NaN
    return int(h_max) if h_max is not None else max(int(round(float(H))), 1)


def with_kernel_choice(loop, params, kernel="exact", *, soe_K=None, soe_tol=None, taps_M=None):
    """``(loop, params)`` with the block's weighted sum computed by ``kernel``: a name
    (``"exact"``; ``"soe"`` with ``soe_K`` exponentials, default from ``soe_tol``; ``"taps"``
    with ``taps_M`` taps, default H) or a kernel object (``fj.Soe(48)``). ``params.kernel``
    becomes the kernel's default traced parameters (taps: the paper's logits)."""
    if isinstance(kernel, str):
        kernel = make_kernel(kernel, soe_K=soe_K, soe_tol=soe_tol, taps_M=taps_M,
                             H=params.control.H)
    elif soe_K is not None or soe_tol is not None or taps_M is not None:
        raise ValueError("soe_K, soe_tol and taps_M apply to a kernel given by name")
    loop = loop.replace(block=with_kernel(loop.block, kernel))
    return loop, params._replace(kernel=default_kernel_params(loop, params.control))


def puma_scenario(
    controller: str = "wspd",
    deformation: str = "rotation",
    *,
    T: float = PARAMS["T"].default_for("puma3"),
    dt: float = PARAMS["dt"].default_for("puma3"),
    noise_sigma: float = 0.0,
    h_max: int | None = None,
    checkpoint: int = 0,
    dtype: str = "float64",
    kernel="exact",
    soe_K: int | None = None,
    soe_tol: float | None = None,
    taps_M: int | None = None,
    **overrides,
):
    """Section 5: the PUMA arm (exact Table I plant, approximate model), SPEC §4 trajectory.

    ``noise_sigma > 0`` switches to noisy sensing with the Eq. 35 filter (Fig. 8; pass a key to
    :func:`simulate`). ``kernel`` (``"exact"``, ``"soe"``, ``"taps"`` or a kernel object) computes
    the block's weighted sum (see :func:`with_kernel_choice`). Returns ``(loop, params)``.
    """
    _check_choice("controller", controller, CONTROLLERS)
    _check_choice("deformation", deformation, DEFORMATION_NAMES)
    params = LoopParams(
        control=PUMA_CONTROL,
        plant=PUMA_EXACT,
        model=PUMA_APPROX,
        sensing=SensingParams(sigma=noise_sigma),
        reference=PUMA_TRAJECTORY,
        q0=jnp.zeros(3),
        qd0=jnp.zeros(3),
    )
    params = with_overrides(params, **overrides)
    loop = ClosedLoop(
        plant=puma3,
        block=BLOCKS[controller],
        deformation=DEFORMATIONS[deformation],
        model=InverseDynamics(puma3),
        sensing=SENSING["noisy" if noise_sigma > 0 else "exact"],
        reference=GrowingSinusoid(),
        dt=float(dt),
        n_steps=_n_steps(T, dt),
        h_max=_h_max(h_max, params.control.H),
        checkpoint=checkpoint,
        dtype=dtype,
    )
    return with_kernel_choice(loop, params, kernel, soe_K=soe_K, soe_tol=soe_tol, taps_M=taps_M)


def motor_scenario(
    controller: str = "wspd",
    deformation: str = "rotation",
    *,
    load: str = "none",
    experiment: str = "trajectory",
    T: float | None = None,
    dt: float | None = None,
    plant_dt: float = PARAMS["plant_dt"].default,
    h_max: int | None = None,
    checkpoint: int = 0,
    dtype: str = "float64",
    kernel="exact",
    soe_K: int | None = None,
    soe_tol: float | None = None,
    taps_M: int | None = None,
    **overrides,
):
    """Section 6: the DC motor rig (encoder + IIR sensing, PWM as q̈^Def), Load none/1/2.

    ``experiment`` is ``"trajectory"`` (4π·cos(0.2πt), 45 s, starting on the trajectory at
    q(0) = 4π) or ``"setpoints"`` (45°, 90°, −90°, 5 s each, from q(0) = 0). δt defaults to the
    paper's cycle (1.5 ms PID, 4 ms otherwise); the plant is integrated at ``plant_dt`` (rounded
    to a whole number of sub-steps). ``kernel``: as in :func:`puma_scenario`. The plant's
    structure follows the effects given (:func:`fpic_jax.motor_plant`). Returns ``(loop, params)``.
    """
    _check_choice("controller", controller, CONTROLLERS)
    _check_choice("deformation", deformation, DEFORMATION_NAMES)
    _check_choice("experiment", experiment, EXPERIMENTS)
    dt = MOTOR_DT[controller] if dt is None else dt
    T = PARAMS["T"].default_for("dc-motor", experiment) if T is None else T
    n_steps = _n_steps(T, dt)
    substeps = _substeps(dt, plant_dt, n_steps)
    control = ControlParams(**PARAMS.defaults("control", "dc-motor", variant=controller))
    reference, ref_params = (
        (Cosine(), RIG_TRAJECTORY) if experiment == "trajectory" else (Setpoints(), RIG_SETPOINTS)
    )
    # The trajectory run starts on the trajectory (a bench run homes the shaft there first):
    # starting 4π away would saturate the PWM for seconds and wind up PID's integral.
    q0 = 0.0
    if experiment == "trajectory":
        q0 = jnp.asarray(reference.position(ref_params, 0.0))
    params = LoopParams(
        control=control,
        plant=motor_params(load),
        model=(),
        sensing=SensingParams(),
        reference=ref_params,
        q0=jnp.zeros(1) + q0,
        qd0=jnp.zeros(1),
    )
    params = with_overrides(params, **overrides)
    loop = ClosedLoop(
        plant=motor_plant(params.plant),
        block=BLOCKS[controller],
        deformation=DEFORMATIONS[deformation],
        model=Identity(),
        sensing=SENSING["encoder"],
        reference=reference,
        dt=float(dt),
        n_steps=n_steps,
        substeps=substeps,
        h_max=_h_max(h_max, params.control.H),
        checkpoint=checkpoint,
        dtype=dtype,
    )
    return with_kernel_choice(loop, params, kernel, soe_K=soe_K, soe_tol=soe_tol, taps_M=taps_M)
