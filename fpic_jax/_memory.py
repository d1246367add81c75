"""Memory a run needs, estimated before it starts, checked against what this machine has.

A run that cannot fit is refused with a ``ValueError`` that gives the estimate and what to change
(``the run ... needs ≈ 600 GiB; this machine allows 11.8 GiB (...): shorten T or raise dt``),
instead of an allocation failure deep inside XLA or minutes of swapping. Nothing is allocated or
compiled to estimate.

What a rollout holds, per batch element (bytes of the loop's dtype):

- per control step: the scan's record row (``len(RECORDED_FIELDS)·n + 1`` values), the
  :class:`~fpic_jax.Trajectory` split from it (the same values, plus t and q^N) and the step
  inputs (t, q^N, q̇^N, q̈^N, q^N(t_{i+1}), the noise when sensing is noisy, the int32 index):
  640 B a step on the arm (n = 3, float64), 240 B on the motor (n = 1); measured peaks are
  about 15 % lower;
- once: the carried state twice (the initial and the final one: histories of ``h_max`` rows)
  and the block's per-run constants (its forgetting weights, ``3·h_max`` values), from their
  shapes (``jax.eval_shape``: nothing runs).

The limit is :data:`MEMORY_FRACTION` of the physical memory (``os.sysconf``), or the
accelerator's own memory (its ``bytes_limit``) when that is smaller; the environment variable
``FPIC_MEMORY_LIMIT`` (a number of bytes, e.g. ``8e9``) sets it instead.
"""

from __future__ import annotations

import functools
import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from ._kinematic import block_kernel, default_kernel_params, prepare_block
from ._loop import RECORDED_FIELDS
from ._params import ControlParams, LoopParams, SensingParams

__all__ = ["MAX_STEPS", "MEMORY_FRACTION", "check_memory", "check_steps", "check_substeps",
           "estimate_memory",
           "kernel_residual_bytes", "memory_limit", "require_memory"]

#: Most control steps in one run: the step index is an int32 (and step N's time is computed).
MAX_STEPS = 2**31 - 1
#: Share of the physical memory one run may plan for (the rest: the system, other processes, the
#: results' post-processing).
MEMORY_FRACTION = 0.5
#: Environment variable setting the limit in bytes instead.
LIMIT_ENV = "FPIC_MEMORY_LIMIT"


def check_steps(T: float, dt: float) -> int:
    """``N = round(T/dt)`` control steps; ``ValueError`` naming T [s] and dt [s] when N is more
    than :data:`MAX_STEPS` (or T/dt overflows)."""
    ratio = T / dt
    if not (math.isfinite(ratio) and ratio < MAX_STEPS + 0.5):
        raise ValueError(
            f"T/dt = {T:g} s / {dt:g} s = {ratio:.3g} control steps; at most {MAX_STEPS} (the "
            "step index is an int32): shorten T or raise dt"
        )
    return int(round(ratio))


def check_substeps(n_steps: int, dt: float, substeps) -> None:
    """``ValueError`` naming plant_dt [s] when ``n_steps`` control steps of ``dt`` [s], each
    integrated in ``substeps`` plant steps, make more than :data:`MAX_STEPS` plant steps (or
    ``substeps`` is not finite): the run's work is its plant steps, not its control steps."""
    total = float(n_steps) * float(substeps)
    if math.isfinite(total) and total < MAX_STEPS + 0.5:
        return
    T = n_steps * dt
    raise ValueError(
        f"plant_dt = dt/substeps = {dt:g} s / {float(substeps):.3g} = {dt / float(substeps):.3g} "
        f"s: N × substeps = {n_steps} × {float(substeps):.3g} = {total:.3g} plant integration "
        f"steps; at most {MAX_STEPS}: plant_dt must be ≥ {T / MAX_STEPS:.3g} s (T/{MAX_STEPS}, "
        "and ≤ dt): raise plant_dt or shorten T")


def _nbytes(tree) -> int:
    return sum(math.prod(a.shape) * np.dtype(a.dtype).itemsize
               for a in jax.tree_util.tree_leaves(tree))


def _step_bytes(loop) -> int:
    """Bytes held per control step (record row, trajectory row, inputs) of one element."""
    n = loop.n
    record = len(RECORDED_FIELDS) * n + 1
    trajectory = record + n + 1
    inputs = 4 * n + 2 + (n if loop.sensing.needs_noise else 0)
    return (record + trajectory + inputs) * np.dtype(loop.dtype).itemsize + 4


@functools.lru_cache(maxsize=64)
def _fixed_bytes(loop) -> int:
    """Bytes held once per element: the carried state (twice) and the block's constants."""
    n, h, dtype = loop.n, loop.h_max, jnp.dtype(loop.dtype)

    def parts(control, sensing):
        state = (loop.block.init(n, h, dtype), loop.sensing.init(sensing, n, dtype),
                 loop.deformation.init(n, dtype))
        params = LoopParams(control, (), (), sensing, (), (), (),
                            default_kernel_params(loop, control))
        return state, prepare_block(loop.block, params, loop.dt, h)

    state, aux = jax.eval_shape(parts, ControlParams(), SensingParams())
    return 2 * _nbytes(state) + _nbytes(aux)


def kernel_residual_bytes(loop) -> int:
    """Bytes the reverse pass saves per control step for the block's weighted sum (one element):
    exact: the (h_max, width) window and its h_max weights, ``h_max·(width + 1)`` values;
    soe(K): ``2·K·width`` (the K states and their products), independent of H; taps(M):
    ``M·(width + 1)``. ``width`` = the summed signal's size (2n for WSPD's [e, ė], else n)."""
    kernel = block_kernel(loop.block)
    width = getattr(loop.block, "history_width", lambda n: 0)(loop.n)
    if width == 0:
        return 0
    values = kernel.residual_values(loop.h_max, width)
    return int(values) * np.dtype(loop.dtype).itemsize


def estimate_memory(loop, batch: int = 1, *, grad: bool = False) -> int:
    """Bytes a rollout of ``loop`` (``batch`` elements at once) holds at its peak, estimated
    from the shapes alone (see :mod:`fpic_jax._memory`). ``grad``: a reverse pass through it
    too, counting the weighted sum's residuals per step (:func:`kernel_residual_bytes`; with
    ``loop.checkpoint`` = c > 0 only one chunk's c steps and the chunks' carries; and the
    plant's sub-steps: q, q̇, q̈ of each of ``loop.substeps - 1`` inner steps per step)."""
    nbytes = loop.n_steps * _step_bytes(loop) + _fixed_bytes(loop)
    if grad:
        steps = loop.n_steps if loop.checkpoint <= 0 else min(loop.checkpoint, loop.n_steps)
        inner = (loop.substeps - 1) * 3 * loop.n * np.dtype(loop.dtype).itemsize
        nbytes += steps * (kernel_residual_bytes(loop) + inner)
        if loop.checkpoint > 0:
            nbytes += (loop.n_steps // loop.checkpoint) * _fixed_bytes(loop) // 2
    return int(batch) * nbytes


def _gib(nbytes: float) -> str:
    """``nbytes`` in MiB, GiB or TiB, three digits."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes / 2**20:.3g} MiB"


def _physical_memory() -> int:
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def _device_limit() -> int | None:
    """The default device's own memory [bytes] when it reports one (accelerators; None on CPU)."""
    stats = jax.local_devices()[0].memory_stats() or {}
    return stats.get("bytes_limit")


def _limit() -> tuple[int, str]:
    """``(bytes, how the limit reads in a message)``."""
    text = os.environ.get(LIMIT_ENV, "").strip()
    if text:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{LIMIT_ENV}={text!r}: must be a number of bytes > 0 (e.g. 8e9)")
        return int(value), f"{LIMIT_ENV} allows {_gib(value)}"
    host = _physical_memory()
    limit = int(host * MEMORY_FRACTION)
    reason = (f"this machine allows {_gib(limit)} ({MEMORY_FRACTION:.0%} of its {_gib(host)}; "
              f"{LIMIT_ENV}=<bytes> sets another limit)")
    device = _device_limit()
    if device is not None and device < limit:
        kind = jax.local_devices()[0].platform.upper()
        limit, reason = int(device), f"the {kind} holds {_gib(device)}"
    return limit, reason


def memory_limit() -> int:
    """Bytes one run may plan to use here (see :mod:`fpic_jax._memory`)."""
    return _limit()[0]


def require_memory(nbytes: int, what: str, hint: str) -> None:
    """``ValueError`` when ``nbytes`` exceed :func:`memory_limit`: ``"<what> needs ≈ 12 GiB;
    this machine allows 8 GiB (...): <hint>"``."""
    limit, reason = _limit()
    if nbytes > limit:
        raise ValueError(f"{what} needs ≈ {_gib(nbytes)}; {reason}: {hint}")


def check_memory(loop, batch: int = 1, *, what: str | None = None) -> int:
    """Refuse (``ValueError``) a rollout of ``loop`` over ``batch`` elements that cannot be
    represented (more than :data:`MAX_STEPS` control steps, or plant steps:
    :func:`check_substeps`) or cannot fit; returns the estimate
    [bytes]."""
    T = loop.n_steps * loop.dt
    if loop.n_steps > MAX_STEPS:
        raise ValueError(
            f"n_steps = {loop.n_steps:.3g} control steps (T = {T:g} s at dt = {loop.dt:g} s); at "
            f"most {MAX_STEPS} (the step index is an int32): shorten T or raise dt"
        )
    check_substeps(loop.n_steps, loop.dt, loop.substeps)
    nbytes = estimate_memory(loop, batch)
    if batch > 1 and estimate_memory(loop) <= memory_limit():
        hint = "run fewer elements at once"
    elif loop.n_steps * _step_bytes(loop) >= _fixed_bytes(loop):
        hint = "shorten T or raise dt"
    else:
        hint = "lower H (and h_max)"
    shown = what or (f"the run (N = {loop.n_steps} steps of dt = {loop.dt:g} s, T = {T:g} s, "
                     f"n = {loop.n}, h_max = {loop.h_max}" + (f", batch {batch}" if batch > 1
                                                              else "") + ")")
    require_memory(nbytes, shown, hint)
    return nbytes
