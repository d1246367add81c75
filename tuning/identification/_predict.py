"""Prediction: free runs of a plant driven by a log's input (:func:`predict`,
:func:`simulate_log`) and the fit metrics (:func:`fit_metrics`: NRMSE, VAF)."""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax import ExperimentLog, make_log

from ._result import Identification
from ._shooting import _local_state, _segment_sim, _substeps, device_array
from ._specs import PlantSpec, check_plausible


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


def predict_params(spec: PlantSpec, params, log: ExperimentLog, *, x0=None) -> Prediction:
    """One free run of ``spec.plant`` with ``params`` through the whole ``log``, driven by its
    input, from ``x0`` (2n,) (default: estimated from the encoder's first 50 ms; a plant's
    hidden state at its default) or (2n + h,) (with the plant's ``h`` hidden coordinates)."""
    if x0 is None:
        x0 = _local_state(log.t, log.q, max(5, int(round(0.05 / log.dt))))
    sub = _substeps(log.dt, spec.plant_dt)
    q, qd = _free_run(spec.plant, params, device_array(x0), device_array(log.u), log.dt,
                      sub)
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
    check_plausible(spec, P, [x0[:n]])
    q, _ = _free_run(spec.plant, P, device_array(x0), device_array(u), float(dt),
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
