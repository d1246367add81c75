"""Sensing (SPEC §4–5): what the controller measures of the plant at each control step.

A sensing scheme is a static object with ``needs_noise`` (whether it consumes a standard-normal
``(n,)`` sample per step), ``init(params, n, dtype) -> state``,
``measure(params, state, plant_state, noise, first, dt) -> (state, Measurement)`` and, optionally,
``validate(params, loop, batch_dims=0)`` (contract: :class:`fpic_jax.Sensing`) and
``prepare(params, dt) -> aux``: per-run constants (filter coefficients) computed once outside the
scan; a part that defines it receives them as ``measure(..., dt, aux)`` (see
:func:`prepare_sensing`, :func:`measure`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._filters import (
    Biquad,
    BiquadState,
    ThirdOrderState,
    biquad_rest,
    biquad_step,
    butterworth_lowpass,
    third_order_coeffs,
    third_order_spectral_radius,
    third_order_step,
)
from ._validation import _concrete


class Measurement(NamedTuple):
    """What the controller uses at t_i: ``q``, ``qd`` and ``qdd_prev`` = q̈^S(t_{i−1}), ``(n,)``."""

    q: Any
    qd: Any
    qdd_prev: Any


def prepare_sensing(sensing, params, dt):
    """``sensing.prepare(params, dt)`` (its per-run constants), or None if it has no ``prepare``."""
    prepare = getattr(sensing, "prepare", None)
    return None if prepare is None else prepare(params, dt)


def measure(sensing, params, aux, state, plant_state, noise, first, dt):
    """``sensing.measure`` with the constants of :func:`prepare_sensing` (``aux``) if it takes
    them: a part without ``prepare`` is called with its six arguments, as before."""
    if getattr(sensing, "prepare", None) is None:
        return sensing.measure(params, state, plant_state, noise, first, dt)
    if aux is None:  # a caller that did not prepare (e.g. a hand-written step loop)
        aux = sensing.prepare(params, dt)
    return sensing.measure(params, state, plant_state, noise, first, dt, aux)


def _start_if_first(first, start, state):
    """``start`` at the first step (filters begin at rest on the first sample), else ``state``."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), start, state)


@dataclasses.dataclass(frozen=True)
class ExactSensing:
    """The exact state, and the acceleration the plant realised in the previous step."""

    name: str = "exact"
    needs_noise: bool = False

    def init(self, params, n, dtype):
        return ()

    def measure(self, params, state, plant_state, noise, first, dt):
        return state, Measurement(plant_state.q, plant_state.qd, plant_state.qdd)


@dataclasses.dataclass(frozen=True)
class NoisySensing:
    """Gaussian position noise σ (explicit key) + the 3rd-order filter of Eq. 35 (pole Λ_f)."""

    name: str = "noisy"
    needs_noise: bool = True

    def init(self, params, n, dtype):
        z = jnp.zeros((n,), dtype)
        return ThirdOrderState(z, z, z)

    def validate(self, params, loop, batch_dims=0):
        """The Eq. 35 filter must be stable at δt: spectral radius < 1 for every Λ_f."""
        L, dt = _concrete(params.Lambda_f), loop.dt
        if L is None:
            return
        for value in np.ravel(L):
            rho = third_order_spectral_radius(value, dt)
            if rho >= 1.0:
                raise ValueError(
                    f"Lambda_f (Eq. 35 filter pole) = {value:g} 1/s is unstable at dt = {dt:g} s "
                    f"(spectral radius {rho:.3f} ≥ 1): lower Lambda_f or dt"
                )

    def prepare(self, params, dt):
        """The Eq. 35 coefficients Λ_f³, 3Λ_f², 3Λ_f (once per run)."""
        return third_order_coeffs(params.Lambda_f)

    def measure(self, params, state, plant_state, noise, first, dt, aux=None):
        coeffs = self.prepare(params, dt) if aux is None else aux
        q_obs = plant_state.q + params.sigma * noise
        start = ThirdOrderState(q_obs, jnp.zeros_like(q_obs), jnp.zeros_like(q_obs))
        state = third_order_step(coeffs, _start_if_first(first, start, state), q_obs, dt)
        return state, Measurement(state.q, state.qd, state.qdd)


def quantise(q, resolution, phase=0.0):
    """Encoder quantisation with a straight-through gradient: ``q`` to the grid of multiples of
    ``resolution`` shifted by ``phase`` counts (``round(q/res + phase) − phase``, ·res), so the
    reading is within half a count of ``q`` whatever the phase (``phase = 0``: multiples of
    ``resolution``, exactly)."""
    exact = (jnp.round(q / resolution + phase) - phase) * resolution
    return q + jax.lax.stop_gradient(exact - q)


class EncoderState(NamedTuple):
    q_prev: Any  #: previous quantised position (n,)
    qd_raw_prev: Any  #: previous backward-difference velocity (n,)
    qd_filter: BiquadState
    qdd_filter: BiquadState
    #: the last MAX_DELAY quantised readings, newest first (MAX_DELAY, n): the transport delay
    readings: Any = None


#: Largest encoder transport delay [steps] (the registry's ``delay`` interval).
MAX_DELAY = 3


def first_order_lowpass(f_c, dt) -> Biquad:
    """1st-order low-pass by the bilinear transform, prewarped at ``f_c`` [Hz], as a biquad
    (``b2 = a2 = 0``): ``K = tan(π f_c δt)``, ``b0 = b1 = K/(1+K)``, ``a1 = (K−1)/(K+1)``."""
    K = jnp.tan(jnp.pi * f_c * dt)
    b0 = K / (1.0 + K)
    zero = jnp.zeros_like(b0)
    return Biquad(b0, b0, zero, (K - 1.0) / (K + 1.0), zero)


def encoder_lowpass(params, dt) -> Biquad:
    """The encoder chain's IIR: 2nd-order Butterworth (``iir_order`` = 2, the default) or
    1st order (``iir_order`` = 1) at ``f_c``; ``iir_order`` may be traced."""
    second = butterworth_lowpass(params.f_c, dt)
    order = getattr(params, "iir_order", 2.0)
    if isinstance(order, (int, float)) and order == 2:
        return second
    first = first_order_lowpass(params.f_c, dt)
    return Biquad(*(jnp.where(order == 1, a, b) for a, b in zip(first, second, strict=True)))


@dataclasses.dataclass(frozen=True)
class EncoderSensing:
    """Encoder quantisation, backward differences and a Butterworth IIR low-pass (f_c).

    Structure options (registry, defaults = the original chain): ``iir_order`` 1 or 2 (the
    filter of q̇ and q̈), ``delay`` the reading's transport delay in whole steps."""

    name: str = "encoder"
    needs_noise: bool = False

    def init(self, params, n, dtype):
        z = jnp.zeros((n,), dtype)
        return EncoderState(z, z, BiquadState(z, z), BiquadState(z, z),
                            jnp.zeros((MAX_DELAY, n), dtype))

    def validate(self, params, loop, batch_dims=0):
        """The IIR cut-off f_c must be below the Nyquist frequency 1/(2δt)."""
        f, dt = _concrete(params.f_c), loop.dt
        if f is not None and np.any(f >= 0.5 / dt):
            raise ValueError(
                f"f_c (IIR cut-off) must be in (0, {0.5 / dt:g}) Hz, below the Nyquist frequency "
                f"at dt = {dt:g} s; got {np.max(f):g}"
            )

    def prepare(self, params, dt):
        """The IIR's biquad coefficients at ``f_c`` (one ``tan`` per run, not per step)."""
        return encoder_lowpass(params, dt)

    def measure(self, params, state, plant_state, noise, first, dt, aux=None):
        q_now = quantise(plant_state.q, params.resolution, params.dither)
        q, readings = _delayed(q_now, state.readings, getattr(params, "delay", 0.0), first)
        coeffs = self.prepare(params, dt) if aux is None else aux
        q_prev = jnp.where(first, q, state.q_prev)
        qd_raw = (q - q_prev) / dt
        qd_raw_prev = jnp.where(first, qd_raw, state.qd_raw_prev)
        qdd_raw = (qd_raw - qd_raw_prev) / dt
        rest_qd, rest_qdd = biquad_rest(coeffs, qd_raw), biquad_rest(coeffs, qdd_raw)
        f_qd, qd = biquad_step(coeffs, _start_if_first(first, rest_qd, state.qd_filter), qd_raw)
        f_qdd, qdd = biquad_step(
            coeffs, _start_if_first(first, rest_qdd, state.qdd_filter), qdd_raw
        )
        return EncoderState(q, qd_raw, f_qd, f_qdd, readings), Measurement(q, qd, qdd)


def _delayed(q_now, readings, delay, first):
    """The reading ``delay`` steps old (the first reading before the run began: a shaft at
    rest) and the updated history; ``delay`` = 0 gives ``q_now`` itself (may be traced)."""
    if readings is None:
        return q_now, None
    readings = jnp.where(first, jnp.broadcast_to(q_now, readings.shape), readings)
    if isinstance(delay, (int, float)) and delay == 0:
        q = q_now
    else:
        stack = jnp.concatenate([q_now[None], readings])
        k = jnp.clip(jnp.asarray(delay).astype(jnp.int32), 0, readings.shape[0])
        q = jnp.take(stack, k, axis=0)
    return q, jnp.concatenate([q_now[None], readings[:-1]])


SENSING = {s.name: s for s in (ExactSensing(), NoisySensing(), EncoderSensing())}
