"""The emulated board's physics and controller: the core's motor scenario, stepped in chunks.

One control law in the codebase: the ClosedLoop comes from :func:`fpic_jax.motor_scenario` and
the run streams through :func:`fpic_jax.rollout`, resumed from its carried state in jitted chunks
of ``CHUNK`` steps (one compile: the start step is traced). The only rig
part is :class:`RigActuator`, the board's output stage in place of the scenario's identity
model: it clamps the PWM to ``pwm_limit`` and refuses drive that would push the shaft further
past ``vel_limit`` or ``pos_limit``, whatever the gains.

:class:`FirmwareExperiment` is the same experiment with the C++ firmware core as the controller
(firmware in the loop): the plant is :class:`MotorPlant`, a plain-float mirror of the core's
motor and integrator, and the output stage :func:`rig_output_stage`, RigActuator's mirror; both
are checked against fpic_jax, and the telemetry against :class:`Experiment`'s, in the tests.
:class:`OpenLoopExperiment` drives the JAX plant with an excitation (chirp, prbs, steps, ramp,
reversals). All
three are :class:`ChunkedExperiment`: the emulator's ``done``/``advance``/``close`` protocol,
the chunk loop, and the rig's limit flags (:func:`limit_flags`) written once.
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

from .messages import Flag, Sample
from .params_table import CONTROLLERS, DEFORMATIONS

#: Control steps per jitted call.
CHUNK = 50
#: Parameters passed to the core by name: every control parameter and the rig's sensing ones.
CORE_PARAMS = fj.PARAMS.names("control") + tuple(
    p.name for p in fj.PARAMS.group("sensing") if p.rig_index is not None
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


class Telemetry(NamedTuple):
    """What one step's telemetry sample is built from (floats; one joint)."""

    t: float  #: [s]
    q_nom: float  #: q^N(t_i) [rad]
    e_meas: float  #: error the controller saw [rad]
    Q: float  #: PWM applied
    qdd_des: float
    qdd_def: float
    qd_meas: float  #: [rad/s]
    qdd_meas: float  #: [rad/s²]
    angle: float  #: λ_a·φ [rad]
    status: int  #: the run's status after the step (Status flags)


def _statuses(loop, params, before, out, start):
    """The run's status after each step of the chunk ``out`` (a :class:`fpic_jax.Rollout` of
    the steps from ``start`` on, from the state ``before``), as the board reports it: the flags
    so far (SATURATED, the one flag that does not stop the run, from each step's Q), and the
    final status from the stopping step on."""
    saturated = jax.vmap(lambda Q: loop.plant.saturated(params.plant, Q))(out.trajectory.Q)
    running = before.status | jnp.where(jnp.cumsum(saturated) > 0, int(fj.Status.SATURATED), 0)
    i = start + jnp.arange(loop.n_steps)
    stopped = (out.status_step >= 0) & (i >= out.status_step)
    return jnp.where(stopped, out.status, running)


@functools.partial(jax.jit, static_argnums=0)
def _run_chunk(loop, params, state, start):
    """``CHUNK`` core steps from step ``start`` and state ``state``: ``(state, Telemetry)``."""
    out = fj.rollout(loop, params, state=state, start=start)
    records = {k: getattr(out.trajectory, k) for k in Telemetry._fields[:-1]}
    joint = {k: a if a.ndim == 1 else a[:, 0] for k, a in records.items()}
    return out.state, Telemetry(**joint, status=_statuses(loop, params, state, out, start))


def kernel_taps(kernel, H: int) -> np.ndarray:
    """The rig kernel's ``(H,)`` normalised taps C_ℓ (a :class:`~.params_table.RigKernel`;
    soe: Σ_k w_k r_k^ℓ / Z, as core/kernel.hpp defines it; the paper kernel: Eq. 34)."""
    if kernel.kind == "soe":
        ell = np.arange(H)[:, None]
        c = (np.asarray(kernel.weights) * np.asarray(kernel.rates) ** ell).sum(axis=1)
    elif kernel.kind == "taps":
        c = np.zeros(H)
        c[: kernel.n] = kernel.taps
    else:
        raise ValueError("the paper kernel has no taps here: fpic_jax computes them")
    return c / c.sum()


def _with_rig_kernel(loop, params, kernel, H: int):
    """The JAX loop with the rig's kernel: the block's weighted sum as H free taps
    (fpic_jax's ``taps(M)`` kernel, M = H, logits log C_ℓ): the same kernel as the board's soe
    or taps set, summed exactly (the JAX side needs no fit)."""
    if kernel.kind == "paper":
        return loop, params
    if not all(hasattr(fj, name) for name in ("Taps", "TapsParams", "with_kernel_choice")):
        raise ValueError(
            f"the JAX controller cannot run the {kernel.kind} kernel (fpic_jax has no taps "
            "kernel in this build): run the firmware controller (--controller firmware)"
        )
    c = kernel_taps(kernel, H)
    with np.errstate(divide="ignore"):
        logits = jnp.asarray(np.log(c))
    loop, params = fj.with_kernel_choice(loop, params, fj.Taps(H))
    return loop, params._replace(kernel=fj.TapsParams(logits))


def _scenario(values: dict[str, float], experiment: str, duration: float, load: str,
              plant=None, kernel=None):
    """The rig's closed loop from the applied table: ``(loop, params, limits)``, validated.

    ``plant``: the emulated motor's physical constants that differ from the defaults
    (``{"J": 0.026}``; MotorParams fields). ``kernel``: the rig's kernel (a
    :class:`~.params_table.RigKernel`; default the paper's)."""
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
        h_max=int(values["H"]),  # the applied H (≤ BUFFER): no ring longer than the window
        **gains,
        **dict(plant or {}),
    )
    if kernel is not None and controller == "wspd":
        loop, params = _with_rig_kernel(loop, params, kernel, int(values["H"]))
    loop = loop.replace(model=RigActuator())
    limits = RigLimits(*(float(values[k]) for k in RigLimits._fields))
    params = params._replace(model=limits)
    fj.validate(loop, params)
    return loop, params, limits


def limit_flags(limits: RigLimits, drive: float, qd: float, q: float) -> int:
    """The rig's limit flags of one step: PWM_LIMITED when the drive asked for (the output
    stage's input) exceeds ``pwm_limit``, VEL_LIMITED when the rate ``qd`` [rad/s] exceeds
    ``vel_limit``, POS_LIMIT when the position ``q`` [rad] exceeds ``pos_limit`` (in size)."""
    flags = 0
    if abs(drive) > limits.pwm_limit:
        flags |= Flag.PWM_LIMITED
    if abs(qd) > limits.vel_limit:
        flags |= Flag.VEL_LIMITED
    if abs(q) > limits.pos_limit:
        flags |= Flag.POS_LIMIT
    return int(flags)


def _sample(step: int, r: Telemetry, limits: RigLimits) -> Sample:
    """The telemetry sample of control step ``step``; flags: the status and the limits hit."""
    q = r.q_nom - r.e_meas  # what the encoder read
    flags = int(r.status) | limit_flags(limits, r.qdd_def, r.qd_meas, q)
    return Sample(
        step,
        float(r.t),
        float(r.q_nom),
        float(q),
        float(r.e_meas),
        float(r.Q),
        float(r.qdd_des),
        float(r.qdd_def),
        float(r.qd_meas),
        float(r.qdd_meas),
        float(r.angle),
        int(flags),
    )


class ChunkedExperiment:
    """An experiment the emulated rig streams: ``n_steps`` control steps of ``dt`` [s], built
    from the applied table, run :data:`CHUNK` steps at a time.

    The emulator's protocol: :meth:`advance` while not :attr:`done`, then :meth:`close` (also
    after a stop). A subclass sets ``dt``, ``n_steps`` and ``limits`` (:class:`RigLimits`) and
    computes the samples of a chunk in :meth:`_chunk`.
    """

    dt: float
    n_steps: int
    limits: RigLimits
    i = 0  #: the next control step

    @property
    def done(self) -> bool:
        return self.i >= self.n_steps

    def advance(self) -> list[Sample]:
        """The next chunk of control steps as telemetry samples (fewer at the end)."""
        count = min(CHUNK, self.n_steps - self.i)
        out = self._chunk(count)
        self.i += count
        return out

    def _chunk(self, count: int) -> list[Sample]:
        """The samples of control steps ``i`` to ``i + count - 1`` (``count`` ≤ CHUNK)."""
        raise NotImplementedError

    def close(self) -> None:
        """Free what the experiment holds (nothing, unless a subclass says otherwise)."""


class Experiment(ChunkedExperiment):
    """One experiment on the emulated rig: build from the applied table, then :meth:`advance`.

    The JAX core is the controller (``fpic rig emulate --controller jax``, the default).
    """

    def __init__(self, values: dict[str, float], experiment: str, duration: float, load: str,
                 plant=None, kernel=None):
        loop, self.params, self.limits = _scenario(values, experiment, duration, load, plant,
                                                   kernel)
        self.dt = loop.dt
        self.n_steps = loop.n_steps
        self.loop = loop.replace(n_steps=CHUNK)
        self.state = fj.initial_state(self.loop, self.params)

    def _chunk(self, count: int) -> list[Sample]:
        start = jnp.asarray(self.i, jnp.int32)
        self.state, telemetry = _run_chunk(self.loop, self.params, self.state, start)
        rows = zip(*(np.asarray(a)[:count].tolist() for a in telemetry), strict=True)
        return [_sample(self.i + k, Telemetry(*r), self.limits) for k, r in enumerate(rows)]


@functools.partial(jax.jit, static_argnums=0)
def _chunk_inputs(loop, params, i0):
    xs = fj.step_inputs(loop, params, start=i0, length=CHUNK)
    return xs.t, xs.q_nom[:, 0], xs.qd_nom[:, 0], xs.qdd_nom[:, 0]


class MotorPlant:
    """Plain-float mirror of :class:`fpic_jax.DCMotor` and :func:`fpic_jax.integrate` (one joint),
    the bench's effects (``fpic_jax._effects``) and the two-mass backlash plant included.

    Same expressions in the same order; only the transcendental functions (libm here, XLA's
    there) may differ in the last bit. ``params``: a :class:`fpic_jax.MotorParams`; the
    backlash plant when ``params.backlash`` > 0 (as :func:`fpic_jax.motor_plant` picks it).
    """

    def __init__(self, params, dt: float, substeps: int):
        P = {k: float(v) for k, v in params._asdict().items()}
        self.P, self.dt, self.substeps = P, float(dt), int(substeps)
        self.h = self.dt / self.substeps
        self._inertia = P["J"] + P["theta_w"]
        self._spring = P["D_s"] * P["l_e"] * P["l_t"]
        self._l2 = P["l_e"] * P["l_e"] + P["l_t"] * P["l_t"]
        self._2lelt = 2.0 * P["l_e"] * P["l_t"]
        self.backlash = P["backlash"] > 0
        #: the backlash plant's motor side (q_m, q̇_m), set by :meth:`home` and carried
        self.q_m = self.qd_m = 0.0

    def home(self, q: float, qd: float = 0.0) -> None:
        """The motor side at the output's (q, q̇): the mesh centred in its play."""
        self.q_m, self.qd_m = q, qd

    def _hyperbolas(self, x: float, d: float) -> tuple[float, float]:
        """``fpic_jax._effects._hyperbolas``: ``√((x ± d)² + ε²)``, ``ε = d/κ``."""
        eps = d / self.P["sharpness"] if d > 0 else 1.0
        e2 = eps * eps
        return math.sqrt((x + d) ** 2 + e2), math.sqrt((x - d) ** 2 + e2)

    def _soft_clip(self, x: float, d: float) -> float:
        a, b = self._hyperbolas(x, d)
        return 0.5 * (a - b)

    def _spring_torque(self, q: float) -> float:
        L = math.sqrt(self._l2 - self._2lelt * math.cos(q))
        return self._spring * math.sin(q) * (1.0 - self.P["l_r0"] / L)

    def _current(self, u: float, qd: float) -> float:
        """``fpic_jax.drive_current``: deadband, supply sag, current limit."""
        P = self.P
        a = (u - self._soft_clip(u, P["deadband"])) / P["u_max"]
        w = qd / P["omega0"]
        i0 = a - w
        volts = 1.0 - P["sag"] * abs(a * i0)
        i = a * volts - w
        if P["i_lim"] > 0:
            i = min(max(i, -P["i_lim"]), P["i_lim"])
        return i

    def _stribeck(self, qd: float, t: float) -> float:
        r = qd / self.P["v_st"]
        return self.P["tau_st"] * math.exp(-(r * r)) * t

    def accel(self, q: float, qd: float, u: float) -> float:
        """q̈ [rad/s²] at (q, q̇) for the duty ``u`` (saturated at ±u_max, as the bridge does)."""
        P = self.P
        u = min(max(u, -P["u_max"]), P["u_max"])
        t = math.tanh(qd / P["v_s"])
        torque = (
            P["tau_s"] * self._current(u, qd)
            - P["b"] * qd
            - P["tau_c"] * t
            - self._stribeck(qd, t)
            - self._spring_torque(q)
        )
        return torque / self._inertia

    def _substep(self, q: float, qd: float, u: float) -> tuple[float, float]:
        """``fpic_jax.DCMotor.substep``: one step of the two-mass plant (motor side carried)."""
        P, h = self.P, self.h
        u = min(max(u, -P["u_max"]), P["u_max"])
        gap, half = self.q_m - q, 0.5 * P["backlash"]
        a, b = self._hyperbolas(gap, half)
        touch = 1.0 - 0.5 * ((gap + half) / a - (gap - half) / b)
        mesh = P["k_g"] * (gap - 0.5 * (a - b)) + P["c_g"] * touch * (self.qd_m - qd)
        t = math.tanh(self.qd_m / P["v_s"])
        friction = P["b"] * self.qd_m + P["tau_c"] * t + self._stribeck(self.qd_m, t)
        qdd_m = (P["tau_s"] * self._current(u, self.qd_m) - friction - mesh) / P["J"]
        qdd = (mesh - self._spring_torque(q)) / P["theta_w"]
        qd_m, qd = self.qd_m + h * qdd_m, qd + h * qdd
        self.q_m, self.qd_m = self.q_m + h * qd_m, qd_m
        return q + h * qd, qd

    def integrate(self, q: float, qd: float, u: float) -> tuple[float, float, float]:
        """One control period with ``u`` held: ``(q, q̇, q̈ realised over the period)``."""
        h = self.h
        qd0 = qd
        if self.backlash:
            for _ in range(self.substeps):
                q, qd = self._substep(q, qd, u)
            return q, qd, (qd - qd0) / self.dt
        if self.substeps == 1:
            qdd = self.accel(q, qd, u)
            qd = qd + h * qdd
            return q + h * qd, qd, qdd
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


class FirmwareExperiment(ChunkedExperiment):
    """The same experiment with the C++ firmware core as the controller (firmware in the loop).

    Each control step: encoder count of the emulated shaft → :class:`FirmwareController`
    (sensing, block, deformation: the board's code) → the rig's output stage
    (:func:`rig_output_stage`) → :class:`MotorPlant` integrates one δt. Status as the JAX core
    sets it (NONFINITE from the record, DIVERGED from the true error, R_EXCEEDED from the core,
    SATURATED from the plant), so the telemetry, limits and end reasons are the JAX
    experiment's. ``lib``: a loaded firmware library (default: built and cached).
    """

    def __init__(
        self, values: dict[str, float], experiment: str, duration: float, load: str, lib=None,
        plant=None, kernel=None,
    ):
        from .firmware.bindings import FirmwareController, params_from_values

        resolution = float(fj.SensingParams().resolution)
        params_from_values(values, resolution)  # unsupported block/deformation: say so first
        loop, self.params, self.limits = _scenario(values, experiment, duration, load, plant)
        self.resolution = float(self.params.sensing.resolution)
        self.dt, self.n_steps, self.max_error = loop.dt, loop.n_steps, float(loop.max_error)
        self.loop = loop.replace(n_steps=CHUNK)
        self.plant = MotorPlant(self.params.plant, loop.dt, loop.substeps)
        self.u_max = float(self.params.plant.u_max)
        self.q = float(self.params.q0[0])
        self.qd = float(self.params.qd0[0])
        self.plant.home(self.q, self.qd)
        self.status = 0
        self.controller = FirmwareController(values, self.resolution, lib, kernel=kernel)

    def _chunk(self, count: int) -> list[Sample]:
        t, q_nom, qd_nom, qdd_nom = (
            np.asarray(a).tolist()
            for a in _chunk_inputs(self.loop, self.params, jnp.asarray(self.i, jnp.int32))
        )
        return [
            _sample(self.i + k, self._step(t[k], q_nom[k], qd_nom[k], qdd_nom[k]), self.limits)
            for k in range(count)
        ]

    def _step(self, t: float, q_nom: float, qd_nom: float, qdd_nom: float) -> Telemetry:
        """One control step at ``t`` [s]: its Telemetry (NaN from the stopping step on)."""
        if self.status & fj.ERROR_MASK:
            return self._stopped(t, q_nom)
        q, qd = self.q, self.qd
        o = self.controller.step(round(q / self.resolution), q_nom, qd_nom, qdd_nom)
        Q = rig_output_stage(self.limits, o.q_meas, o.qd_meas, o.qdd_def)
        self.q, self.qd, qdd = self.plant.integrate(q, qd, Q)
        e = q_nom - q
        row = Telemetry(
            t,
            q_nom,
            e_meas=o.e_meas,
            Q=Q,
            qdd_des=o.qdd_des,
            qdd_def=o.qdd_def,
            qd_meas=o.qd_meas,
            qdd_meas=o.qdd_meas,
            angle=o.angle,
            status=0,
        )
        recorded = (q, qd, e, qdd, *row[2:-1])  # the record fpic_jax.step checks
        finite = all(math.isfinite(x) for x in recorded) and math.isfinite(self.q + self.qd)
        flags = (
            (0 if finite else int(fj.Status.NONFINITE))
            | (int(fj.Status.DIVERGED) if abs(e) > self.max_error else 0)
            | (o.status & (int(fj.Status.R_EXCEEDED) | int(fj.Status.NONFINITE)))
            | (int(fj.Status.SATURATED) if abs(Q) > self.u_max else 0)
        )
        self.status |= flags
        if self.status & fj.ERROR_MASK:
            return self._stopped(t, q_nom)
        return row._replace(status=self.status)

    def _stopped(self, t: float, q_nom: float) -> Telemetry:
        """The record of a step at or after the stop: NaN but the time, q^N and the status."""
        nan = math.nan
        return Telemetry(t, q_nom, nan, nan, nan, nan, nan, nan, nan, self.status)

    def close(self) -> None:
        """Give the controller back to the firmware core's pool."""
        self.controller.close()


# -- open-loop identification experiments (chirp, prbs, steps, ramp, reversals) ---------------


class _OpenLoopRecord(NamedTuple):
    q_meas: Any  #: encoder reading [rad]
    qd_meas: Any  #: filtered rate [rad/s]
    qdd_meas: Any  #: filtered acceleration [rad/s²]
    Q: Any  #: duty applied after the rig's limits


@functools.partial(jax.jit, static_argnums=0)
def _open_loop_chunk(loop, params, carry, start, u):
    """``len(u)`` open-loop steps of the JAX plant from ``carry`` = (PlantState, sensing
    state) at step ``start``: measure (the encoder chain) → the rig's limits on the generator's
    duty ``u`` → integrate one δt. Returns ``(carry, _OpenLoopRecord)``."""
    actuator = RigActuator()

    def one(c, x):
        plant, sens = c
        i, ui = x
        sens, m = loop.sensing.measure(params.sensing, sens, plant, None, i == 0, loop.dt)
        Q = actuator.force(params.model, m.q, m.qd, jnp.broadcast_to(ui, m.q.shape))
        plant = fj.integrate(loop.plant, params.plant, plant, Q, loop.dt, loop.substeps)
        return (plant, sens), _OpenLoopRecord(m.q[0], m.qd[0], m.qdd_prev[0], Q[0])

    i = start + jnp.arange(u.shape[0], dtype=jnp.int32)
    return jax.lax.scan(one, carry, (i, u))


class OpenLoopExperiment(ChunkedExperiment):
    """An identification experiment on the emulated rig: the duty from the excitation
    generator (:mod:`hardware.excitation`, the board's ``core/excitation.hpp``) through the
    rig's limits, instead of the controller's; the JAX plant and encoder chain as in
    :class:`Experiment` (the table's f_c, δt; the load and ``plant`` constants), starting at
    rest at q = 0.

    Telemetry as the board sends it: ``q_nom`` = 0 (no reference), ``e`` = −q, ``pwm`` the duty
    applied, ``qdd_des`` = ``qdd_def`` = the generator's sample, ``qd``/``qdd`` the filtered
    rates, ``angle`` = 0. Status: NONFINITE on a non-finite reading, DIVERGED when |q| exceeds
    the core's 100 rad, and the rig's POS_LIMIT (|q| > pos_limit) ends the run: the
    envelope that keeps an open-loop motor from running away.
    """

    def __init__(self, values: dict[str, float], experiment: str, duration: float, load: str,
                 plant=None):
        from .excitation import from_values

        loop, params, self.limits = _scenario(values, "setpoints", duration, load, plant)
        self.dt, self.n_steps = loop.dt, loop.n_steps
        self.loop = loop
        self.params = params
        self.max_error = float(loop.max_error)
        self.generator = from_values(experiment, values, self.n_steps)
        n = loop.n
        dtype = jnp.dtype(loop.dtype)
        zero = jnp.zeros((n,), dtype)
        self.carry = (fj.plant_state(loop.plant, params.plant, zero, zero),
                      loop.sensing.init(params.sensing, n, dtype))
        self.status = 0

    def _chunk(self, count: int) -> list[Sample]:
        u = self.generator.next(count)
        padded = np.zeros(CHUNK)
        padded[:count] = u
        self.carry, rec = _open_loop_chunk(self.loop, self.params, self.carry,
                                           jnp.asarray(self.i, jnp.int32), jnp.asarray(padded))
        rows = zip(*(np.asarray(a)[:count].tolist() for a in rec), strict=True)
        return [self._sample(self.i + k, float(u[k]), q, qd, qdd, Q)
                for k, (q, qd, qdd, Q) in enumerate(rows)]

    def _sample(self, step: int, u: float, q: float, qd: float, qdd: float, Q: float) -> Sample:
        finite = all(math.isfinite(x) for x in (q, qd, qdd, Q))
        self.status |= (0 if finite else int(fj.Status.NONFINITE)) | (
            int(fj.Status.DIVERGED) if abs(q) > self.max_error else 0)
        flags = self.status | limit_flags(self.limits, u, qd, q)
        t = float(step) * self.dt
        return Sample(step, t, 0.0, q, -q, Q, u, u, qd, qdd, 0.0, int(flags))
