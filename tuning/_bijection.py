"""The bounded bijections between an unconstrained ``u`` and a value inside an interval.

One definition, used by the tuner's spaces (:mod:`tuning._space`) and by identification
(:mod:`tuning.identification`, whose unknowns are ``log p`` inside log bounds):

* ``sigmoid``: ``x = lo + (hi - lo)·σ(u)`` on ``(lo, hi)``;
* ``logsigmoid``: ``log x = a + (b - a)·σ(u)`` with ``a = log lo``, ``b = log hi`` (the log
  bounds are the arguments: ``lo > 0``, scale-free).

``sigmoid``/``logsigmoid`` are JAX (traced, differentiable); the ``*_np`` versions are NumPy on
the host, for start values and reports. ``logit_np`` is the inverse of ``sigmoid`` (so
``logit_np(log x, a, b)`` inverts ``logsigmoid``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["logit_np", "logsigmoid", "sigmoid", "sigmoid_grad_np", "sigmoid_np"]


def sigmoid(u, lo, hi):
    """``lo + (hi - lo)·σ(u)`` (JAX)."""
    return lo + (hi - lo) * jax.nn.sigmoid(u)


def logsigmoid(u, a, b):
    """``exp(a + (b - a)·σ(u))``: a value in ``(exp a, exp b)``, uniform in its log (JAX)."""
    return jnp.exp(sigmoid(u, a, b))


def sigmoid_np(u, lo, hi) -> np.ndarray:
    """``lo + (hi - lo)·σ(u)`` (NumPy)."""
    return lo + (hi - lo) / (1.0 + np.exp(-np.asarray(u, float)))


def sigmoid_grad_np(u, lo, hi) -> np.ndarray:
    """``d/du [lo + (hi - lo)·σ(u)] = (hi - lo)·σ(u)·(1 - σ(u))`` (NumPy)."""
    s = 1.0 / (1.0 + np.exp(-np.asarray(u, float)))
    return (hi - lo) * s * (1 - s)


def logit_np(x, lo, hi, margin: float = 0.0) -> np.ndarray:
    """The inverse of :func:`sigmoid`: ``u`` with ``sigmoid(u, lo, hi) = x`` (NumPy). With
    ``margin > 0`` the fraction ``(x - lo)/(hi - lo)`` is first clipped into
    ``[margin, 1 - margin]`` (a start on or beyond a bound moves inside)."""
    s = (x - lo) / (hi - lo)
    if margin:
        s = np.clip(s, margin, 1 - margin)
    return np.log(s) - np.log1p(-s)
