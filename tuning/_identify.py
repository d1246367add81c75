"""Identification: fit a plant's physical parameters to logged experiments (sim-to-real).

Method (simulation error, open loop, multiple shooting):

* Each log (:class:`tuning.ExperimentLog`: time, encoder position, applied input) is cut into
  segments of ``segment`` seconds. Every segment's initial state ``(q, q̇)`` is an extra unknown,
  started from a local quadratic fit of the encoder; the plant is simulated from it **driven by
  the logged input** (``u[i]`` held over a period, :func:`fpic_jax.integrate` with the log's
  period and ``plant_dt`` sub-steps), so a long log never diverges: errors cannot accumulate
  past a segment.
* Residuals: simulated minus measured position, divided by the measurement's standard deviation
  (the encoder's quantisation, ``count/√12``, unless ``noise`` is given).
* Unknowns: ``log p`` of the fitted parameters inside bounds (a logistic map of the box
  ``[p₀/10, 10·p₀]`` ∩ the registry's interval unless given), plus the segment states. The one
  least-squares implementation, :class:`tuning.LevenbergMarquardt`, with the Jacobian assembled
  from its structure (``jac=``): one forward-mode pass per segment with ``k + 2n`` tangents (the
  parameters and the segment's own state; the state columns block diagonal). Compiled once per
  structure (plant, fitted names, each log's period and shape); data are arguments.
* Uncertainty: ``Cov(log p) = s²·τ·(J⊥ᵀJ⊥)⁻¹`` with ``J⊥`` the parameter columns with the segment
  states profiled out, ``s²`` the residual variance and ``τ`` the residuals' integrated
  correlation time (quantisation and model errors are correlated in time; τ counts the
  independent samples). Standard errors by the delta method; correlations from the same matrix.
* Identifiability: before the fit, the SVD of ``J⊥/σ`` at the start finds directions the logs
  cannot see (structural, or a standard error > ``max_rel_std``): each is named
  (:func:`tuning._identifiability.describe_direction`) and one of its parameters is held (the
  plant's ``fix_priority``); after the fit the same test on the fitted Jacobian, refitting
  without what is still undetermined. A value is never reported for what the data cannot tell.
* Held-parameter sensitivities ``d log p̂/d log h`` (``fit["held_sensitivity"]``): how far each
  estimate moves when a held value is wrong, i.e. what it is relative to.

The motor rig (:func:`motor_spec`): from position and PWM only, every torque and the inertia
scale together (``J + θ_w``, ``τ_s``, ``b``, ``τ_c``, ``D_s``: dividing Eq. 37 by ``J + θ_w``
leaves ``τ_s/(J+θ_w)``, ``(τ_s/ω₀ + b)/(J+θ_w)``, ``τ_c/(J+θ_w)``, ``D_s/(J+θ_w)`` and ``v_s``).
So ``τ_s`` is held at its datasheet value (the anchor), ``θ_w`` is tied into ``J`` (only the sum
acts) and ``b`` into ``ω₀`` (only ``τ_s/ω₀ + b`` acts); the fitted ``J``, ``ω₀``, ``τ_c``, ``D_s``
are relative to that anchor, and the four ratios above are reported with their errors: those are
what the logs determine. A plant with these values reproduces the identified dynamics exactly.

Python API (published for ``fpic demo --identify`` and the command ``fpic identify``)::

    import tuning
    logs = [tuning.load_log("chirp.csv", u_limit=255), tuning.load_log("traj.csv", u_limit=255)]
    result = tuning.identify(logs, tuning.motor_spec(load="1"))   # fit J, omega0, tau_c, D_s
    result.values, result.std_errors, result.combinations, result.statements
    record = result.model_record()           # fpic-model/1 (fpic_jax.save_model)
    overrides = result.overrides()           # {"J": ..., ...}: motor_scenario(**overrides)

A user's plant (any :class:`fpic_jax.Plant`, e.g. a :class:`fpic_jax.LagrangianPlant`)::

    spec = tuning.PlantSpec(my_plant, {"m": 1.0, "l": 0.5, "g": 9.81}, name="pendulum")
    result = tuning.identify(logs, spec, fit=("m", "l"))   # params: a NamedTuple or a dict

(a runnable example: docs/identify.md, tests/test_identify_lagrangian.py).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj

from ._bijection import logit_np, logsigmoid, sigmoid_grad_np, sigmoid_np
from ._identifiability import (
    Direction,
    choose_to_fix,
    correlation_time,
    profile_out,
    weak_directions,
)
from ._logs import ExperimentLog, make_log
from ._lsq import LevenbergMarquardt

__all__ = [
    "Combination",
    "Identification",
    "PlantSpec",
    "Prediction",
    "fit_metrics",
    "identify",
    "motor_spec",
    "predict",
    "puma_spec",
    "simulate_log",
]

#: Default bound factor around the start value of a fitted parameter (the box [p/F, F·p]).
BOUND_FACTOR = 10.0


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
}


def motor_spec(load: str = "none", **overrides) -> PlantSpec:
    """The rig (:class:`fpic_jax.DCMotor`) with ``load`` mounted, start values from the
    registry (``overrides``: MotorParams fields). Fits ``J, omega0, tau_c`` (and ``D_s`` when a
    spring is mounted); see the module docstring for why the others are held."""
    params = fj.motor_params(load, **overrides)
    fit = ("J", "omega0", "tau_c") + (("D_s",) if float(params.D_s) > 0 else ())
    held = {k: v for k, v in MOTOR_HELD.items() if k not in fit}
    combos = tuple(c for c in MOTOR_COMBINATIONS
                   if float(params.D_s) > 0 or not c.name.startswith("D_s"))
    return PlantSpec(
        fj.dc_motor, params, "dc-motor", default_fit=fit,
        fix_priority=("theta_w", "tau_s", "b", "u_max", "v_s", "l_r0", "l_t", "l_e",
                      "omega0", "D_s", "tau_c", "J"),
        held=held, combinations=combos, plant_dt=float(fj.PARAMS["plant_dt"].default),
        u_limit=float(params.u_max), resolution=float(fj.SensingParams().resolution),
        extras={"load": str(load)}, known=("u_max",),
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


# --------------------------------------------------------------------------- the problem


class _LogData(NamedTuple):
    """One log cut into ``S`` segments padded to ``L`` rows: inputs ``u`` (S, L, n), measured
    ``y`` (S, L, n), ``mask`` (S, L, 1), start states ``x0`` (S, 2n), ``sigma`` [rad],
    ``starts`` (S,) and ``lengths`` (S,) in rows, ``substeps``."""

    u: np.ndarray
    y: np.ndarray
    mask: np.ndarray
    x0: np.ndarray
    sigma: float
    starts: np.ndarray
    lengths: np.ndarray
    substeps: int


def _local_state(t: np.ndarray, q: np.ndarray, window: int) -> np.ndarray:
    """``(q, q̇)`` (2n,) at ``t[0]`` from a quadratic least-squares fit of the first ``window``
    rows of ``q`` (N, n)."""
    w = min(window, len(t))
    tau = t[:w] - t[0]
    A = np.stack([np.ones(w), tau, tau * tau], axis=1) if w >= 3 else np.stack(
        [np.ones(w), tau], axis=1)
    coef, *_ = np.linalg.lstsq(A, q[:w], rcond=None)
    return np.concatenate([coef[0], coef[1] if len(coef) > 1 else np.zeros(q.shape[1])])


def _substeps(dt: float, plant_dt: float | None) -> int:
    return 1 if not plant_dt else max(1, int(round(dt / plant_dt)))


def _prepare(log: ExperimentLog, segment: float, plant_dt, noise) -> _LogData:
    N, n = log.q.shape
    L_target = max(10, int(round(segment / log.dt)))
    S = max(1, int(round(N / L_target)))
    edges = np.linspace(0, N, S + 1).round().astype(int)
    starts, lengths = edges[:-1], np.diff(edges)
    L = int(lengths.max())
    u = np.zeros((S, L, n))
    y = np.zeros((S, L, n))
    mask = np.zeros((S, L, 1))
    x0 = np.zeros((S, 2 * n))
    window = max(5, int(round(0.05 / log.dt)))
    for s, (a, m) in enumerate(zip(starts, lengths, strict=True)):
        u[s, :m], y[s, :m], mask[s, :m] = log.u[a:a + m], log.q[a:a + m], 1.0
        u[s, m:] = log.u[a + m - 1]
        x0[s] = _local_state(log.t[a:a + m], log.q[a:a + m], window)
    if noise is not None:
        sigma = float(noise)
    elif log.quantum:
        sigma = float(log.quantum) / math.sqrt(12.0)
    else:
        sigma = 1e-3
    return _LogData(u, y, mask, x0, sigma, starts, lengths, _substeps(log.dt, plant_dt))


def _segment_sim(plant, P, x0, u, dt: float, substeps: int):
    """Positions and velocities ``(L, n)`` at the rows of one segment from ``x0`` (2n,) under
    the inputs ``u`` (L, n) (row ``i``: the state before ``u[i]`` is applied)."""
    n = u.shape[-1]

    def body(state, ui):
        new = fj.integrate(plant, P, state, ui, dt, substeps)
        return new, (state.q, state.qd)

    s0 = fj.PlantState(x0[:n], x0[n:], jnp.zeros(n, x0.dtype))
    _, (q, qd) = jax.lax.scan(body, s0, u)
    return q, qd


def _build_params(kind, names: tuple, values):
    """A parameter pytree of ``kind`` (a NamedTuple class, or ``dict``) from ``values`` in
    ``names`` order."""
    items = {n: values[j] for j, n in enumerate(names)}
    return items if kind is dict else kind(**items)


@functools.lru_cache(maxsize=16)
def _kernels(plant, kind, names: tuple, fit_idx: tuple, statics: tuple):
    """The compiled residuals, Jacobian and Levenberg–Marquardt update of one problem
    structure (plant, parameter names, fitted indices, each log's ``(dt, substeps)``); the
    data, bounds and held values are arguments, so identifications of the same structure and
    shapes share the compiles.

    Arguments of each: ``u`` (k + Σ 2n·S) the unknowns, ``base`` (all names) every parameter's
    value (the fitted ones replaced), ``lo``, ``hi`` (k,) the log bounds, ``data`` per log
    ``(u (S, L, n), y (S, L, n), mask (S, L, 1), sigma)``.
    """
    k = len(fit_idx)
    idx = jnp.asarray(fit_idx, jnp.int32) if k else None

    def params(th, base, lo, hi):
        return _build_params(kind, names, base.at[idx].set(logsigmoid(th, lo, hi)))

    def split(u, data):
        th, out, o = u[:k], [], k
        for d in data:
            S, _, n = d[0].shape
            out.append(u[o:o + S * 2 * n].reshape(S, 2 * n))
            o += S * 2 * n
        return th, out

    def sim(P, x0, us, i):
        dt, sub = statics[i]
        return _segment_sim(plant, P, x0, us, dt, sub)

    def residuals(u, base, lo, hi, data):
        th, Xs = split(u, data)
        P = params(th, base, lo, hi)
        out = []
        for i, (us, y, mask, sigma) in enumerate(data):
            q, _ = jax.vmap(lambda x0, v, i=i: sim(P, x0, v, i))(Xs[i], us)
            out.append(((q - y) * mask / sigma).ravel())
        return jnp.concatenate(out)

    def jacobian(u, base, lo, hi, data):
        """``(m, k + Σ 2n·S)``: one forward-mode pass per segment with ``k + 2n`` tangents (the
        parameters and the segment's own state), so the state columns are block diagonal."""
        th, Xs = split(u, data)
        Jth, blocks = [], []
        for i, (us, _, mask, sigma) in enumerate(data):
            def f(t, x0, v, i=i):
                return sim(params(t, base, lo, hi), x0, v, i)[0]

            jt, jx = jax.vmap(jax.jacfwd(f, argnums=(0, 1)), in_axes=(None, 0, 0))(th, Xs[i], us)
            w = (mask / sigma)[..., None]
            S, L, n, r = jx.shape
            Jth.append((jt * w).reshape(S * L * n, k))
            blocks.append(jnp.einsum("slni,st->slnti", jx * w, jnp.eye(S)).reshape(S * L * n,
                                                                                  S * r))
        return jnp.concatenate([jnp.concatenate(Jth, axis=0),
                                jax.scipy.linalg.block_diag(*blocks)], axis=1)

    def update(state, base, lo, hi, data):
        lm = _lm(lambda v: residuals(v, base, lo, hi, data),
                 lambda v: jacobian(v, base, lo, hi, data))
        return lm.update(state)

    return jax.jit(residuals), jax.jit(jacobian), jax.jit(update)


def _lm(residuals, jac) -> LevenbergMarquardt:
    """The one least-squares implementation with identification's settings."""
    return LevenbergMarquardt(residuals, jac=jac, mu0=1e-3, max_step=2.0, min_step=1e-10)


class _Problem:
    """The least-squares problem of one fit: the fitted names, their bounds, the logs."""

    def __init__(self, spec: PlantSpec, logs, data, fit, start, bounds):
        self.spec, self.logs, self.data, self.fit = spec, logs, data, tuple(fit)
        self.start = start
        self.k = len(fit)
        self.n = logs[0].n
        lo, hi = [], []
        for name in fit:
            b_lo, b_hi = bounds[name]
            lo.append(math.log(b_lo))
            hi.append(math.log(b_hi))
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.sizes = [d.x0.size for d in data]
        self.offsets = np.cumsum([self.k] + self.sizes)[:-1]
        # every parameter's value, traced in the residuals (held-parameter sensitivities)
        names = tuple(spec.names)
        self.base0 = np.array([float(_get(start, n)) for n in names])
        kind = dict if isinstance(start, Mapping) else type(start)
        fit_idx = tuple(names.index(n) for n in self.fit)
        statics = tuple((float(log.dt), int(d.substeps)) for log, d in zip(logs, data,
                                                                            strict=True))
        self._res, self._jac, self._update = _kernels(spec.plant, kind, names, fit_idx,
                                                      statics)
        self.args = (jnp.asarray(self.lo), jnp.asarray(self.hi),
                     tuple((jnp.asarray(d.u), jnp.asarray(d.y), jnp.asarray(d.mask),
                            jnp.asarray(d.sigma)) for d in data))

    def residuals_jit(self, u, base=None):
        """The compiled residuals at ``u``, the held parameters at ``base`` (all names, in
        ``spec.names`` order; default: the start values)."""
        return self._res(u, jnp.asarray(self.base0 if base is None else base), *self.args)

    def jacobian_jit(self, u):
        return self._jac(u, jnp.asarray(self.base0), *self.args)

    def update(self, state):
        return self._update(state, jnp.asarray(self.base0), *self.args)

    # parameter maps -------------------------------------------------------------------
    def logp_np(self, th) -> np.ndarray:
        return sigmoid_np(th, self.lo, self.hi)

    def dlogp_np(self, th) -> np.ndarray:
        return sigmoid_grad_np(th, self.lo, self.hi)

    def params_np(self, th):
        vals = np.exp(self.logp_np(th))
        return _replace(self.start, {n: float(vals[i]) for i, n in enumerate(self.fit)})

    def split_residuals(self, r: np.ndarray) -> list[np.ndarray]:
        """The residual vector as per-log blocks ``(S, L, n)``."""
        sizes = [d.y.size for d in self.data]
        parts = np.split(np.asarray(r), np.cumsum(sizes)[:-1])
        return [p.reshape(d.y.shape) for p, d in zip(parts, self.data, strict=True)]

    def theta_of(self, values: Mapping[str, float]) -> np.ndarray:
        return logit_np(np.log([values[n] for n in self.fit]), self.lo, self.hi, margin=1e-6)

    def split(self, u):
        th = u[: self.k]
        Xs = [u[o:o + s].reshape(d.x0.shape) for o, s, d in
              zip(self.offsets, self.sizes, self.data, strict=True)]
        return th, Xs

    def u0(self, values, Xs=None) -> np.ndarray:
        Xs = Xs if Xs is not None else [d.x0 for d in self.data]
        return np.concatenate([self.theta_of(values)] + [x.ravel() for x in Xs])


# --------------------------------------------------------------------------- results


class Prediction(NamedTuple):
    """A simulated log: ``q``, ``qd`` (N, n) and its :func:`fit_metrics`."""

    q: np.ndarray
    qd: np.ndarray
    metrics: dict


def _derivative(q: np.ndarray, dt: float, half: int) -> np.ndarray:
    """Central difference over ±``half`` rows (one-sided at the ends) ``(N, n)`` [rad/s]."""
    N = q.shape[0]
    i = np.arange(N)
    a, b = np.clip(i - half, 0, N - 1), np.clip(i + half, 0, N - 1)
    return (q[b] - q[a]) / ((b - a)[:, None] * dt)


def _nrmse_vaf(y: np.ndarray, yhat: np.ndarray) -> tuple[float, float]:
    e = y - yhat
    dev = y - y.mean(axis=0)
    den = float(np.sum(dev * dev))
    nrmse = float(np.sqrt(np.sum(e * e) / den)) if den > 0 else math.inf
    var_y = float(np.var(y))
    vaf = float(100.0 * (1.0 - np.var(e) / var_y)) if var_y > 0 else -math.inf
    return nrmse, vaf


def fit_metrics(log: ExperimentLog, q_sim: np.ndarray) -> dict:
    """Position NRMSE (``‖y − ŷ‖/‖y − ȳ‖``, 0 = perfect) and VAF [%] (``100·(1 − var(y − ŷ)/
    var(y))``), and the same of the velocity derived from both by a central difference over
    ±25 ms (the encoder's velocity, never a true one); ``rms`` of the position error [rad]."""
    q_sim = np.asarray(q_sim)
    nr, vaf = _nrmse_vaf(log.q, q_sim)
    half = max(1, int(round(0.025 / log.dt)))
    vr, vvaf = _nrmse_vaf(_derivative(log.q, log.dt, half), _derivative(q_sim, log.dt, half))
    return {"nrmse_q": nr, "vaf_q": vaf, "nrmse_qd": vr, "vaf_qd": vvaf,
            "rms_q": float(np.sqrt(np.mean((log.q - q_sim) ** 2)))}


@dataclasses.dataclass(frozen=True, eq=False)
class Identification:
    """The result of :func:`identify`.

    Attributes:
        spec: the :class:`PlantSpec`; ``params`` the identified plant parameters (the held ones
            at their start values), a pytree of ``spec.params``' type.
        fitted: the names fitted; ``values``/``std_errors``/``rel_std`` for them (std in the
            parameter's unit; rel = std/value); ``correlation`` ``(k, k)`` in ``fitted`` order.
        held: ``{name: reason}`` of what was not fitted (held, tied, or found unidentifiable).
        combinations: ``[{"name", "text", "value", "std_error"}]``: identifiable combinations.
        directions: the invisible directions found (:class:`tuning._identifiability.Direction`).
        statements: the identifiability statement, plain sentences.
        logs: per log ``{"name", "sha256", "samples", "dt", "duration", "segments",
            "fit": metrics of the multiple-shooting fit, "simulation": metrics of one free run
            from the log's first fitted state}``.
        fit: ``{"cost", "steps", "seconds", "converged", "residual_std", "correlation_time",
            "at_bounds", "held_sensitivity": {held: {fitted: d log p̂/d log held}}}``.
        traces: per log ``{"t", "q", "q_fit", "q_sim"}`` arrays (N, n): measured, the fit
            (re-anchored per segment) and the free run (plots).
    """

    spec: PlantSpec
    params: Any
    fitted: tuple[str, ...]
    values: dict
    std_errors: dict
    rel_std: dict
    correlation: np.ndarray
    held: dict
    combinations: list
    directions: list
    statements: list
    logs: list
    fit: dict
    traces: list = dataclasses.field(default_factory=list)

    def overrides(self) -> dict:
        """Every plant parameter as ``{name: float}`` (``motor_scenario(**overrides)``)."""
        items = self.params.items() if isinstance(self.params, Mapping) else \
            self.params._asdict().items()
        return {k: float(v) for k, v in items}

    def model_record(self, notes: str = "") -> dict:
        """The ``fpic-model/1`` record (:func:`fpic_jax.make_model_record`)."""
        return fj.make_model_record(
            plant=self.spec.name, params=self.overrides(), std_errors=self.std_errors,
            fitted=list(self.fitted), held=self.held,
            correlation={"names": list(self.fitted), "matrix": self.correlation.tolist()},
            combinations=self.combinations, identifiability=self.statements,
            logs=self.logs, fit=self.fit, extras=dict(self.spec.extras), notes=notes)


# --------------------------------------------------------------------------- the fit


def _bounds(spec: PlantSpec, fit, start, bounds):
    out = {}
    for name in fit:
        p0 = float(_get(start, name))
        if not (math.isfinite(p0) and p0 > 0):
            raise ValueError(f"{name} = {p0!r} cannot be fitted in log space: give a start "
                             "value > 0")
        if bounds and name in bounds:
            lo, hi = (float(x) for x in bounds[name])
            if not (0 < lo < hi and lo <= p0 <= hi):
                raise ValueError(f"bounds of {name} must satisfy 0 < lo ≤ start ({p0:g}) ≤ hi; "
                                 f"got ({lo:g}, {hi:g})")
        else:
            lo, hi = p0 / BOUND_FACTOR, p0 * BOUND_FACTOR
            if name in fj.PARAMS:
                reg = fj.PARAMS[name]
                lo = max(lo, reg.lo * (1 + 1e-9) if reg.lo > 0 else lo)
                hi = min(hi, reg.hi * (1 - 1e-9)) if math.isfinite(reg.hi) else hi
        out[name] = (lo, hi)
    return out


#: Largest dense Jacobian [bytes] a fit may build (rows × (parameters + segment states)).
MAX_JACOBIAN_BYTES = 2 * 2**30


def _check_jacobian_size(data, k: int, segment: float) -> None:
    """``ValueError`` before any work when the dense Jacobian would not fit: it grows with the
    logs' length squared (rows × segment states)."""
    rows = sum(d.y.size for d in data)
    cols = k + sum(d.x0.size for d in data)
    size = 8.0 * rows * cols
    if size > MAX_JACOBIAN_BYTES:
        raise ValueError(
            f"identify: the logs are too long for one fit: its Jacobian would take "
            f"{size / 2**30:.1f} GiB ({rows} rows × {cols} columns, more than "
            f"{MAX_JACOBIAN_BYTES / 2**30:.0f} GiB); fit fewer or shorter logs, or longer "
            f"segments (segment = {segment:g} s now)")


def _analyse(prob: _Problem, u, J=None):
    """Host-side: residuals, the log-parameter Jacobian with the states profiled out."""
    r = np.asarray(prob.residuals_jit(jnp.asarray(u)))
    J = np.asarray(prob.jacobian_jit(jnp.asarray(u))) if J is None else J
    th = np.asarray(u[: prob.k])
    Jp = J[:, : prob.k] / prob.dlogp_np(th)[None, :]
    Jperp = profile_out(Jp, J[:, prob.k:])
    return r, Jperp, J[:, prob.k:]


def _run_lm(prob: _Problem, u0, max_steps: int, tol: float, bar):
    # one compiled update (the residuals and the structured Jacobian inlined, shared by every
    # problem of the same structure); the state's leaves strongly typed: traced once
    lm = _lm(prob.residuals_jit, prob.jacobian_jit)
    state = lm.init(jnp.asarray(u0))
    state = jax.tree_util.tree_map(lambda x: jnp.array(x, dtype=jnp.asarray(x).dtype), state)
    if not np.all(np.isfinite(np.asarray(state.r))):
        raise ValueError("identify: the simulation is not finite at the start values; check "
                         "the start parameters and the logs' units")
    update = prob.update
    steps, converged, small, refused = 0, False, 0, 0
    loss = float(state.loss)
    while steps < max_steps:
        steps += 1
        state, info = update(state)
        new = float(state.loss)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{new:.6g}")
        # converged: two accepted steps in a row that lower the cost by less than tol
        # (relative), or ten refusals in a row (the damping has grown ~2⁵⁵: no step lowers
        # the cost), or a trust region below min_step
        if bool(info.accepted):
            refused = 0
            small = small + 1 if (loss - new) <= tol * max(loss, 1e-300) else 0
        else:
            refused += 1
        loss = new
        if small >= 2 or refused >= 10 or bool(info.stalled):
            converged = True
            break
    return state, steps, converged


def identify(logs: Sequence[ExperimentLog], spec: PlantSpec | None = None, *,
             fit: Sequence[str] | None = None, start: Mapping[str, float] | None = None,
             bounds: Mapping[str, tuple[float, float]] | None = None, segment: float = 2.0,
             noise: float | None = None, max_steps: int = 60, tol: float = 1e-8,
             max_rel_std: float = 0.5, progress: bool = False) -> Identification:
    """Fit ``spec``'s parameters ``fit`` (default ``spec.default_fit``) to ``logs``.

    Args:
        logs: :class:`tuning.ExperimentLog` s (:func:`tuning.load_log`), one joint count.
        spec: the plant (default :func:`motor_spec`).
        start: start values by name (default ``spec.params``).
        bounds: ``{name: (lo, hi)}`` (default ``[p₀/10, 10·p₀]`` ∩ the registry's interval).
        segment: multiple-shooting segment length [s].
        noise: measurement standard deviation [rad] (default: the encoder count/√12).
        max_steps, tol: Levenberg–Marquardt budget and relative-decrease stop.
        max_rel_std: a direction whose relative standard error exceeds it is undetermined: one
            of its parameters is held and the fit redone.
        progress: a tqdm bar on stderr.

    Returns an :class:`Identification`. ``ValueError`` for bad arguments (before any work).
    """
    spec = motor_spec() if spec is None else spec
    logs = list(logs)
    if not logs:
        raise ValueError("identify needs at least one log")
    for log in logs:
        if not isinstance(log, ExperimentLog):
            raise ValueError(f"logs must be ExperimentLog (tuning.load_log); got "
                             f"{type(log).__name__}")
    ns = {log.n for log in logs}
    if len(ns) != 1 or next(iter(ns)) != getattr(spec.plant, "n", next(iter(ns))):
        raise ValueError(f"the logs have {sorted(ns)} joints; the plant {spec.name} has "
                         f"{getattr(spec.plant, 'n', '?')}")
    if not (math.isfinite(segment) and segment > 0):
        raise ValueError(f"segment must be a finite number > 0 s; got {segment!r}")
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer ≥ 1; got {max_steps!r}")
    if noise is not None and not (math.isfinite(noise) and noise > 0):
        raise ValueError(f"noise must be a finite number > 0 rad; got {noise!r}")
    fit = tuple(spec.default_fit if fit is None else fit)
    unknown = [n for n in fit if n not in spec.names]
    if unknown or not fit:
        raise ValueError(f"fit: unknown parameter(s) {', '.join(unknown) or '(none given)'}; "
                         f"the {spec.name} plant has {', '.join(spec.names)}")
    if len(set(fit)) != len(fit):
        raise ValueError(f"fit names a parameter twice: {', '.join(fit)}")
    fit = tuple(n for n in spec.names if n in fit)  # the plant's order: one kernel per set
    bad = [k for k in (start or {}) if k not in spec.names]
    if bad:
        raise ValueError(f"start: unknown parameter {bad[0]!r}; the {spec.name} plant has "
                         f"{', '.join(spec.names)}")
    params0 = _replace(spec.params, {k: float(v) for k, v in (start or {}).items()})
    box = _bounds(spec, fit, params0, bounds)
    t0 = time.perf_counter()
    data = [_prepare(log, segment, spec.plant_dt, noise) for log in logs]
    _check_jacobian_size(data, len(fit), segment)
    held = {k: v for k, v in spec.held.items() if k not in fit}
    for name in spec.names:
        if name not in fit and name not in held:
            held[name] = "not fitted (held at its start value)"
    directions: list[Direction] = []
    values = {n: float(_get(params0, n)) for n in fit}
    bar = None
    if progress:
        import sys

        from tqdm import tqdm
        bar = tqdm(total=max_steps, desc="identify", unit="step", file=sys.stderr)
    try:
        # before the fit: what the logs cannot see at the start values (noise model σ)
        fit, prob = _drop_invisible(spec, logs, data, fit, params0, box, values, held, directions,
                              max_rel_std, structural_only=False)
        Xs = None
        total_steps = 0
        for _attempt in range(len(spec.names) + 1):
            if prob is None or prob.fit != fit:
                prob = _Problem(spec, logs, data, fit, params0, box)
            state, steps, converged = _run_lm(prob, prob.u0(values, Xs), max_steps, tol, bar)
            total_steps += steps
            u = np.asarray(state.u)
            r, Jperp, Jx = _analyse(prob, u)
            dof = max(1, int(sum(d.mask.sum() for d in data)) * prob.n - u.size)
            s2 = float(r @ r) / dof
            blocks = prob.split_residuals(r)
            res = [b[d.mask[..., 0] > 0].ravel() for b, d in zip(blocks, data, strict=True)]
            tau = correlation_time(res)
            scale = math.sqrt(s2 * tau)
            th = u[: prob.k]
            fitted_vals = np.exp(prob.logp_np(th))
            weak = weak_directions(Jperp, fit, fitted_vals, sigma=scale, max_rel_std=max_rel_std,
                                   priority=spec.fix_priority)
            if not weak:
                break
            for d in weak[:1]:
                name = choose_to_fix(d, spec.fix_priority)
                directions.append(d)
                held[name] = f"undetermined by these logs ({d.text}); held at its start value"
                fit = tuple(n for n in fit if n != name)
            if not fit:
                raise ValueError("identify: no parameter is determined by these logs: "
                                 + "; ".join(d.text for d in directions))
            values = {n: float(fitted_vals[i]) for i, n in enumerate(prob.fit) if n in fit}
            Xs = prob.split(jnp.asarray(u))[1]
            Xs = [np.asarray(x) for x in Xs]
            box = {n: box[n] for n in fit}
    finally:
        if bar is not None:
            bar.close()
    # covariance of log p (segment states profiled out), scaled by s²·τ
    F = Jperp.T @ Jperp
    cov_log = np.linalg.pinv(F) * s2 * tau
    std_log = np.sqrt(np.maximum(np.diag(cov_log), 0.0))
    corr = cov_log / np.outer(std_log, std_log) if np.all(std_log > 0) else np.eye(len(fit))
    P = prob.params_np(th)
    values = {n: float(fitted_vals[i]) for i, n in enumerate(fit)}
    std = {n: float(fitted_vals[i] * std_log[i]) for i, n in enumerate(fit)}
    rel = {n: float(std_log[i]) for i, n in enumerate(fit)}
    at_bounds = [n for i, n in enumerate(fit)
                 if min(abs(math.log(fitted_vals[i]) - prob.lo[i]),
                        abs(math.log(fitted_vals[i]) - prob.hi[i])) < 1e-3]
    combos = _combinations(spec, prob, th, cov_log)
    sensitivity = _held_sensitivity(prob, u, Jperp, Jx)
    Xs = [np.asarray(x) for x in prob.split(np.asarray(u))[1]]
    reports = [_log_report(prob, P, Xs, blocks, i) for i in range(len(logs))]
    log_info = [r[0] for r in reports]
    seconds = time.perf_counter() - t0
    fit_info = {"cost": float(state.loss), "steps": total_steps, "seconds": seconds,
                "converged": bool(converged), "residual_std": float(math.sqrt(s2)),
                "correlation_time": float(tau), "at_bounds": at_bounds,
                "segment": float(segment), "max_rel_std": float(max_rel_std),
                "held_sensitivity": sensitivity}
    statements = _statements(spec, fit, held, directions, combos, at_bounds, tau)
    statements += _relative_statements(spec, sensitivity)
    return Identification(spec, jax.tree_util.tree_map(float, P), tuple(fit), values, std, rel,
                          corr, held, combos, directions, statements, log_info, fit_info,
                          [r[1] for r in reports])


def _drop_invisible(spec, logs, data, fit, params0, box, values, held, directions,
                    max_rel_std, structural_only):
    """Hold, one at a time, a parameter of each direction invisible at the start (SVD of the
    profiled Jacobian with the noise model's σ = 1, recomputed on the remaining columns);
    returns the remaining ``fit`` and its problem (compiled, reused by the fit when nothing
    was held)."""
    prob = _Problem(spec, logs, data, fit, params0, box)
    _, Jperp, _ = _analyse(prob, prob.u0(values))
    columns = list(fit)
    while columns:
        idx = [fit.index(n) for n in columns]
        weak = weak_directions(Jperp[:, idx], columns, [values[n] for n in columns], sigma=1.0,
                               max_rel_std=max_rel_std, priority=spec.fix_priority)
        weak = [d for d in weak if d.structural or not structural_only]
        if not weak:
            if tuple(columns) != tuple(fit):
                prob = _Problem(spec, logs, data, tuple(columns), params0, box)
            return tuple(columns), prob
        d = weak[0]
        name = choose_to_fix(d, spec.fix_priority)
        directions.append(d)
        held[name] = f"not identifiable from these logs ({d.text}); held at its start value"
        columns.remove(name)
    raise ValueError("identify: no parameter is determined by these logs: "
                     + "; ".join(d.text for d in directions))


def _combinations(spec: PlantSpec, prob: _Problem, th, cov_log) -> list:
    """Each of ``spec.combinations`` with its standard error (delta method in log space);
    those that do not depend on a fitted parameter (or are 0) are left out."""
    if not spec.combinations:
        return []
    logp = prob.logp_np(th)

    def values(lp):
        P = _replace(prob.start, {n: jnp.exp(lp[i]) for i, n in enumerate(prob.fit)})
        return jnp.stack([jnp.asarray(c.fn(P), jnp.float64) for c in spec.combinations])

    vals = np.asarray(jax.jit(values)(logp))
    grads = np.asarray(jax.jit(jax.jacfwd(values))(logp))
    out = []
    for c, value, g in zip(spec.combinations, vals, grads, strict=True):
        if value == 0.0 or not np.any(g != 0):
            continue
        out.append({"name": c.name, "text": c.text, "value": float(value),
                    "std_error": float(math.sqrt(max(float(g @ cov_log @ g), 0.0)))})
    return out


def _log_report(prob: _Problem, P, Xs, blocks, i: int) -> tuple[dict, dict]:
    """Log ``i``'s metrics (the fit, from its residual blocks ``(S, L, n)``, and one free run)
    and its traces for plots."""
    log, d = prob.logs[i], prob.data[i]
    q = d.y + blocks[i] * d.sigma  # the fit's positions where the mask is 1
    q_fit = np.concatenate([q[s, :m] for s, m in enumerate(d.lengths)], axis=0)
    free = predict_params(prob.spec, P, log, x0=Xs[i][0])
    info = {"name": log.name, "sha256": log.sha256, "samples": log.n_samples, "dt": log.dt,
            "duration": log.duration, "segments": int(len(d.lengths)),
            "fit": fit_metrics(log, q_fit), "simulation": free.metrics}
    return info, {"t": log.t, "q": log.q, "q_fit": q_fit, "q_sim": free.q,
                  "starts": log.t[d.starts]}


#: |d log p̂ / d log h| from which a fitted p̂ counts as determined *relative to* a held h.
RELATIVE_TO = 0.5


def _held_sensitivity(prob: _Problem, u, Jperp, Jx) -> dict:
    """``{held: {fitted: d log p̂ / d log h}}``: how the estimates move with a held parameter's
    value (central differences of the compiled residuals in log h, the states profiled out:
    ``−(J⊥ᵀJ⊥)⁻¹ J⊥ᵀ J_h⊥``). Held parameters that are 0 or have no effect are left out."""
    names = prob.spec.names
    cols, held = [], []
    u = jnp.asarray(u)
    for j, name in enumerate(names):
        v = prob.base0[j]
        if name in prob.fit or not (math.isfinite(v) and v != 0.0):
            continue
        step = 1e-4
        up, down = prob.base0.copy(), prob.base0.copy()
        up[j], down[j] = v * math.exp(step), v * math.exp(-step)
        col = (np.asarray(prob.residuals_jit(u, up)) - np.asarray(prob.residuals_jit(u, down)))
        col = col / (2 * step)
        if not np.all(np.isfinite(col)) or not np.any(col != 0):
            continue
        cols.append(col)
        held.append(name)
    if not cols:
        return {}
    Jh = profile_out(np.stack(cols, axis=1), Jx)
    S = -np.linalg.pinv(Jperp.T @ Jperp) @ (Jperp.T @ Jh)
    return {h: {p: float(S[i, j]) for i, p in enumerate(prob.fit)} for j, h in enumerate(held)}


def _relative_statements(spec: PlantSpec, sensitivity: dict) -> list:
    out = []
    for h, row in sensitivity.items():
        if h in spec.known:
            continue
        strong = {p: s for p, s in row.items() if abs(s) >= RELATIVE_TO}
        if strong:
            moves = ", ".join(f"{p} by {s:+.2f} %" for p, s in strong.items())
            out.append(f"relative to the held {h} = {_get(spec.params, h):g}: a 1 % error in "
                       f"it moves {moves} (these estimates are only as good as {h})")
    return out


def _statements(spec, fit, held, directions, combos, at_bounds, tau) -> list:
    out = [f"fitted: {', '.join(fit)} (log space, bounded), with every segment's initial state"]
    for d in directions:
        out.append(("structurally invisible: " if d.structural else
                    f"undetermined (relative standard error {d.std:.3g}): ") + d.text)
    for name, why in held.items():
        if name in spec.held and spec.held[name] == why:
            out.append(f"{name} held: {why}")
    if combos:
        out.append("what these logs determine: " + ", ".join(c["text"].split(" [")[0]
                                                               for c in combos))
    if at_bounds:
        out.append(f"at a bound (the estimate is the bound, not the data's): "
                   f"{', '.join(at_bounds)}")
    if tau > 1.5:
        out.append(f"residuals correlated over {tau:.1f} samples: standard errors scaled by "
                   f"√{tau:.1f}")
    return out


# --------------------------------------------------------------------------- simulation


def predict_params(spec: PlantSpec, params, log: ExperimentLog, *, x0=None) -> Prediction:
    """One free run of ``spec.plant`` with ``params`` through the whole ``log``, driven by its
    input, from ``x0`` (2n,) (default: estimated from the encoder's first 50 ms)."""
    if x0 is None:
        x0 = _local_state(log.t, log.q, max(5, int(round(0.05 / log.dt))))
    sub = _substeps(log.dt, spec.plant_dt)
    q, qd = _free_run(spec.plant, params, jnp.asarray(x0), jnp.asarray(log.u), log.dt, sub)
    q, qd = np.asarray(q), np.asarray(qd)
    return Prediction(q, qd, fit_metrics(log, q))


@functools.lru_cache(maxsize=32)
def _free_run_fn(plant, dt: float, substeps: int):
    return jax.jit(lambda P, x, v: _segment_sim(plant, P, x, v, dt, substeps))


def _free_run(plant, params, x0, u, dt, substeps):
    """One simulation ``(q, qd)`` (N, n) from ``x0`` under ``u`` (compiled once per plant,
    period and sub-steps)."""
    return _free_run_fn(plant, float(dt), int(substeps))(params, x0, u)


def predict(result: Identification | PlantSpec, log: ExperimentLog, params=None,
            x0=None) -> Prediction:
    """Predict a (held-out) log: one free run of the identified plant (or ``spec`` with
    ``params``) driven by the log's input, from the encoder's initial state; its metrics."""
    if isinstance(result, Identification):
        return predict_params(result.spec, result.params, log, x0=x0)
    return predict_params(result, params if params is not None else result.params, log, x0=x0)


def simulate_log(spec: PlantSpec, u, dt: float, *, params=None, q0=None, qd0=None,
                 resolution: float | None = None, noise_sigma: float = 0.0, seed: int = 0,
                 name: str = "simulated", q_ref=None) -> ExperimentLog:
    """A log of ``spec.plant`` (``params``, default ``spec.params``) driven open loop by ``u``
    (N, n) held over periods ``dt`` [s], as a board would record it: the position quantised to
    ``resolution`` [rad] (default ``spec.resolution``; 0 = none) plus Gaussian noise
    ``noise_sigma`` [rad]. For tests, benchmarks and experiments before a rig exists."""
    u = np.asarray(u, float)
    u = u[:, None] if u.ndim == 1 else u
    n = u.shape[1]
    P = spec.params if params is None else params
    x0 = np.concatenate([np.zeros(n) if q0 is None else np.ravel(q0),
                         np.zeros(n) if qd0 is None else np.ravel(qd0)])
    q, _ = _free_run(spec.plant, P, jnp.asarray(x0), jnp.asarray(u), float(dt),
                     _substeps(dt, spec.plant_dt))
    q = np.asarray(q)
    res = spec.resolution if resolution is None else resolution
    if res:
        q = np.asarray(fj.quantise(jnp.asarray(q), res))
    if noise_sigma:
        q = q + noise_sigma * np.random.default_rng(seed).standard_normal(q.shape)
    t = np.arange(u.shape[0]) * float(dt)
    return make_log(t, q, u, name=name, q_ref=q_ref, u_limit=spec.u_limit,
                    quantum=res or None)
