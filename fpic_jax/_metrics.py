"""Performance metrics of the paper's Tables III and IV (SPEC §6), plus effort/chattering.

All arrays are **time-major**: ``t`` has shape ``(N,)``; signals ``e``, ``q``, ``Q``, ``angle``
have shape ``(N,)`` or ``(N, n)`` (any trailing shape is allowed; reductions run over axis 0,
so results have the trailing shape: ``(n,)`` for ``(N, n)`` inputs, ``()`` for ``(N,)``).

Every function is written with ``jax.numpy``: it accepts numpy or JAX arrays, returns JAX arrays
(``format_table`` returns a ``str``), and can be ``jax.jit``-ed and differentiated where the
definition allows it (``max`` and ``|.|`` have sub-gradients; settling times are piecewise
constant in ``q`` and have zero gradient). Precision follows the inputs and JAX's x64 flag;
the package enables float64.

Definitions (paper §6.2–6.3; each choice the paper leaves open is stated in the docstrings):

* Tracking (Table IV), over the samples with ``t0 <= t <= t1`` (both ends inclusive):
  ``e_max = max|e|``, ``mu_e = mean|e|``, ``sigma_e = sqrt(mean((|e| - mu_e)**2))``
  (population standard deviation *of |e|*, divisor N, exactly as the paper writes it).
* Set point (Table III), per piecewise-constant segment of ``q_nom``: percent overshoot relative
  to the step size, settling time into a ``band`` (0.05 rad in the paper), and the steady-state
  error ``e_ss = mean(level - q)`` over the last ``ss_fraction`` of the segment (sign convention
  of SPEC: ``e = q^N - q``).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._math import safe_sqrt

__all__ = [
    "PAPER_SETPOINT_BAND",
    "PAPER_TRACKING_WINDOW",
    "RotationStats",
    "SetpointMetrics",
    "TrackingMetrics",
    "chattering",
    "control_effort",
    "format_table",
    "oscillation_share",
    "OSCILLATION_HZ",
    "rotation_angle_stats",
    "segment_bounds",
    "setpoint_metrics",
    "smooth_max",
    "soft_overshoot",
    "tracking_metrics",
]

#: The window of the paper's Table IV (seconds): transients before 10 s are excluded.
PAPER_TRACKING_WINDOW: tuple[float, float] = (10.0, 45.0)
#: The settling band of the paper's Table III (rad).
PAPER_SETPOINT_BAND: float = 0.05
#: Where oscillation starts [Hz]: the control signal's power above it is a limit cycle or
#: chattering, not tracking. The paper's references are at most 0.16 Hz (the motor's 0.1 Hz,
#: the arm's cosines), so 5 Hz sits 30–50× above their bandwidth and below the 10–15 Hz limit
#: cycles a badly tuned rig loop shows (docs/choices.md, "Oscillation").
OSCILLATION_HZ: float = 5.0


class TrackingMetrics(NamedTuple):
    """Table IV indices, each with the trailing shape of ``e`` (``(n,)`` per joint), in e's units
    (rad for joint errors). NaN when the window holds no sample."""

    e_max: jax.Array
    mu_e: jax.Array
    sigma_e: jax.Array


class SetpointMetrics(NamedTuple):
    """Table III indices, one entry per set-point segment: every field has shape ``(K,)``.

    t_s: settling time [s] from the segment's first sample; ``inf`` if the response is still
        outside the band at the segment's last sample (never settles).
    overshoot_pct: percent overshoot ``sigma_%`` relative to ``|step_size|`` [%]; NaN for a
        zero step.
    e_ss: steady-state error ``mean(level - q)`` over the segment's tail [rad].
    step_time: time of the segment's first sample (the jump instant) [s].
    step_size: ``level_k - level_{k-1}`` [rad] (see :func:`setpoint_metrics` for k = 0).
    """

    t_s: jax.Array
    overshoot_pct: jax.Array
    e_ss: jax.Array
    step_time: jax.Array
    step_size: jax.Array


class RotationStats(NamedTuple):
    """Statistics of the abstract rotation angle ``lambda_a * phi`` [rad], trailing shape of the
    input."""

    max_abs: jax.Array
    mean_abs: jax.Array


# --------------------------------------------------------------------------------------------
# helpers


def _bcast_mask(mask: jax.Array, ndim: int) -> jax.Array:
    """(N,) mask -> (N, 1, ..., 1) so that it broadcasts against an (N, ...) array."""
    return jnp.reshape(mask, mask.shape + (1,) * (ndim - 1))


def _window_bounds(window) -> tuple[Any, Any]:
    """(t0, t1) or None -> (lo, hi) with +-inf for missing bounds (values may be traced)."""
    if window is None:
        return -jnp.inf, jnp.inf
    t0, t1 = window
    return (-jnp.inf if t0 is None else t0), (jnp.inf if t1 is None else t1)


def _as_float(x) -> jax.Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


# The public functions validate and normalise their arguments in Python, then call one jitted
# core each: eager calls then cost one XLA dispatch (not one per jnp op), and under an outer
# jit / grad / vmap the core is simply inlined.


# --------------------------------------------------------------------------------------------
# tracking (Table IV)


@jax.jit
def _tracking_core(t, e, lo, hi):
    mask = _bcast_mask((t >= lo) & (t <= hi), e.ndim)
    count = jnp.broadcast_to(jnp.sum(mask, axis=0), e.shape[1:]).astype(e.dtype)
    abs_e = jnp.abs(jnp.where(mask, e, 0.0))  # NaNs outside the window are removed first
    has = count > 0
    safe_count = jnp.where(has, count, 1.0)
    e_max = jnp.max(jnp.where(mask, abs_e, -jnp.inf), axis=0)
    mu_e = jnp.sum(abs_e, axis=0) / safe_count
    dev = jnp.where(mask, abs_e - mu_e, 0.0)
    sigma_e = safe_sqrt(jnp.sum(dev * dev, axis=0) / safe_count)
    nan = jnp.nan
    return TrackingMetrics(
        jnp.where(has, e_max, nan), jnp.where(has, mu_e, nan), jnp.where(has, sigma_e, nan)
    )


def tracking_metrics(t, e, window=None) -> TrackingMetrics:
    """Trajectory-tracking indices of the paper's Table IV, per joint.

    Args:
      t: sample times, shape ``(N,)`` [s].
      e: tracking error ``q^N - q``, shape ``(N,)`` or ``(N, n)`` [rad].
      window: ``(t0, t1)`` [s] or ``None`` (all samples). Samples with ``t0 <= t <= t1`` are
        used (both inclusive; either bound may be ``None`` for "unbounded"). The paper uses
        ``(10, 45)`` (:data:`PAPER_TRACKING_WINDOW`). Selection is by a mask, so ``t`` and the
        bounds may be traced; under ``jax.jit`` pass ``window`` as a static argument, a
        closure constant (a tuple of floats is hashable) or a traced pair.

    Returns:
      ``TrackingMetrics(e_max, mu_e, sigma_e)``, each of shape ``e.shape[1:]`` [rad]:
      ``e_max = max|e|``, ``mu_e = mean|e|``, ``sigma_e = sqrt(mean((|e| - mu_e)^2))`` (the
      population standard deviation of ``|e|``, divisor = number of samples in the window).
      Samples outside the window never contribute, even if they are NaN (e.g. the NaN rows of
      a run that stopped); a NaN inside the window propagates. An empty window gives NaN.

    Differentiable in ``e`` (sub-gradients of max/abs; ``sigma_e`` has a zero gradient, not
    NaN, where it is exactly 0).
    """
    t = jnp.asarray(t)
    e = _as_float(e)
    if t.ndim != 1 or e.shape[:1] != t.shape:
        raise ValueError(f"expected t (N,) and e (N, ...); got {t.shape} and {e.shape}")
    lo, hi = _window_bounds(window)
    return _tracking_core(t, e, lo, hi)


# --------------------------------------------------------------------------------------------
# set point (Table III)


def segment_bounds(q_nom, atol: float = 0.0) -> np.ndarray:
    """Start indices of the constant segments of a piecewise-constant reference (numpy-side).

    A new segment starts at sample ``i > 0`` when ``|q_nom[i] - q_nom[i-1]| > atol``.
    Returns an int array ``[0, i_1, ..., i_{K-1}]`` of length K. ``q_nom`` must be concrete
    (not a tracer) and finite.
    """
    try:
        qn = np.asarray(q_nom, dtype=np.float64)
    except jax.errors.TracerArrayConversionError as exc:  # pragma: no cover - message only
        raise TypeError(
            "q_nom must be concrete (numpy or a non-traced array): segment detection is done "
            "with numpy. Close over it instead of passing it as a jit argument."
        ) from exc
    if qn.ndim != 1 or qn.size == 0:
        raise ValueError(f"q_nom must have shape (N,) with N >= 1; got {qn.shape}")
    if not np.all(np.isfinite(qn)):
        raise ValueError("q_nom must be finite")
    jumps = np.nonzero(np.abs(np.diff(qn)) > atol)[0] + 1
    return np.concatenate([[0], jumps]).astype(np.int64)


@partial(jax.jit, static_argnames=("num_segments",))
def _setpoint_core(
    t, q, prev, use_q0, seg, starts, ends, levels, tail, m_tail, band, *, num_segments
):
    # prev: level before the first sample, replaced by q[0] where use_q0 (traced bool, so
    # both cases share one compilation).
    # seg (N,) segment id of each sample; starts/ends/levels/m_tail (K,); tail (N,) bool.
    k = num_segments
    prev = jnp.where(use_q0, q[0], prev.astype(q.dtype))
    levels = levels.astype(q.dtype)
    prev_levels = jnp.concatenate([jnp.reshape(prev, (1,)).astype(q.dtype), levels[:-1]])
    delta = levels - prev_levels
    absd = jnp.abs(delta)
    nz = absd > 0
    lvl = levels[seg]
    dev = q - lvl
    smax = partial(jax.ops.segment_max, segment_ids=seg, num_segments=k, indices_are_sorted=True)
    ssum = partial(jax.ops.segment_sum, segment_ids=seg, num_segments=k, indices_are_sorted=True)
    # overshoot
    peak = smax(dev * jnp.sign(delta)[seg])
    overshoot = jnp.where(nz, 100.0 * jnp.maximum(peak, 0.0) / jnp.where(nz, absd, 1.0), jnp.nan)
    # settling: first sample after the last one outside the band (NaN counts as outside)
    outside = ~(jnp.abs(dev) <= band)
    idx = jnp.arange(q.shape[0])
    j = jnp.maximum(smax(jnp.where(outside, idx, -1)) + 1, starts)
    t_j = t[jnp.minimum(j, q.shape[0] - 1)]
    t_s = jax.lax.stop_gradient(jnp.where(j < ends, t_j - t[starts], jnp.inf))
    # steady-state error over each segment's last m samples
    e_ss = ssum(jnp.where(tail, -dev, 0.0)) / m_tail.astype(q.dtype)
    return SetpointMetrics(t_s, overshoot, e_ss, t[starts], delta)


def setpoint_metrics(
    t,
    q,
    q_nom,
    band: float = PAPER_SETPOINT_BAND,
    ss_fraction: float = 0.1,
    *,
    first_level=None,
    jump_atol: float = 0.0,
) -> SetpointMetrics:
    """Set-point (step) response indices of the paper's Table III, one entry per segment.

    Args:
      t: sample times, shape ``(N,)`` [s].
      q: position of one joint, shape ``(N,)`` [rad] (an ``(N, 1)`` array is accepted).
      q_nom: piecewise-constant reference, shape ``(N,)`` [rad]; segments are found with
        :func:`segment_bounds` (numpy-side, so ``q_nom`` must be concrete; ``t`` and ``q`` may
        be traced: the function jits with ``q_nom`` closed over, ``band``/``ss_fraction``
        being Python floats).
      band: settling band [rad] (0.05 in the paper).
      ss_fraction: fraction (0, 1] of each segment's samples, at its end, averaged for e_ss:
        ``m = max(1, ceil(ss_fraction * L))`` samples of a segment of ``L`` samples.
      first_level: the level before the first sample, used for the first step size. Default
        ``None`` = ``q[0]`` (the plant starts at rest where it is, so the first step is
        ``q_nom[0] - q[0]``; if that is exactly 0 the first segment is a "hold", not a step,
        and its overshoot is NaN — it is still reported, so K is fixed by ``q_nom`` alone).
      jump_atol: tolerance of the jump detection.

    Definitions, for segment k covering samples ``s_k .. s_{k+1}-1`` at level ``L_k`` with
    step ``D_k = L_k - L_{k-1}``:

    * ``overshoot_pct = 100 * max(0, max_seg((q - L_k) * sign(D_k))) / |D_k|`` (NaN if D_k = 0);
    * ``t_s = t[j] - t[s_k]`` with j the first sample of the segment after which
      ``|q - L_k| <= band`` (inclusive) holds for every remaining sample of the segment; 0 if it
      is in the band throughout; ``inf`` if it is outside the band at the segment's last
      sample (never settles; a NaN sample counts as outside). Resolution: one sample;
    * ``e_ss = mean(L_k - q)`` over the segment's last m samples;
    * ``step_time = t[s_k]``, ``step_size = D_k``.

    Returns:
      ``SetpointMetrics`` of ``(K,)`` arrays. ``overshoot_pct`` and ``e_ss`` are
      differentiable in ``q``; ``t_s`` has zero gradient.
    """
    if not band > 0:
        raise ValueError("band must be > 0")
    if not 0.0 < ss_fraction <= 1.0:
        raise ValueError("ss_fraction must be in (0, 1]")
    starts = segment_bounds(q_nom, atol=jump_atol)
    qn = np.asarray(q_nom, dtype=np.float64)
    t = jnp.asarray(t)
    q = _as_float(q)
    if q.ndim == 2 and q.shape[1] == 1:
        q = q[:, 0]
    if t.shape != qn.shape or q.shape != qn.shape:
        raise ValueError(
            f"expected t, q, q_nom of shape (N,); got {t.shape}, {q.shape}, {qn.shape}"
        )
    use_q0 = first_level is None
    prev = jnp.asarray(0.0 if use_q0 else first_level, dtype=q.dtype)
    n, k = qn.shape[0], starts.shape[0]
    ends = np.append(starts[1:], n)
    lengths = ends - starts
    m_tail = np.maximum(1, np.ceil(ss_fraction * lengths - 1e-9)).astype(np.int64)
    seg = np.repeat(np.arange(k), lengths)
    tail = np.arange(n) >= np.repeat(ends - m_tail, lengths)
    return _setpoint_core(
        t,
        q,
        prev,
        use_q0,
        seg,
        starts,
        ends,
        qn[starts],
        tail,
        m_tail,
        float(band),
        num_segments=k,
    )


# --------------------------------------------------------------------------------------------
# effort, chattering, deformation angle


@jax.jit
def _effort_core(Q, w):
    q2 = Q * Q
    if w is None:
        ms = jnp.mean(q2, axis=0)
    else:
        w = _bcast_mask(w.astype(q2.dtype), Q.ndim)
        ms = jnp.sum(q2 * w, axis=0) / jnp.sum(w, axis=0)
    return safe_sqrt(ms)


def control_effort(Q, dt=None) -> jax.Array:
    """Per-joint RMS of the control signal.

    Args:
      Q: control force/torque (or PWM duty), shape ``(N,)`` or ``(N, n)`` [N·m, N or duty].
      dt: ``None`` or a scalar (uniform sampling: the plain RMS ``sqrt(mean(Q^2))``, which is
        the time RMS ``sqrt(∫Q² dt / T)`` of the zero-order-held signal), or an ``(N,)`` array
        of the durations each sample is held [s], giving the time-weighted RMS
        ``sqrt(sum(Q_i^2 dt_i) / sum(dt_i))`` (non-uniform sampling).

    Returns: shape ``Q.shape[1:]``, in Q's units. Differentiable (zero gradient at RMS 0).
    """
    Q = _as_float(Q)
    w = None
    if dt is not None and jnp.ndim(dt) != 0:
        w = jnp.asarray(dt)
        if w.shape != Q.shape[:1]:
            raise ValueError("dt must be a scalar or have shape (N,)")
    return _effort_core(Q, w)


@jax.jit
def _tv_core(Q):
    return jnp.sum(jnp.abs(jnp.diff(Q, axis=0)), axis=0)


def oscillation_share(Q, dt, f_cut=OSCILLATION_HZ, where=None) -> jax.Array:
    """The share of the control signal's power above ``f_cut``, per joint, in [0, 1].

    Q's mean over the samples kept is removed, a Hann taper applied over them (so the edges
    of a window leak no power upwards) and the rest set to 0; the share is
    ``Σ_{f > f_cut} |Q̂(f)|² / Σ_{f > 0} |Q̂(f)|²`` of the real FFT. A loop that tracks a slow
    reference puts its control power at the reference's frequencies (a share near 0); a limit
    cycle or chattering puts it above (the 12-Hz full-scale PWM cycle of an over-rotated rig
    loop: a share of 0.3). Differentiable (``jnp.fft``), so it is also a tuning term.

    Args:
      Q: shape ``(N,)`` or ``(N, n)`` [any units].
      dt: sample time [s].
      f_cut: the frequency [Hz] above which power counts as oscillation (> 0).
      where: optional ``(N,)`` bool, the samples to use (a window); default all.

    Returns: shape ``Q.shape[1:]``; NaN when no power is left (a constant signal).
    """
    Q = _as_float(Q)
    one = Q.ndim == 1
    Q = Q[:, None] if one else Q
    keep = jnp.ones(Q.shape[0], bool) if where is None else jnp.asarray(where, bool)
    k = keep[:, None]
    count = jnp.maximum(jnp.sum(keep), 1)
    mean = jnp.sum(jnp.where(k, Q, 0.0), axis=0) / count
    idx = jnp.cumsum(keep) - 1  # a sample's place in the kept run (a window is contiguous)
    taper = jnp.sin(jnp.pi * idx / jnp.maximum(count - 1, 1)) ** 2
    x = jnp.where(k, (Q - mean) * taper[:, None], 0.0)
    power = jnp.abs(jnp.fft.rfft(x, axis=0)) ** 2
    f = jnp.fft.rfftfreq(Q.shape[0], dt)[:, None]
    total = jnp.sum(jnp.where(f > 0, power, 0.0), axis=0)
    high = jnp.sum(jnp.where(f > f_cut, power, 0.0), axis=0)
    share = jnp.where(total > 0, high / jnp.where(total > 0, total, 1.0), jnp.nan)
    return share[0] if one else share


def chattering(Q, dt=None) -> jax.Array:
    """Per-joint total variation ``sum_i |Q_{i+1} - Q_i|`` of the control signal.

    Args:
      Q: shape ``(N,)`` or ``(N, n)``.
      dt: ``None`` -> total variation [Q units]; a scalar sample time [s] -> total variation
        per second ``TV / ((N - 1) dt)`` [Q units / s] (comparable across run lengths).

    Returns: shape ``Q.shape[1:]``. ``N < 2`` gives 0 (NaN per second).
    """
    Q = _as_float(Q)
    tv = _tv_core(Q)
    if dt is None:
        return tv
    return tv / ((Q.shape[0] - 1) * jnp.asarray(dt, dtype=tv.dtype))


@jax.jit
def _angle_core(angle):
    a = jnp.abs(angle)
    return RotationStats(jnp.max(a, axis=0), jnp.mean(a, axis=0))


def rotation_angle_stats(angle) -> RotationStats:
    """``max |angle|`` and ``mean |angle|`` over time of the abstract rotation angle
    ``lambda_a * phi`` [rad], shape ``(N,)`` or ``(N, ...)`` -> trailing shape. NaN propagates."""
    return _angle_core(_as_float(angle))


# --------------------------------------------------------------------------------------------
# smooth surrogates (for gradient-based tuning)


@partial(jax.jit, static_argnames=("axis",))
def _smooth_max_core(x, temp, where, *, axis):
    z = x / temp
    if where is not None:
        where = jnp.broadcast_to(where, z.shape)
        z = jnp.where(where, z, -jnp.inf)
    m = jax.lax.stop_gradient(jnp.max(z, axis=axis, keepdims=True))
    m = jnp.where(jnp.isfinite(m), m, 0.0)
    ex = jnp.exp(z - m)
    if where is not None:
        ex = jnp.where(where, ex, 0.0)
    s = jnp.sum(ex, axis=axis, keepdims=True)
    return jnp.squeeze(temp * (jnp.log(s) + m), axis=axis)


def smooth_max(x, temperature, axis: int = 0, where=None) -> jax.Array:
    """Log-sum-exp soft maximum ``T * log(sum(exp(x / T)))`` along ``axis`` (default 0, time).

    Bounds: ``max(x) <= smooth_max <= max(x) + T * log(N)`` (N = samples counted); it tends to
    ``max(x)`` as ``T -> 0+``. Its gradient is the softmax weights (finite, summing to 1).
    Evaluated stably by shifting by the (gradient-stopped) maximum. ``temperature`` (> 0, in
    x's units) may be traced and differentiated. ``where`` is an optional boolean mask
    broadcastable to ``x``: masked-out entries are ignored (all masked out -> ``-inf``).
    """
    if isinstance(temperature, (int, float)) and not temperature > 0:
        raise ValueError("temperature must be > 0")
    x = _as_float(x)
    temp = jnp.asarray(temperature, dtype=x.dtype)
    if where is not None:
        where = jnp.asarray(where, dtype=bool)
    return _smooth_max_core(x, temp, where, axis=axis % max(x.ndim, 1))


def soft_overshoot(t, q, level, delta, temperature, window=None) -> jax.Array:
    """Smooth surrogate of the percent overshoot of one step, for gradient-based tuning.

    ``100 * T * log(1 + sum_i exp(x_i / T)) / |delta|`` with ``x = (q - level) * sign(delta)``,
    i.e. :func:`smooth_max` over the samples *and a zero*: a smooth upper bound of the exact
    ``100 * max(0, max x) / |delta|``, exceeding it by at most
    ``100 * T * log(N + 1) / |delta|`` percent, equal in the limit ``T -> 0+``.

    Args:
      t: ``(N,)`` [s]; with ``window=(t0, t1)`` only samples ``t0 <= t <= t1`` count (e.g. one
        segment of a set-point run). ``None`` = all.
      q: ``(N,)`` or ``(N, n)`` [rad]; level, delta: scalars or trailing-shaped [rad]
        (``delta`` must be non-zero); temperature: > 0 [rad].

    Returns: trailing shape of ``q`` [%].
    """
    if isinstance(temperature, (int, float)) and not temperature > 0:
        raise ValueError("temperature must be > 0")
    t = jnp.asarray(t)
    q = _as_float(q)
    lo, hi = _window_bounds(window)
    return _soft_overshoot_core(t, q, level, delta, jnp.asarray(temperature, q.dtype), lo, hi)


@jax.jit
def _soft_overshoot_core(t, q, level, delta, temp, lo, hi):
    x = (q - level) * jnp.sign(delta)
    mask = _bcast_mask((t >= lo) & (t <= hi), q.ndim)
    xz = jnp.concatenate([jnp.zeros((1,) + x.shape[1:], dtype=x.dtype), x], axis=0)
    mz = jnp.concatenate([jnp.ones((1,) + mask.shape[1:], dtype=bool), mask], axis=0)
    return 100.0 * _smooth_max_core(xz, temp, mz, axis=0) / jnp.abs(delta)


# --------------------------------------------------------------------------------------------
# text table for the CLI


def _fmt_cell(v: Any, floatfmt: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        arr = np.asarray(v)
    except Exception:  # pragma: no cover - exotic objects
        return str(v)
    if arr.ndim == 0 and np.issubdtype(arr.dtype, np.number):
        if np.issubdtype(arr.dtype, np.integer):
            return str(int(arr))
        return format(float(arr), floatfmt)
    return str(v)


def format_table(
    rows: Mapping[str, Mapping[str, Any]], floatfmt: str = ".4g", name_header: str = ""
) -> str:
    """Render ``{row name: {column: value}}`` as an aligned plain-text table.

    Columns are the union of the rows' keys in first-seen order; a missing cell (or ``None``)
    shows ``-``. Floats (and 0-d numpy/JAX arrays) use ``format(v, floatfmt)`` (``inf``/``nan``
    as such), ints are printed exactly, strings as is. Row names are left-aligned, cells
    right-aligned, columns separated by two spaces, and a dashed rule follows the header.
    No trailing newline; an empty ``rows`` gives ``""``.
    """
    if not rows:
        return ""
    cols: list[str] = []
    for r in rows.values():
        for c in r:
            if c not in cols:
                cols.append(str(c) if not isinstance(c, str) else c)
    header = [name_header] + cols
    body = [
        [str(name)] + [_fmt_cell(r.get(c), floatfmt) if c in r else "-" for c in cols]
        for name, r in rows.items()
    ]
    widths = [max(len(row[j]) for row in [header] + body) for j in range(len(header))]

    def line(cells: list[str]) -> str:
        parts = [cells[0].ljust(widths[0])] + [
            cells[j].rjust(widths[j]) for j in range(1, len(cells))
        ]
        return "  ".join(parts).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule] + [line(b) for b in body])
