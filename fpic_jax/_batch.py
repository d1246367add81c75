"""Batches that use every core: host devices, a 1-D batch mesh, and a sharded ``vmap`` of only
the leaves that vary.

XLA:CPU runs one computation on one core: a ``vmap`` over 1024 parameter sets on one device uses
one of the machine's cores. Splitting the host into several JAX devices
(:func:`use_host_devices`, or ``FPIC_JAX_HOST_DEVICES`` / ``XLA_FLAGS=--xla_force_host_platform_
device_count=N`` before JAX starts) and sharding the batch axis over them
(:func:`map_batch`) runs one slice per core. Leaves that are equal across the batch are passed
once (``in_axes=None``, :func:`split_varying`): per-run constants computed from them (the
blocks' forgetting weights, the sensing's filter coefficients) are then computed once for the
whole batch. See docs/choices.md, "Batches on CPU".
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: Environment variable read when fpic_jax is imported: split the host into this many JAX CPU
#: devices (an integer ≥ 1, or ``auto`` = one per core) if JAX has not started yet.
HOST_DEVICES_ENV = "FPIC_JAX_HOST_DEVICES"
#: The name of the batch axis of :func:`batch_mesh`.
BATCH_AXIS = "batch"
#: Elements per ``vmap`` on a CPU device (``chunk=None``): a chunk's carried histories stay in
#: the core's cache (measured on the PUMA WSPD batch, B = 1024: faster than all at once, see
#: docs/choices.md "Batches on CPU"). Accelerators take the whole local batch at once.
CPU_CHUNK = 128


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def use_host_devices(n: int | str | None = None) -> int:
    """Split this host's CPU into ``n`` JAX devices (default / ``"auto"``: one per usable core).

    Must run before JAX computes anything in the process (importing jax and fpic_jax is fine):
    it sets ``jax_num_cpu_devices``. Returns the number of CPU devices. Calling it again with the
    count already in force is a no-op; asking for another count after JAX has started raises
    ``RuntimeError`` (the device count of a running backend cannot change). A CLI calls it
    first thing; a library never calls it on its user's behalf (the environment variable
    ``FPIC_JAX_HOST_DEVICES`` does the same at ``import fpic_jax``).
    """
    if n is None or n == "auto":
        n = _cpu_count()
    if isinstance(n, str):
        try:
            n = int(n)
        except ValueError:
            raise ValueError(f"host devices must be an integer ≥ 1 or 'auto'; got {n!r}") from None
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"host devices must be an integer ≥ 1 or 'auto'; got {n!r}")
    n = int(n)
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:
        have = len(jax.devices("cpu"))
        if have != n:
            raise RuntimeError(
                f"use_host_devices({n}): JAX has already started with {have} CPU device(s); "
                f"call it (or set {HOST_DEVICES_ENV}={n}) before any JAX computation runs"
            ) from None
        return have
    return n


def use_every_core(args=None) -> int | None:
    """One JAX CPU device per core for an ``fpic`` command, before JAX starts, so that its
    batches (populations, sweep points, a reproduction's variants) are sharded over the cores
    (a fused closed loop runs on one thread); the commands' default.

    Left alone (returns ``None``) when ``FPIC_JAX_HOST_DEVICES`` is set (it chose at
    ``import fpic_jax``: ``FPIC_JAX_HOST_DEVICES=1`` runs on one device), when several
    processes split the work (``args.distributed``, ``args.processes > 1``,
    ``FPIC_PROCESS_ID``), or when JAX has already started in this process (a command called as
    a library). Otherwise returns the device count set. Results do not depend on the count: a
    batch's elements are computed alike on any device (``fpic sweep``'s are bit-identical).
    """
    if HOST_DEVICES_ENV in os.environ or getattr(args, "distributed", False) \
            or (getattr(args, "processes", 1) or 1) > 1 or os.environ.get("FPIC_PROCESS_ID"):
        return None
    try:
        return use_host_devices("auto")
    except RuntimeError:  # JAX already started in this process
        return None


def report_devices(command: str, file=None) -> int:
    """Print (to stderr) how many JAX devices ``fpic <command>`` runs on, and how to change
    it; returns the count."""
    import sys

    devices = jax.devices()
    n = len(devices)
    print(f"fpic {command}: {n} {devices[0].platform.upper()} device(s) ({HOST_DEVICES_ENV}=N "
          "to choose N)",
          file=sys.stderr if file is None else file)
    return n


def batch_mesh(devices=None) -> Mesh:
    """A 1-D :class:`jax.sharding.Mesh` over ``devices`` (default: every local device), axis
    ``"batch"``. Pure: builds nothing else (the sweep and :func:`map_batch` share it)."""
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must hold at least one JAX device")
    return Mesh(np.array(devices), (BATCH_AXIS,))


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _same_along_batch(x) -> bool:
    if _is_traced(x) or np.ndim(x) == 0:
        return False
    a = np.asarray(x)
    first = np.broadcast_to(a[:1], a.shape)
    return bool(a.shape[0] > 0 and np.array_equal(a, first, equal_nan=True))


def split_varying(tree):
    """``(tree', axes)``: leaves of ``tree`` equal along their leading (batch) axis replaced by
    their first element with axis ``None``; the others kept, axis 0.

    ``axes`` has the structure of ``tree`` (``0``/``None`` per leaf): ``jax.vmap(f,
    in_axes=axes)(tree')`` equals ``jax.vmap(f)(tree)``, and the constant leaves are broadcast
    instead of vmapped. Traced leaves are kept batched (their values are unknown).
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    same = [_same_along_batch(x) for x in leaves]
    out = [x[0] if s else x for x, s in zip(leaves, same, strict=True)]
    axes = [None if s else 0 for s in same]
    return treedef.unflatten(out), treedef.unflatten(axes)


def _batch_size(leaves, batched) -> int:
    sizes = {int(np.shape(x)[0]) for x, b in zip(leaves, batched, strict=True) if b}
    if len(sizes) != 1:
        raise ValueError(
            f"map_batch: the batched leaves must share one leading size; got {sorted(sizes)}"
        )
    return sizes.pop()


def _pad(x, to: int):
    """``x`` with its leading axis grown to ``to`` by repeating the last element."""
    extra = to - int(np.shape(x)[0])
    if extra == 0:
        return x
    xp = jax.numpy if isinstance(x, jax.Array) else np
    return xp.concatenate([x, xp.repeat(x[-1:], extra, axis=0)])


@dataclasses.dataclass(frozen=True)
class _Spec:
    """Static description of a batched call (hashable: a jit static argument)."""

    fn: Any
    treedef: Any
    batched: tuple[bool, ...]
    chunk: int


def _merge(spec: _Spec, b_leaves, s_leaves):
    b, s = iter(b_leaves), iter(s_leaves)
    return spec.treedef.unflatten([next(b) if f else next(s) for f in spec.batched])


def _local(spec: _Spec, b_leaves, s_leaves):
    """``spec.fn`` over the leading axis of ``b_leaves`` (``chunk`` at a time if > 0)."""
    one = lambda b: spec.fn(_merge(spec, b, s_leaves))
    size = int(np.shape(b_leaves[0])[0]) if b_leaves else 1
    if spec.chunk and size > spec.chunk:
        return jax.lax.map(one, b_leaves, batch_size=spec.chunk)
    return jax.vmap(one)(b_leaves)


@functools.partial(jax.jit, static_argnames=("spec", "mesh"))
def _sharded(b_leaves, s_leaves, *, spec: _Spec, mesh: Mesh | None):
    if mesh is None:
        return _local(spec, b_leaves, s_leaves)
    batch, shared = PartitionSpec(BATCH_AXIS), PartitionSpec()
    return jax.shard_map(
        functools.partial(_local, spec),
        mesh=mesh,
        in_specs=(batch, shared),
        out_specs=batch,
        check_vma=False,
    )(b_leaves, s_leaves)


def map_batch(fn, tree, axes=0, *, devices=None, chunk: int | None = None):
    """``jax.vmap(fn, in_axes=(axes,))(tree)``, the batch sharded over ``devices``.

    Args:
        fn: a function of one pytree (one element of the batch) returning a pytree of arrays.
            Hashable (a module-level function or a frozen dataclass): the compile is cached on it.
        tree: the batch; leaves with axis 0 in ``axes`` carry the batch axis first, the others
            are shared by every element (see :func:`split_varying`).
        axes: ``0``, or a pytree of ``0``/``None`` with the structure of ``tree``.
        devices: the devices to shard over (default: every local device; one device = a plain
            ``vmap``). The batch is padded to a multiple of their number with copies of its last
            element, whose results are dropped.
        chunk: elements per ``vmap`` on each device (``lax.map(batch_size=chunk)``; 0 = all at
            once; None = :data:`CPU_CHUNK` on CPU devices, all at once on accelerators).

    Returns:
        ``fn``'s outputs with a leading batch axis. The same values as the unsharded ``vmap``,
        bit for bit (each element runs the same program). Under an outer ``jit`` (traced
        leaves) it is a plain ``vmap`` of ``fn`` (the caller's jit decides the placement).
    """
    if chunk is not None and not (
        isinstance(chunk, (int, np.integer)) and not isinstance(chunk, bool) and chunk >= 0
    ):
        raise ValueError(f"chunk must be an integer ≥ 0 (0 = the whole batch); got {chunk!r}")
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    if axes == 0:
        batched = tuple(True for _ in leaves)
    else:
        ax = treedef.flatten_up_to(axes)
        if any(a not in (0, None) for a in ax):
            raise ValueError(f"axes must be 0 or None per leaf; got {sorted(set(map(str, ax)))}")
        batched = tuple(a == 0 for a in ax)
    if not any(batched):
        raise ValueError("map_batch needs at least one leaf with the batch axis (axes 0)")
    B = _batch_size(leaves, batched)
    mesh = None if any(_is_traced(x) for x in leaves) else batch_mesh(devices)
    if chunk is None:
        cpu = mesh is not None and all(d.platform == "cpu" for d in mesh.devices.flat)
        chunk = CPU_CHUNK if cpu else 0
    spec = _Spec(fn, treedef, batched, int(chunk))
    b_leaves = [x for x, f in zip(leaves, batched, strict=True) if f]
    s_leaves = [x for x, f in zip(leaves, batched, strict=True) if not f]
    if mesh is None:
        return _local(spec, b_leaves, s_leaves)
    n_dev = mesh.devices.size
    if n_dev == 1:
        return _sharded(b_leaves, s_leaves, spec=spec, mesh=None)
    padded = -(-B // n_dev) * n_dev
    batch = NamedSharding(mesh, PartitionSpec(BATCH_AXIS))
    shared = NamedSharding(mesh, PartitionSpec())
    b_leaves = [jax.device_put(_pad(x, padded), batch) for x in b_leaves]
    s_leaves = [jax.device_put(x, shared) for x in s_leaves]
    out = _sharded(b_leaves, s_leaves, spec=spec, mesh=mesh)
    if padded != B:
        out = jax.tree_util.tree_map(lambda a: a[:B], out)
    return out


def apply_host_devices_env() -> None:
    """``use_host_devices`` from ``FPIC_JAX_HOST_DEVICES`` if it is set (at ``import fpic_jax``).

    A bad value is a ``ValueError``; a JAX that has already started with another device count
    (fpic_jax imported after a JAX computation) gets a warning and keeps its devices."""
    value = os.environ.get(HOST_DEVICES_ENV, "").strip()
    if not value:
        return
    try:
        use_host_devices(value)
    except ValueError as err:
        raise ValueError(f"{HOST_DEVICES_ENV}: {err}") from None
    except RuntimeError as err:
        warnings.warn(f"{HOST_DEVICES_ENV} ignored: {err}", RuntimeWarning, stacklevel=3)
