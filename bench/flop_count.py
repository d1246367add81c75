"""Floating-point operations per step of the PUMA loop, counted by running it.

The numba reference's loop (``reference_numba._run``, which ``bench/native/anchor.cpp`` ports
line by line) is run as plain Python (its ``py_func``) on :class:`Counted` numbers: every
``+ − × ÷`` and ``√`` on a value of the run counts as one flop (``x**2`` as one, ``x**3`` as two;
``abs``, comparisons and negation as none), and each ``sin``, ``cos``, ``tanh``, ``asin`` as
one transcendental call (not a flop). Two horizons are counted and their difference divided by
the extra steps: the steady per-step cost, the first step's set-up excluded.

The exact sum's share is ``12·H`` (6 signals × H taps × a multiply and an add); the soe kernel
replaces it by ``36·K`` (6 signals × K terms × the update's 4 and the output's 2): see
:func:`puma_flops`. Both count the useful lanes (the anchor's two pad lanes are not counted).
"""

from __future__ import annotations

import math
import types

import numpy as np

try:
    from . import reference_numba, reference_numpy
except ImportError:  # run from bench/
    import reference_numba  # type: ignore[no-redef]
    import reference_numpy  # type: ignore[no-redef]


class Counter:
    flops = 0
    calls = 0


class Counted(float):
    """A float whose arithmetic adds to :class:`Counter`."""

    def _op(self, other, fn, n=1):
        Counter.flops += n
        return Counted(fn(float(self), float(other)))

    def __add__(self, o): return self._op(o, float.__add__)
    def __radd__(self, o): return self._op(o, lambda a, b: b + a)
    def __sub__(self, o): return self._op(o, float.__sub__)
    def __rsub__(self, o): return self._op(o, lambda a, b: b - a)
    def __mul__(self, o): return self._op(o, float.__mul__)
    def __rmul__(self, o): return self._op(o, lambda a, b: b * a)
    def __truediv__(self, o): return self._op(o, float.__truediv__)
    def __rtruediv__(self, o): return self._op(o, lambda a, b: b / a)
    def __neg__(self): return Counted(-float(self))

    def __pow__(self, k):
        Counter.flops += max(int(k) - 1, 0)
        return Counted(float(self) ** k)


def _call(fn):
    def f(x):
        Counter.calls += 1
        return Counted(fn(float(x)))
    return f


def _sqrt(x):
    Counter.flops += 1
    return Counted(math.sqrt(float(x)))


_MATH = types.SimpleNamespace(sin=_call(math.sin), cos=_call(math.cos), tanh=_call(math.tanh),
                              asin=_call(math.asin), sqrt=_sqrt, isfinite=math.isfinite,
                              ceil=math.ceil)


def _obj(a):
    return np.array([Counted(x) for x in np.ravel(a)], dtype=object).reshape(np.shape(a))


class _NumpyShim(types.SimpleNamespace):
    """``np.empty`` / ``np.zeros`` as object arrays of :class:`Counted` (so element arithmetic
    stays counted)."""

    @staticmethod
    def empty(shape, dtype=None):
        return _obj(np.zeros(shape))

    zeros = empty


def _count_run(N: int, H: int) -> tuple[int, int]:
    """(flops, transcendental calls) of the reference's WSPD + rotation run of N steps."""
    C = _obj
    args = (2, 0, N, Counted(1e-3), Counted(12.0), Counted(25.0), Counted(12.0),
            C(reference_numpy.ws_weights(H, 2.0, 0.1, 1e-3)), C(np.zeros(H)), Counted(0.06),
            Counted(1e6), Counted(1e5), Counted(1e-12), Counted(0.06), 0.0,
            C(reference_numba._par_array(reference_numpy.PUMA_EXACT)),
            C(reference_numba._par_array(reference_numpy.PUMA_APPROX)),
            C(reference_numpy.NOM_C), C(reference_numpy.NOM_A), C(reference_numpy.NOM_W),
            False, 0, *([None] * 8))
    g = vars(reference_numba)
    patched = {"np": _NumpyShim(), "math": _MATH,
               **{k: g[k].py_func for k in ("_nominal", "_rotation", "_M", "_h", "_solve_spd3")}}
    saved = {k: g[k] for k in patched}
    g.update(patched)
    Counter.flops = Counter.calls = 0
    try:
        reference_numba._run.py_func(*args)
    finally:
        g.update(saved)
    return Counter.flops, Counter.calls


def step_counts(H: int = 200, steps: tuple[int, int] = (20, 60)) -> dict:
    """Per-step counts of the loop: ``{"flops", "sum_flops", "other_flops", "transcendental"}``
    (the sum's share is 12·H of the total)."""
    (f0, c0), (f1, c1) = (_count_run(n, H) for n in steps)
    n = steps[1] - steps[0]
    flops = (f1 - f0) / n
    return {"flops": flops, "sum_flops": 12 * H, "other_flops": flops - 12 * H,
            "transcendental": (c1 - c0) / n}


def puma_flops(kernel: str, H: int = 200, K: int = 56) -> dict:
    """Per set-step counts for ``kernel`` ("exact": 12·H in the sum; "soe": 36·K)."""
    c = step_counts(H)
    if kernel == "soe":
        c = {**c, "sum_flops": 36 * K, "flops": c["other_flops"] + 36 * K}
    return {**c, "how": "counted: the numba reference's loop run on counting floats "
                        "(+ − × ÷ √ one each; sin, cos, tanh, asin as calls); soe's sum 36·K"}


__all__ = ["Counted", "puma_flops", "step_counts"]
