"""User-facing entry points: validated, jitted simulation with readable errors (``throw=``)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from ._batch import map_batch, split_varying
from ._jit import Translating, check_on_host
from ._loop import ClosedLoop, Rollout, rollout
from ._memory import check_memory
from ._params import LoopParams
from ._status import ERROR_MASK, SimulationError
from ._validation import validate


@functools.partial(jax.jit, static_argnums=0)
def _rollout_jit(loop, params, key):
    return rollout(loop, params, key)


def _raise_if_error(status, status_step, dt):
    status, status_step = np.asarray(status), np.asarray(status_step)
    bad = (status & ERROR_MASK) != 0
    if np.any(bad):
        idx = np.flatnonzero(np.ravel(bad))[0]
        raise SimulationError(int(np.ravel(status)[idx]), int(np.ravel(status_step)[idx]), dt)


def simulate(
    loop: ClosedLoop,
    params: LoopParams,
    key=None,
    *,
    throw: bool = True,
    check: bool = True,
) -> Rollout:
    """Simulate a closed loop: validate, run the jitted scan, and raise on an error status.

    Args:
        loop: static structure (:class:`ClosedLoop`).
        params: :class:`LoopParams` (traced: new values never retrace).
        key: ``jax.random`` key, required by noisy sensing.
        throw: raise :class:`SimulationError` if the run stopped on an error (non-finite,
            diverged, R exceeded); under ``vmap``, the first failing element's. With ``False``
            the status is returned (per element under vmap).
        check: validate ``loop`` and ``params`` first (skipped for traced values) and refuse a
            run that cannot fit in memory (:func:`fpic_jax.check_memory`).

    Returns:
        :class:`Rollout` ``(trajectory, status, status_step)``.

    Errors under transformations: traced, the check runs as a host callback. Under ``jax.grad``
    or ``jax.vmap`` without an outer ``jit`` it runs here and raises ``SimulationError``. Inside
    ``jax.jit`` (or ``lax.scan``) XLA runs it later and reports it as
    ``jax.errors.JaxRuntimeError``, unless the call goes through :func:`fpic_jax.jit` (a
    ``jax.jit`` that re-raises the ``SimulationError``) or sits in ``with
    fpic_jax.simulation_errors():``. Traced under a plain ``jax.jit`` outside both, ``throw=True``
    warns once (:class:`fpic_jax.ThrowUnderJitWarning`); ``throw=False`` never raises.
    """
    if check:
        validate(loop, params)
        check_memory(loop)
    out = _rollout_jit(loop, params, key)
    if not throw:
        return out
    check_status = functools.partial(_raise_if_error, dt=loop.dt)
    if isinstance(out.status, jax.core.Tracer):
        with Translating():
            check_on_host(check_status, out.status, out.status_step)
    else:
        check_status(out.status, out.status_step)
    return out


#: LoopParams fields kept batched by :func:`simulate_batch` even when equal across the batch.
BLOCK_FIELDS = ("control", "kernel")


def simulate_batch(
    loop: ClosedLoop,
    params: LoopParams,
    keys=None,
    *,
    check: bool = True,
    devices=None,
    chunk: int | None = None,
    broadcast_constants: bool = True,
) -> Rollout:
    """``vmap`` of the rollout over a leading batch axis of ``params`` (and ``keys``), sharded
    over every local device (:func:`fpic_jax.map_batch`; see :func:`fpic_jax.use_host_devices`
    to give each CPU core a device).

    Every leaf of ``params`` must carry the batch axis (use :func:`fpic_jax.stack_params`); the
    leaves equal across the batch are broadcast, not vmapped (:func:`fpic_jax.split_varying`),
    so their per-run constants are computed once, except the block's (``control``, ``kernel``:
    see :data:`BLOCK_FIELDS`), which stay batched. The compile is specialised on which leaves
    vary (``broadcast_constants=False``: every leaf vmapped, one compile per shape). Never raises
    on a bad run: each element keeps its own ``status``. ``devices``/``chunk``: as
    :func:`fpic_jax.map_batch`.
    """
    if check:
        validate(loop, params, batch_dims=1)
        check_memory(loop, batch=np.shape(jax.tree_util.tree_leaves(params)[0])[0])
    if broadcast_constants:
        shared, axes = split_varying(params)
        # The block's parameters stay batched: a weight vector shared by the batch against
        # batched histories makes XLA:CPU rearrange the histories every step (measured 1.7x
        # slower per set with the exact kernel, 1.2x with soe; docs/choices.md).
        keep = {f: getattr(params, f) for f in BLOCK_FIELDS if f in params._fields}
        shared = shared._replace(**keep)
        axes = axes._replace(**{f: jax.tree_util.tree_map(lambda _: 0, v) for f, v in keep.items()})
    else:
        shared, axes = params, jax.tree_util.tree_map(lambda _: 0, params)
    return map_batch(
        _BatchRollout(loop), (shared, keys), (axes, None if keys is None else 0),
        devices=devices, chunk=chunk,
    )


@dataclasses.dataclass(frozen=True)
class _BatchRollout:
    """One element of :func:`simulate_batch` (hashable: ``map_batch`` caches its compile)."""

    loop: ClosedLoop

    def __call__(self, element):
        params, key = element
        return rollout(self.loop, params, key)


def stack_params(items) -> LoopParams:
    """Stack a list of :class:`LoopParams` into one with a leading batch axis."""
    items = list(items)
    if not items:
        raise ValueError("stack_params needs at least one LoopParams")
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *items)
