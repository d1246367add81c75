"""The emulated board's physics and controller: the core's motor scenario, stepped in chunks.

One control law in the codebase: the ClosedLoop comes from :func:`fpic_jax.motor_scenario` and
each control step is :func:`fpic_jax.step` (jitted, ``CHUNK`` steps per call). The only rig
part is :class:`RigActuator`, the board's output stage in place of the scenario's identity
model: it clamps the PWM to ``pwm_limit`` and refuses drive that would push the shaft further
past ``vel_limit`` or ``pos_limit``, whatever the gains.

:class:`FirmwareExperiment` is the same experiment with the C++ firmware core as the controller
(firmware in the loop): the plant is :class:`MotorPlant`, a plain-float mirror of the core's
motor and integrator, and the output stage :func:`rig_output_stage`, RigActuator's mirror; both
are checked against fpic_jax, and the telemetry against :class:`Experiment`'s, in the tests.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax._params import as_dtype

from .messages import Flag, Sample
from .params_table import BUFFER, CONTROLLERS, DEFORMATIONS

#: Control steps per jitted call.
CHUNK = 50
#: Gains passed to the core by name.
CORE_PARAMS = (
    "Lambda",
    "lam",
    "p",
    "eps",
    "H",
    "lambda_a",
    "R",
    "qdd_max",
    "eps_rot",
    "alpha",
    "ramp_steps",
    "Lambda2",
    "fo_alpha",
    "f_c",
)


class RigLimits(NamedTuple):
    pwm_limit: Any
    vel_limit: Any
    pos_limit: Any


@dataclasses.dataclass(frozen=True)
class RigActuator:
    """Output stage: ``Q = q̈^Def`` (the paper's identity model) limited by :class:`RigLimits`."""

    name: str = "rig-actuator"

    def force(self, limits: RigLimits, q, qd, qdd_def):
        u = jnp.where(jnp.isfinite(qdd_def), qdd_def, 0.0)
        u = jnp.clip(u, -limits.pwm_limit, limits.pwm_limit)
        outward = lambda x, lim: ((x > lim) & (u > 0)) | ((x < -lim) & (u < 0))
        return jnp.where(outward(qd, limits.vel_limit) | outward(q, limits.pos_limit), 0.0, u)


_COL = {k: j for j, k in enumerate(fj.RECORDED_FIELDS)}
_ANGLE = len(fj.RECORDED_FIELDS)


@functools.partial(jax.jit, static_argnums=0)
def _init(loop, params):
    return fj.initial_state(loop, params)


@functools.partial(jax.jit, static_argnums=0)
def _run_chunk(loop, params, carry, i0):
    """``CHUNK`` core steps from step ``i0``: rows of (record..., status after the step)."""
    aux = loop.block.prepare(params.control, loop.dt, loop.h_max)
    xs = fj.step_inputs(loop, params, start=i0, length=CHUNK)

    def body(c, x):
        c2, rec = fj.step(loop, params, aux, c, x)
        return c2, jnp.concatenate([rec, c2.status[None].astype(rec.dtype)])

    carry, rows = jax.lax.scan(body, carry, xs)
    return carry, rows, xs.t, xs.q_nom[:, 0]


def _scenario(values: dict[str, float], experiment: str, duration: float, load: str):
    """The rig's closed loop from the applied table: ``(loop, params, limits)``, validated."""
    controller = CONTROLLERS[int(values["controller"])]
    deformation = DEFORMATIONS[int(values["deformation"])]
    gains = {k: float(values[k]) for k in CORE_PARAMS}
    loop, params = fj.motor_scenario(
        controller,
        deformation,
        load=load,
        experiment=experiment,
        T=duration,
        dt=float(values["dt"]),
        h_max=BUFFER,
        **gains,
    )
    loop = loop.replace(model=RigActuator())
    limits = RigLimits(*(float(values[k]) for k in RigLimits._fields))
    params = params._replace(model=limits)
    fj.validate(loop, params)
    return loop, as_dtype(params, jnp.dtype(loop.dtype)), limits


def _samples(i0: int, rows, t, q_nom, limits: RigLimits) -> list[Sample]:
    """Telemetry of steps ``i0 …`` from rows of (record..., angle, status after the step)."""
    out = []
    for k in range(len(rows)):
        r = rows[k]
        q = q_nom[k] - r[_COL["e_meas"]]  # what the encoder read
        qd, qdd, status = r[_COL["qd_meas"]], r[_COL["qdd_meas"]], int(r[_ANGLE + 1])
        flags = status
        if abs(r[_COL["qdd_def"]]) > limits.pwm_limit:
            flags |= Flag.PWM_LIMITED
        if abs(qd) > limits.vel_limit:
            flags |= Flag.VEL_LIMITED
        if abs(q) > limits.pos_limit:
            flags |= Flag.POS_LIMIT
        out.append(
            Sample(
                i0 + k,
                float(t[k]),
                float(q_nom[k]),
                float(q),
                float(r[_COL["e_meas"]]),
                float(r[_COL["Q"]]),
                float(r[_COL["qdd_des"]]),
                float(r[_COL["qdd_def"]]),
                float(qd),
                float(qdd),
                float(r[_ANGLE]),
                int(flags),
            )
        )
    return out


class Experiment:
    """One experiment on the emulated rig: build from the applied table, then :meth:`advance`.

    The JAX core is the controller (``fpic rig emulate --controller jax``, the default).
    """

    def __init__(self, values: dict[str, float], experiment: str, duration: float, load: str):
        loop, self.params, self.limits = _scenario(values, experiment, duration, load)
        self.dt = loop.dt
        self.n_steps = loop.n_steps
        self.loop = loop.replace(n_steps=CHUNK)
        self.carry = _init(self.loop, self.params)
        self.i = 0

    @property
    def done(self) -> bool:
        return self.i >= self.n_steps

    def advance(self) -> list[Sample]:
        """The next chunk of control steps as telemetry samples (fewer at the end)."""
        i0 = jnp.asarray(self.i, jnp.int32)
        self.carry, rows, t, q_nom = _run_chunk(self.loop, self.params, self.carry, i0)
        rows, t, q_nom = np.asarray(rows), np.asarray(t), np.asarray(q_nom)
        count = min(CHUNK, self.n_steps - self.i)
        out = _samples(self.i, rows[:count], t, q_nom, self.limits)
        self.i += count
        return out

    def close(self) -> None:
        """Nothing to free (the firmware experiment gives its controller back here)."""


@functools.partial(jax.jit, static_argnums=0)
def _chunk_inputs(loop, params, i0):
    xs = fj.step_inputs(loop, params, start=i0, length=CHUNK)
    return xs.t, xs.q_nom[:, 0], xs.qd_nom[:, 0], xs.qdd_nom[:, 0]


class MotorPlant:
    """Plain-float mirror of :class:`fpic_jax.DCMotor` and :func:`fpic_jax.integrate` (one joint).

    Same expressions in the same order; only the transcendental functions (libm here, XLA's
    there) may differ in the last bit. ``params``: a :class:`fpic_jax.MotorParams`.
    """

    def __init__(self, params, dt: float, substeps: int):
        P = {k: float(v) for k, v in params._asdict().items()}
        self.P, self.dt, self.substeps = P, float(dt), int(substeps)
        self.h = self.dt / self.substeps
        self._inertia = P["J"] + P["theta_w"]
        self._spring = P["D_s"] * P["l_e"] * P["l_t"]
        self._l2 = P["l_e"] * P["l_e"] + P["l_t"] * P["l_t"]
        self._2lelt = 2.0 * P["l_e"] * P["l_t"]

    def accel(self, q: float, qd: float, u: float) -> float:
        """q̈ [rad/s²] at (q, q̇) for the duty ``u`` (saturated at ±u_max, as the bridge does)."""
        P = self.P
        u = min(max(u, -P["u_max"]), P["u_max"])
        L = math.sqrt(self._l2 - self._2lelt * math.cos(q))
        spring = self._spring * math.sin(q) * (1.0 - P["l_r0"] / L)
        torque = (
            P["tau_s"] * (u / P["u_max"] - qd / P["omega0"])
            - P["b"] * qd
            - P["tau_c"] * math.tanh(qd / P["v_s"])
            - spring
        )
        return torque / self._inertia

    def integrate(self, q: float, qd: float, u: float) -> tuple[float, float, float]:
        """One control period with ``u`` held: ``(q, q̇, q̈ realised over the period)``."""
        h = self.h
        if self.substeps == 1:
            qdd = self.accel(q, qd, u)
            qd = qd + h * qdd
            return q + h * qd, qd, qdd
        qd0 = qd
        for _ in range(self.substeps):
            qd = qd + h * self.accel(q, qd, u)
            q = q + h * qd
        return q, qd, (qd - qd0) / self.dt


def rig_output_stage(limits: RigLimits, q_meas: float, qd_meas: float, qdd_def: float) -> float:
    """:class:`RigActuator` in plain floats: the PWM applied for ``qdd_def``."""
    u = qdd_def if math.isfinite(qdd_def) else 0.0
    u = min(max(u, -limits.pwm_limit), limits.pwm_limit)
    if (qd_meas > limits.vel_limit and u > 0) or (qd_meas < -limits.vel_limit and u < 0):
        return 0.0
    if (q_meas > limits.pos_limit and u > 0) or (q_meas < -limits.pos_limit and u < 0):
        return 0.0
    return u


class FirmwareExperiment:
    """The same experiment with the C++ firmware core as the controller (firmware in the loop).

    Each control step: encoder count of the emulated shaft → :class:`FirmwareController`
    (sensing, block, deformation: the board's code) → the rig's output stage
    (:func:`rig_output_stage`) → :class:`MotorPlant` integrates one δt. Status as the JAX core
    sets it (NONFINITE from the record, DIVERGED from the true error, R_EXCEEDED from the core,
    SATURATED from the plant), so the telemetry, limits and end reasons are the JAX
    experiment's. ``lib``: a loaded firmware library (default: built and cached).
    """

    def __init__(
        self, values: dict[str, float], experiment: str, duration: float, load: str, lib=None
    ):
        from .firmware.bindings import FirmwareController, params_from_values

        resolution = float(fj.SensingParams().resolution)
        params_from_values(values, resolution)  # unsupported block/deformation: say so first
        loop, self.params, self.limits = _scenario(values, experiment, duration, load)
        self.resolution = float(self.params.sensing.resolution)
        self.dt, self.n_steps, self.max_error = loop.dt, loop.n_steps, float(loop.max_error)
        self.loop = loop.replace(n_steps=CHUNK)
        self.plant = MotorPlant(self.params.plant, loop.dt, loop.substeps)
        self.u_max = float(self.params.plant.u_max)
        self.q = float(self.params.q0[0])
        self.qd = float(self.params.qd0[0])
        self.status = 0
        self.controller = FirmwareController(values, self.resolution, lib)
        self.i = 0

    @property
    def done(self) -> bool:
        return self.i >= self.n_steps

    def advance(self) -> list[Sample]:
        """The next chunk of control steps as telemetry samples (fewer at the end)."""
        count = min(CHUNK, self.n_steps - self.i)
        t, q_nom, qd_nom, qdd_nom = (
            np.asarray(a).tolist()
            for a in _chunk_inputs(self.loop, self.params, jnp.asarray(self.i, jnp.int32))
        )
        rows = np.full((count, _ANGLE + 2), np.nan)
        for k in range(count):
            rows[k] = self._step(q_nom[k], qd_nom[k], qdd_nom[k])
        out = _samples(self.i, rows, t, q_nom, self.limits)
        self.i += count
        return out

    def _step(self, q_nom: float, qd_nom: float, qdd_nom: float) -> list[float]:
        """One control step: the row (record..., angle, status after the step)."""
        nan = math.nan
        if self.status & fj.ERROR_MASK:
            return [nan] * (_ANGLE + 1) + [float(self.status)]
        q, qd = self.q, self.qd
        o = self.controller.step(round(q / self.resolution), q_nom, qd_nom, qdd_nom)
        Q = rig_output_stage(self.limits, o.q_meas, o.qd_meas, o.qdd_def)
        self.q, self.qd, qdd = self.plant.integrate(q, qd, Q)
        e = q_nom - q
        fields = dict(
            q=q,
            qd=qd,
            e=e,
            e_meas=o.e_meas,
            qd_meas=o.qd_meas,
            qdd_meas=o.qdd_meas,
            Q=Q,
            qdd_des=o.qdd_des,
            qdd_def=o.qdd_def,
            qdd=qdd,
        )
        record = [fields[k] for k in fj.RECORDED_FIELDS] + [o.angle]
        finite = all(math.isfinite(x) for x in record) and math.isfinite(self.q + self.qd)
        flags = (
            (0 if finite else int(fj.Status.NONFINITE))
            | (int(fj.Status.DIVERGED) if abs(e) > self.max_error else 0)
            | (o.status & (int(fj.Status.R_EXCEEDED) | int(fj.Status.NONFINITE)))
            | (int(fj.Status.SATURATED) if abs(Q) > self.u_max else 0)
        )
        self.status |= flags
        if self.status & fj.ERROR_MASK:
            record = [nan] * len(record)
        return record + [float(self.status)]

    def close(self) -> None:
        """Give the controller back to the firmware core's pool."""
        self.controller.close()
