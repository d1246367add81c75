"""Plants: the state pytree, the "bring your own dynamics" Lagrangian plant, and the integrator.

A plant is a static object with ``n``, ``name``, ``accel(params, q, qd, Q)`` and
``saturated(params, Q)`` (contract: :class:`fpic_jax.Plant`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class PlantState(NamedTuple):
    """Plant state: ``q``, ``qd`` ``(n,)`` and ``qdd``, the acceleration realised last step;
    ``internal``: a plant's hidden state (``()`` for most; the backlash plant's motor side)."""

    q: Any
    qd: Any
    qdd: Any
    internal: Any = ()


def plant_state(plant, params, q, qd, hidden=None) -> PlantState:
    """The plant's state at ``(q, q̇)`` ``(n,)`` at rest in its hidden state: ``internal`` from
    the plant's ``init_internal(params, q, qd)`` when it has one, else ``()``. ``hidden``
    (``plant.n_hidden``,): the hidden state's coordinates for ``init_internal(params, q, qd,
    hidden)`` (the backlash plant's place in its play; identification estimates them per
    segment), None for the plant's default."""
    init = getattr(plant, "init_internal", None)
    if init is None:
        internal = ()
    else:
        internal = init(params, q, qd) if hidden is None else init(params, q, qd, hidden)
    return PlantState(q, qd, jnp.zeros_like(q), internal)


def solve_spd(M, b):
    """``M⁻¹b`` for a small symmetric positive definite ``M``.

    Closed form (adjugate) for n ≤ 3: a few fused elementwise ops instead of a LAPACK call with a
    pivoting loop, which dominates a per-step scan on CPU. ``jnp.linalg.solve`` beyond.
    """
    n = M.shape[-1]
    if n == 1:
        return b / M[0, 0]
    if n == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        return jnp.stack([M[1, 1] * b[0] - M[0, 1] * b[1], M[0, 0] * b[1] - M[1, 0] * b[0]]) / det
    if n == 3:
        c0 = jnp.cross(M[1], M[2])
        c1 = jnp.cross(M[2], M[0])
        c2 = jnp.cross(M[0], M[1])
        det = M[0] @ c0
        return (c0 * b[0] + c1 * b[1] + c2 * b[2]) / det
    return jnp.linalg.solve(M, b)


@dataclasses.dataclass(frozen=True)
class LagrangianPlant:
    """A plant ``M(q)·q̈ + h(q, q̇) = Q`` from user functions (no change to the library needed).

    Attributes:
        n: number of joints (static).
        mass_matrix: ``(params, q) -> (n, n)`` symmetric positive definite inertia.
        bias: ``(params, q, qd) -> (n,)`` Coriolis/centrifugal/gravity/friction terms.
        name: label used in reports.
    """

    n: int
    mass_matrix: Callable[[Any, Any], Any]
    bias: Callable[[Any, Any, Any], Any]
    name: str = "lagrangian"

    def accel(self, params, q, qd, Q):
        """Forward dynamics ``q̈ = M(q)⁻¹ (Q − h(q, q̇))`` ``(n,)``."""
        return solve_spd(self.mass_matrix(params, q), Q - self.bias(params, q, qd))

    def inverse(self, params, q, qd, qdd):
        """Inverse dynamics ``Q = M(q)·q̈ + h(q, q̇)`` ``(n,)``."""
        return self.mass_matrix(params, q) @ qdd + self.bias(params, q, qd)

    def saturated(self, params, Q):
        """Whether ``Q`` is beyond the actuator limit (never, for an ideal Lagrangian plant)."""
        del params, Q
        return jnp.zeros((), dtype=bool)

    def validate(self, params, loop, batch_dims: int = 0) -> None:
        """Call ``mass_matrix`` and ``bias`` once with ``params`` (a batch's first element) at
        q = q̇ = 0 [rad, rad/s] and check their results: shapes ``(n, n)`` and ``(n,)``, real,
        finite. ``ValueError`` naming the function at fault; skipped for traced ``params``."""
        first = _first(params, batch_dims)
        if first is None:
            return
        with jax.ensure_compile_time_eval():  # concrete values even inside a caller's jit
            z = jnp.zeros((self.n,), loop.dtype)
            _check_output("mass_matrix(params, q)", lambda: self.mass_matrix(first, z),
                          (self.n, self.n), first)
            _check_output("bias(params, q, qd)", lambda: self.bias(first, z, z), (self.n,),
                          first)

    def check_state(self, params, q, batch_dims: int = 0) -> None:
        """Physical plausibility at ``q`` [rad] ``(n,)`` (a batch's first element): ``M(q)``
        symmetric and positive definite, as an inertia is. ``ValueError`` naming the plant,
        the state and the eigenvalues otherwise; skipped for traced values."""
        first = _first(params, batch_dims)
        if first is None or isinstance(q, jax.core.Tracer):
            return
        q = np.asarray(q, float)
        q = np.broadcast_to(q[(0,) * min(batch_dims, q.ndim)], (self.n,))
        with jax.ensure_compile_time_eval():
            M = np.asarray(self.mass_matrix(first, jnp.asarray(q)), float)
        at = f"at q = [{', '.join(f'{x:.4g}' for x in q)}] rad"
        if M.shape != (self.n, self.n) or not np.all(np.isfinite(M)):
            raise ValueError(f"{self.name}: mass_matrix(params, q) {at} is not a finite "
                             f"({self.n}, {self.n}) matrix")
        scale = float(np.max(np.abs(M)))
        if float(np.max(np.abs(M - M.T))) > 1e-9 * scale:
            raise ValueError(f"{self.name}: the mass matrix M(q) {at} is not symmetric: not "
                             "an inertia (check mass_matrix)")
        eig = np.linalg.eigvalsh(M)
        if not eig[0] > 1e-12 * max(scale, 1e-300):
            raise ValueError(
                f"{self.name}: the mass matrix M(q) {at} is not positive definite "
                f"(eigenvalues {', '.join(f'{e:.4g}' for e in eig)}): not a physical inertia; "
                "check its masses, inertias and lengths (and mass_matrix)")


def _first(params, batch_dims: int):
    """A batch's first element of ``params`` (numpy), or None when any leaf is traced."""
    leaves = jax.tree_util.tree_leaves(params)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[(0,) * batch_dims], params)


def _check_output(call: str, run, shape: tuple[int, ...], params) -> None:
    """Run a user's plant function once; ``ValueError`` naming it (``call``) when it raises or
    returns other than real, finite values of ``shape``."""
    name = call.split("(")[0]
    try:
        out = np.asarray(run())
    except (KeyError, IndexError, TypeError, AttributeError, ValueError) as exc:
        keys = f" (params has keys: {', '.join(map(str, params))})" if isinstance(
            params, dict) else ""
        raise ValueError(f"{call} raised {type(exc).__name__} {exc} at q = q̇ = 0{keys}") from exc
    n = shape[0]
    if out.shape != shape:
        raise ValueError(f"{name} returned shape {out.shape}; expected {shape} for n = {n}")
    if out.dtype.kind not in "iuf":
        raise ValueError(f"{name} returned {out.dtype} values; expected real numbers")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} returned non-finite values at q = q̇ = 0: {out.tolist()}")


def integrate(plant, params, state: PlantState, Q, dt: float, substeps: int) -> PlantState:
    """Advance one control period ``dt`` with ``substeps`` semi-implicit Euler steps, ``Q`` held.

    ``q̇ ← q̇ + h·q̈``, ``q ← q + h·q̇`` with ``h = dt/substeps``. The returned ``qdd`` is the
    acceleration realised over the period, ``(q̇_end − q̇_start)/dt`` (exactly ``q̈`` if one substep).
    A plant with hidden state (``state.internal`` not ``()``) steps through its own
    ``substep(params, q, qd, internal, Q, h) -> (q, qd, internal)`` instead of ``accel``.
    """
    h = dt / substeps
    if getattr(plant, "substep", None) is not None and jax.tree_util.tree_leaves(state.internal):
        return _integrate_internal(plant, params, state, Q, dt, substeps)
    if substeps == 1:
        qdd = plant.accel(params, state.q, state.qd, Q)
        qd = state.qd + h * qdd
        return PlantState(state.q + h * qd, qd, qdd)

    def sub(carry, _):
        q, qd = carry
        qd = qd + h * plant.accel(params, q, qd, Q)
        return (q + h * qd, qd), None

    (q, qd), _ = jax.lax.scan(sub, (state.q, state.qd), None, length=substeps)
    return PlantState(q, qd, (qd - state.qd) / dt)


def _integrate_internal(plant, params, state: PlantState, Q, dt: float, substeps: int):
    """:func:`integrate` of a plant with hidden state: ``substeps`` calls of its ``substep``."""
    h = dt / substeps

    def sub(carry, _):
        return plant.substep(params, *carry, Q, h), None

    (q, qd, internal), _ = jax.lax.scan(sub, (state.q, state.qd, state.internal), None,
                                        length=substeps, unroll=True)
    return PlantState(q, qd, (qd - state.qd) / dt, internal)
