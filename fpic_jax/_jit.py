"""Errors that keep their type under ``jit``: :func:`jit`, :func:`simulation_errors`.

``simulate(..., throw=True)`` checks a run's status in a host callback. Eagerly (no trace, or
``jax.grad``/``jax.vmap`` with no outer ``jit``) the callback runs inside ``simulate`` and the
:class:`~fpic_jax.SimulationError` reaches the caller as itself. Inside a staged computation
(``jax.jit``, ``lax.scan``) it runs later, in XLA, which reports any Python exception of a
callback as ``jax.errors.JaxRuntimeError``. So (equinox's ``filter_jit`` pattern) the callback
records the error it raises as *pending*, and :func:`jit` (``jax.jit`` that also waits for the
result) and :func:`simulation_errors` (a context manager around plain ``jax.jit``/``grad``/
``vmap`` code) turn a ``JaxRuntimeError`` whose pending error was raised during the call back
into that ``SimulationError``. Every other error passes unchanged.

Under ``vmap`` the batch reaches one callback (``custom_vmap``), which raises for the first
failing element. Tracing ``simulate(throw=True)`` in a staged computation outside both wrappers
warns once per process (:class:`ThrowUnderJitWarning`). Pending errors are kept process-wide
(XLA runs callbacks on its own threads), matched to a call by sequence number and message.
"""

from __future__ import annotations

import collections
import functools
import logging
import threading
import warnings

import jax
import jax.numpy as jnp

from ._status import SimulationError

_PENDING_MAX = 8  #: errors kept for wrappers to collect (plain ``jax.jit`` never collects)
_lock = threading.Lock()
_pending: collections.deque = collections.deque(maxlen=_PENDING_MAX)  # (seq, SimulationError)
_seq = 0
_local = threading.local()  # trace-time state of the calling thread: depth, ran
_warned = False


class ThrowUnderJitWarning(UserWarning):
    """``simulate(throw=True)`` traced in a plain ``jax.jit`` (no ``fj.jit``, no context)."""


class _DropSimulationErrorLogs(logging.Filter):
    """JAX logs each failing callback's traceback; a SimulationError is reported by its raise."""

    def filter(self, record):
        return not (record.exc_info and isinstance(record.exc_info[1], SimulationError))


logging.getLogger("jax._src.debugging").addFilter(_DropSimulationErrorLogs())


def _record(error: SimulationError) -> None:
    global _seq
    with _lock:
        _seq += 1
        _pending.append((_seq, error))


def _since() -> int:
    with _lock:
        return _seq


def _pop(since: int, match) -> SimulationError | None:
    """Remove and return the first pending error recorded after ``since`` that ``match``es."""
    with _lock:
        for item in _pending:
            if item[0] > since and match(item[1]):
                _pending.remove(item)
                return item[1]
    return None


class Translating:
    """Context: re-raise a SimulationError recorded in the block in place of its JaxRuntimeError.

    ``guard`` also marks the block for :func:`check_on_host` (no warning inside it).
    """

    def __init__(self, guard: bool = False):
        self.guard = guard

    def __enter__(self):
        self.since = _since()
        if self.guard:
            _local.depth = getattr(_local, "depth", 0) + 1

    def __exit__(self, typ, exc, tb):
        if self.guard:
            _local.depth -= 1
        if isinstance(exc, SimulationError):  # raised directly by a callback that ran eagerly
            _pop(self.since, lambda e: e is exc)
        elif isinstance(exc, jax.errors.JaxRuntimeError):
            error = _pop(self.since, lambda e: str(e) in str(exc))
            if error is not None:
                raise error.with_traceback(None) from None
        return False


def simulation_errors() -> Translating:
    """Context manager: a failing ``simulate(throw=True)`` raises ``SimulationError`` in it.

    For plain ``jax.jit``/``jax.grad``/``jax.vmap`` code (``with fj.simulation_errors():
    jax.jit(f)(params)``); results must be ready inside the block (block on them there).
    """
    return Translating(guard=True)


def jit(fun=None, /, **jit_kwargs):
    """``jax.jit`` (same keywords, a decorator too) that raises ``SimulationError`` as itself.

    Compiled once, like ``jax.jit``; each call waits for its result, so that an error of the
    run surfaces in the call.
    """
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    jitted = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        with simulation_errors():
            return jax.block_until_ready(jitted(*args, **kwargs))

    return call


def _on_host(check):
    """The host side: note that it ran, record the SimulationError it raises."""

    def run(*arrays):
        _local.ran = True
        try:
            check(*arrays)
        except SimulationError as error:
            _record(error)
            raise

    return run


def _batched(callback):
    """``debug.callback(callback, *arrays)`` that sees a whole ``vmap`` batch in one call."""

    @jax.custom_batching.custom_vmap
    def bound(*arrays):
        jax.debug.callback(callback, *arrays)
        return ()

    @bound.def_vmap
    def _rule(axis_size, in_batched, *arrays):
        bound(*(_batched_arg(x, b, axis_size) for x, b in zip(arrays, in_batched, strict=True)))
        return (), ()

    return bound


def _batched_arg(x, batched: bool, size: int):
    return x if batched else jnp.broadcast_to(x, (size, *jnp.shape(x)))


def check_on_host(check, *arrays) -> None:
    """Run ``check(*arrays)`` (which may raise ``SimulationError``) in a host callback.

    Under ``vmap`` ``check`` gets the batched arrays. Warns once if the callback was staged
    outside :func:`jit` and :func:`simulation_errors`.
    """
    _local.ran = False
    _batched(_on_host(check))(*arrays)
    if not _local.ran and getattr(_local, "depth", 0) == 0:
        _warn_once()


def _warn_once() -> None:
    global _warned
    if _warned:
        return
    _warned = True
    warnings.warn(
        "simulate(throw=True) was traced inside jax.jit (or another staged computation): a "
        "failing run will raise jax.errors.JaxRuntimeError there, not SimulationError. Use "
        "fpic_jax.jit, wrap the call in `with fpic_jax.simulation_errors():`, or pass "
        "throw=False and check the returned status.",
        ThrowUnderJitWarning,
        stacklevel=4,
    )
