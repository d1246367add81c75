"""Up-front checks: every parameter is validated before anything runs (loud ``ValueError``s).

Traced values (inside a user's ``jit``/``vmap``/``grad``) cannot be inspected and are skipped;
their failures surface through the run's status instead.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import numpy as np

from ._params import ControlParams, LoopParams, SensingParams
from ._parts import validate_part, validate_parts
from ._spec import PARAMS, interval_text


def _concrete(x):
    """NumPy view of ``x``, or None when it is traced (cannot be checked now)."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def check_finite(name: str, x) -> None:
    """``ValueError`` naming ``name`` if ``x`` holds NaN or inf."""
    a = _concrete(x)
    if a is None or a.dtype.kind not in "fc":
        return
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; got {a.tolist() if a.size < 10 else a}")


def check_range(name: str, x, lo, lo_inc, hi, hi_inc, meaning: str = "") -> None:
    """``ValueError`` naming ``name`` and its valid interval if ``x`` (any shape) is outside it."""
    a = _concrete(x)
    if a is None:
        return
    check_finite(name, a)
    ok = (a >= lo if lo_inc else a > lo) & (a <= hi if hi_inc else a < hi)
    if not np.all(ok):
        bad = a[~ok] if a.ndim else a
        what = f" ({meaning})" if meaning else ""
        raise ValueError(
            f"{name}{what} must be in {interval_text(lo, lo_inc, hi, hi_inc)}; "
            f"got {np.ravel(bad)[0]:g}"
        )


def check_param(name: str, x, shown: str | None = None) -> None:
    """``ValueError`` naming the parameter (as ``shown``, default ``name``), its meaning and
    valid interval (from the registry) if ``x`` (any shape) is outside it."""
    p = PARAMS[name]
    check_range(shown or name, x, *p.interval, p.label)


def check_registered(tree, group: str, part: str | None = None, where: str = "") -> None:
    """Check every field of the NamedTuple ``tree`` that the registry knows in ``group`` (of
    ``part``) against its interval (named ``where.field`` when ``where`` is given); every
    other leaf must be finite."""
    known = set(PARAMS.names(group, part))
    for name in getattr(tree, "_fields", ()):
        if name in known:
            check_param(name, getattr(tree, name), f"{where}.{name}" if where else name)
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        check_finite(f"{where or group}{jax.tree_util.keystr(path)}", leaf)


def validate_control(c: ControlParams, h_max: int) -> None:
    check_registered(c, "control")
    H = _concrete(c.H)
    if H is not None:
        if not np.all(H == np.round(H)):
            raise ValueError(f"H (memory length) must be an integer; got {np.ravel(H)[0]:g}")
        if np.any(H > h_max):
            raise ValueError(
                f"H (memory length) must be in [1, h_max={h_max}] (the static buffer length); "
                f"got {int(np.max(H))}: raise h_max"
            )


class _Period(NamedTuple):
    """The closed loop as far as a caller that only knows its control period δt [s] can say."""

    dt: float


def validate_sensing(s: SensingParams, sensing, loop) -> None:
    """Registry ranges of ``s``, then the sensing part's own ``validate`` (Λ_f stable, f_c below
    Nyquist, ...); ``loop``: the :class:`ClosedLoop`, or only its δt [s]."""
    check_registered(s, "sensing")
    validate_part(sensing, s, loop if hasattr(loop, "dt") else _Period(float(loop)))


def _check_int(name: str, value, lo: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer ≥ {lo}; got {value!r}")


def validate_loop(loop) -> None:
    """Static structure: δt, horizon, buffer, sub-steps, dtype, and the parts' compatibility."""
    if not isinstance(loop.dt, (int, float)) or not math.isfinite(loop.dt) or loop.dt <= 0:
        raise ValueError(f"dt (control period) must be a finite float > 0 s; got {loop.dt!r}")
    _check_int("n_steps", loop.n_steps, 1)
    _check_int("substeps", loop.substeps, 1)
    _check_int("h_max", loop.h_max, 1)
    _check_int("checkpoint", loop.checkpoint, 0)
    _check_int("truncate", loop.truncate, 0)
    if loop.dtype not in ("float64", "float32"):
        raise ValueError(f"dtype must be 'float64' or 'float32'; got {loop.dtype!r}")
    if not (loop.max_error > 0):
        raise ValueError(f"max_error must be > 0 rad; got {loop.max_error!r}")
    if loop.reference.n != loop.plant.n:
        raise ValueError(
            f"reference has {loop.reference.n} joints but the plant {loop.plant.name} has "
            f"{loop.plant.n}"
        )


def _check_shape(name: str, x, n: int, batch_dims: int = 0) -> None:
    shape = np.shape(x)[batch_dims:]
    if shape not in ((), (n,)):
        raise ValueError(f"{name} must be a scalar or have shape ({n},); got shape {shape}")


def validate(loop, params: LoopParams, *, batch_dims: int = 0) -> None:
    """Check ``loop`` and ``params`` together; raises ``ValueError`` naming the first bad value.

    The generic checks (registry ranges, shapes, finiteness) come first, then each part's own
    ``validate(params, loop, batch_dims=...)`` (see :mod:`fpic_jax._parts`), a user's part too.
    ``batch_dims`` leading axes of every leaf are batch axes (ranges are checked elementwise).
    """
    validate_loop(loop)
    if not isinstance(params, LoopParams):
        raise ValueError(f"params must be a LoopParams; got {type(params).__name__}")
    validate_control(params.control, loop.h_max)
    check_registered(params.sensing, "sensing")
    for name in ("q0", "qd0"):
        _check_shape(name, getattr(params, name), loop.n, batch_dims)
        check_finite(name, getattr(params, name))
    check_registered(params.plant, "plant", loop.plant.name, where="plant")
    for part in ("model", "reference"):
        leaves = jax.tree_util.tree_leaves_with_path(getattr(params, part))
        for path, leaf in leaves:
            check_finite(f"{part}{jax.tree_util.keystr(path)}", leaf)
    validate_parts(loop, params, batch_dims)
    check_state = getattr(loop.plant, "check_state", None)
    if check_state is not None:  # the plant's plausibility at the start state (M(q0) > 0)
        check_state(params.plant, params.q0, batch_dims)
