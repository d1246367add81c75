"""sin and cos the CPU compiler can vectorise (issue 22, opt-in: ``ClosedLoop(trig="poly")``).

XLA:CPU lowers ``jnp.sin`` / ``jnp.cos`` to the C library, one scalar call per element (a B = 128
PUMA batch spends ~30 % of its samples in libm's cos, sincos and sin). :func:`sincos` is the same
function as arithmetic XLA compiles inline: Cody–Waite reduction by π/2 in three parts
(``n = round(2x/π)``, exact products for ``|n| < 2^20``) and fdlibm's minimax kernels on
``[−π/4, π/4]`` (``__kernel_sin``, ``__kernel_cos``, without the reduced argument's tail), the
quadrant picked by selects.

Accuracy (tests/test_trig.py): within 2 ulp of ``jnp.sin`` / ``jnp.cos`` for ``|x| ≤ 1e4`` rad
(85 % of results bit-equal), except within ~1e-8 of a zero (x ≈ kπ/2), where the reduction's
absolute error (≤ 1e-22) dominates (7 ulp of sin π = 1.2e-16); valid for
``|x| < 2^19·π/2 ≈ 8e5`` rad (joint angles, ω·t over a run and rotation angles stay far below).
Differentiable by autodiff (``round`` has a zero derivative).

Measured (``bench/bench_trig.py``, docs/bench_results/trig.md): a lone PUMA rollout 1.35×
faster (CPU time), a vmapped batch not (0.97–1.07×: there the calls were not what costs).

:func:`sin` and :func:`cos` are what the loop's parts call: ``jnp.sin`` / ``jnp.cos`` (bit for
bit today's results) unless a rollout of a ``trig="poly"`` loop is being traced
(:func:`using`, a trace-time setting: the loop, a static argument, decides the compiled code).
"""

from __future__ import annotations

import contextlib
import contextvars

import jax.numpy as jnp

#: Trigonometry of a closed loop: the C library's (default) or :func:`sincos`.
TRIG = ("libm", "poly")

_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
#: π/2 in three parts (fdlibm's pio2_1, pio2_2, pio2_3: 33 bits each), and 2/π.
_PIO2 = (1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_INV_PIO2 = 6.36619772367581382433e-01

_POLY = contextvars.ContextVar("fpic_jax_poly_trig", default=False)


def _kernel_sin(x):
    z = x * x
    r = _S[1] + z * (_S[2] + z * (_S[3] + z * (_S[4] + z * _S[5])))
    return x + z * x * (_S[0] + z * r)


def _kernel_cos(x):
    z = x * x
    w = z * z
    r = z * (_C[0] + z * (_C[1] + z * _C[2])) + w * w * (_C[3] + z * (_C[4] + z * _C[5]))
    hz = 0.5 * z
    one = 1.0 - hz
    return one + (((1.0 - one) - hz) + z * r)


def sincos(x):
    """``(sin x, cos x)`` by range reduction and polynomials (see the module docstring); any
    shape, float64."""
    x = jnp.asarray(x)
    n = jnp.round(x * _INV_PIO2)
    r = ((x - n * _PIO2[0]) - n * _PIO2[1]) - n * _PIO2[2]
    q = n.astype(jnp.int32) & 3
    s, c = _kernel_sin(r), _kernel_cos(r)
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    return sin, cos


def sin(x):
    """``jnp.sin(x)``, or :func:`sincos`'s while a ``trig="poly"`` loop is traced."""
    return sincos(x)[0] if _POLY.get() else jnp.sin(x)


def cos(x):
    """``jnp.cos(x)``, or :func:`sincos`'s while a ``trig="poly"`` loop is traced."""
    return sincos(x)[1] if _POLY.get() else jnp.cos(x)


@contextlib.contextmanager
def using(trig: str):
    """Trace the enclosed code with ``trig`` (one of :data:`TRIG`) for :func:`sin` / :func:`cos`."""
    if trig not in TRIG:
        raise ValueError(f"trig must be one of {', '.join(TRIG)}; got {trig!r}")
    token = _POLY.set(trig == "poly")
    try:
        yield
    finally:
        _POLY.reset(token)
