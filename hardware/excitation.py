"""The rig's open-loop excitation: a deterministic chirp, PRBS, PWM steps, slow ramps or direction
reversals (identification).

The same samples as ``core/excitation.hpp`` (the board's generator), computed in double in both,
in the same order of operations (tests/test_experiments.py compiles the C++ one and compares):

* ``chirp``: ``u_i = A·sin(2π·(f0·t + (f1 − f0)·t²/(2·T)))``, ``t = i·δt``, ``T = N·δt`` (a
  linear sweep from f0 at the start to f1 at the run's end);
* ``prbs``: ±A from a 16-bit Galois LFSR (taps 0xB400, maximal length 65535, seed
  :data:`PRBS_SEED`), one bit every ``round(0.44/(f1·δt))`` steps (at least 1): a PRBS's
  spectrum is flat to −3 dB up to about 0.44/T_bit, so the band reaches f1;
* ``steps``: ``+A, 0, −A, 0, …``, each level held ``1/(4·f0)`` seconds (a period of 1/f0);
* ``ramp``: a triangle ``0 → A → −A → 0`` of period ``1/f0`` (``x = f0·t``, ``p = x − ⌊x⌋``;
  ``4p``, ``2 − 4p``, ``4p − 4`` on ``[0, ¼)``, ``[¼, ¾)``, ``[¾, 1)``, times A): the duty
  crosses the deadband and the breakaway slowly, both ways, at ``4·A·f0`` PWM/s;
* ``reversals``: ``+A, −A, …``, each held ``1/(2·f0)`` seconds: the drive reverses with the
  shaft moving, so the gear mesh changes flank (the backlash) at speed.

Which effect each excites, measured: docs/identify.md ("Which experiment sees which effect").

``A`` = ``exc_amp`` [PWM], ``f0``/``f1`` = ``exc_f0``/``exc_f1`` [Hz] (registry rig parameters);
the rig then applies its limits (``pwm_limit``, ``vel_limit``, ``pos_limit``) to every sample.
"""

from __future__ import annotations

import math

import numpy as np

import fpic_jax as fj

#: The PRBS generator's seed and feedback taps (16-bit Galois LFSR, x^16+x^14+x^13+x^11+1).
PRBS_SEED = 0xACE1
PRBS_TAPS = 0xB400
#: Wire index of each excitation (START's experiment byte).
KINDS = {name: fj.RIG_EXPERIMENTS.index(name) for name in fj.EXCITATIONS}


def prbs_bit_steps(f1: float, dt: float) -> int:
    """Steps per PRBS bit for a band up to ``f1`` [Hz] at ``dt`` [s]: ``⌊0.44/(f1·δt) + ½⌋ ≥ 1``."""
    return max(1, int(math.floor(0.44 / (f1 * dt) + 0.5)))


class Excitation:
    """A stateful generator of one run: :meth:`next` gives the next ``count`` samples [PWM].

    Args:
        kind: one of ``fpic_jax.EXCITATIONS``.
        amplitude: A [PWM]; f0, f1: the band [Hz]; dt: control period [s]; n_steps: the run's
            length N (the chirp reaches f1 at step N).
    """

    def __init__(self, kind: str, amplitude: float, f0: float, f1: float, dt: float,
                 n_steps: int):
        if kind not in fj.EXCITATIONS:
            raise ValueError(f"excitation must be one of {', '.join(fj.EXCITATIONS)}; "
                             f"got {kind!r}")
        for name, v in (("exc_f0", f0), ("exc_f1", f1), ("dt", dt)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0; got {v!r}")
        if not (math.isfinite(amplitude) and amplitude >= 0):
            raise ValueError(f"exc_amp must be ≥ 0 PWM; got {amplitude!r}")
        self.kind, self.A, self.f0, self.f1 = kind, float(amplitude), float(f0), float(f1)
        self.dt, self.n_steps = float(dt), int(n_steps)
        self.bit = prbs_bit_steps(self.f1, self.dt)
        self.i = 0
        self.lfsr = PRBS_SEED
        self.level = 0.0

    def sample(self) -> float:
        """The next sample (advances the generator by one control step)."""
        i, A = self.i, self.A
        if self.kind == "chirp":
            t = float(i) * self.dt
            T = float(self.n_steps) * self.dt
            phase = 2.0 * math.pi * (self.f0 * t + (self.f1 - self.f0) * t * t / (2.0 * T))
            u = A * math.sin(phase)
        elif self.kind == "prbs":
            if i % self.bit == 0:
                lsb = self.lfsr & 1
                self.lfsr >>= 1
                if lsb:
                    self.lfsr ^= PRBS_TAPS
                self.level = A if lsb else -A
            u = self.level
        elif self.kind == "steps":
            k = int(math.floor(float(i) * self.dt * 4.0 * self.f0)) % 4
            u = (A, 0.0, -A, 0.0)[k]
        elif self.kind == "ramp":
            x = float(i) * self.dt * self.f0
            p = x - math.floor(x)
            u = A * (4.0 * p if p < 0.25 else 2.0 - 4.0 * p if p < 0.75 else 4.0 * p - 4.0)
        else:
            k = int(math.floor(float(i) * self.dt * 2.0 * self.f0)) % 2
            u = A if k == 0 else -A
        self.i += 1
        return u

    def next(self, count: int) -> np.ndarray:
        """The next ``count`` samples ``(count,)`` [PWM]."""
        return np.array([self.sample() for _ in range(int(count))], dtype=np.float64)


def from_values(kind: str, values: dict, n_steps: int) -> Excitation:
    """The generator of a run from the rig's applied table (``exc_amp``, ``exc_f0``,
    ``exc_f1``, ``dt``)."""
    return Excitation(kind, float(values["exc_amp"]), float(values["exc_f0"]),
                      float(values["exc_f1"]), float(values["dt"]), n_steps)
