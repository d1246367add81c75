"""Controller models: map the deformed acceleration q̈^Def to the control force Q (SPEC §4).

A model is a static object with ``force(params, q, qd, qdd_def) -> Q`` and, optionally,
``validate(params, loop, batch_dims=0)`` (contract: :class:`fpic_jax.Model`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class InverseDynamics:
    """``Q = M̂(q)·q̈^Def + ĥ(q, q̇)``: the plant's structure with the model's (approximate) params."""

    plant: Any
    name: str = "inverse-dynamics"

    def force(self, params, q, qd, qdd_def):
        return self.plant.inverse(params, q, qd, qdd_def)


class AffineParams(NamedTuple):
    """``A``: ``(n,)`` diagonal or ``(n, n)`` gain; ``B``: ``(n,)`` offset."""

    A: Any
    B: Any


@dataclasses.dataclass(frozen=True)
class Affine:
    """Quasi-model-free affine model ``Q = A·q̈^Def + B`` (paper Section 6.1)."""

    name: str = "affine"

    def validate(self, params: AffineParams, loop, batch_dims=0):
        """``A`` must be a scalar, ``(n,)`` or ``(n, n)`` (after ``batch_dims`` batch axes)."""
        A, n = getattr(params, "A", None), loop.n
        shape = np.shape(A)[batch_dims:]
        if A is not None and shape not in ((), (n,), (n, n)):
            raise ValueError(f"model.A must be a scalar, ({n},) or ({n}, {n}); got {shape}")

    def force(self, params: AffineParams, q, qd, qdd_def):
        A = jnp.asarray(params.A)
        gain = A @ qdd_def if A.ndim == 2 else A * qdd_def
        return gain + params.B


@dataclasses.dataclass(frozen=True)
class Identity:
    """``Q = q̈^Def``: the rig's choice, deformation applied to the PWM itself (q̈^Def ≡ PWM)."""

    name: str = "identity"

    def force(self, params, q, qd, qdd_def):
        return qdd_def
