"""Cost terms of one closed-loop run, each a differentiable scalar, and the exact metrics.

Every term maps one (unbatched) :class:`fpic_jax.Trajectory` to a scalar; reductions run over
time (inside the window) and joints. Tracking terms use ``e`` [rad]; effort terms ``Q`` (N·m or
PWM duty). Set-point terms use the static segments of the reference (start index, end index,
level, step size), found once from the concrete reference.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj


class TermOptions(NamedTuple):
    """Knobs of the smooth surrogates.

    Attributes:
        emax_rel_temp: temperature of the smooth e_max, relative to the (gradient-stopped)
            true max |e| (scale-free).
        overshoot_temp: temperature of the soft overshoot [rad].
        overshoot_limit: the constraint "overshoot ≤ limit" [%] of ``overshoot_excess``.
        band: settling band [rad] (Table III: 0.05).
        band_width: sigmoid width of the smooth time-outside-band [rad].
        u_limit: actuator limit of the saturation penalty (PWM 255 on the rig) [Q units].
        rise_limit: the constraint of the ``*_rise`` terms, "term ≤ rise_limit × its value at
            the start" (relative; 0.9 leaves a margin for horizons longer than the tuning one).
        oscillation_hz: where the ``oscillation`` terms' band starts [Hz]
            (:data:`fpic_jax.OSCILLATION_HZ`).
        oscillation_limit: the constraint "oscillation share ≤ limit" of
            ``oscillation_excess`` (absolute, a share of Q's power in [0, 1]).
    """

    emax_rel_temp: float = 0.02
    overshoot_temp: float = 2e-4
    overshoot_limit: float = 0.5
    band: float = fj.PAPER_SETPOINT_BAND
    band_width: float = 0.005
    u_limit: float = 255.0
    rise_limit: float = 0.9
    oscillation_hz: float = fj.OSCILLATION_HZ
    oscillation_limit: float = 0.03


@dataclasses.dataclass(frozen=True, eq=False)
class TermContext:
    """Static context of a scenario set: time base, window mask and set-point segments."""

    dt: float
    t: np.ndarray  #: (N,) [s]
    mask: np.ndarray  #: (N,) bool, inside the window
    segments: tuple[tuple[int, int, float, float], ...]  #: (start, end, level, step) [rad]
    options: TermOptions
    #: Q* = the exact plant's inverse dynamics along the nominal trajectory, the force of
    #: perfect tracking [Q units]: (B, N, n) for the set; (N, n) inside one run's evaluation
    #: (:func:`run_view`).
    ideal: np.ndarray | None = None
    #: (t0, t1) [s] of the window (``mask``), either end None; None: the whole run.
    window: tuple | None = None
    #: (N,) the concrete reference of joint 0 of a set-point run (segments), else None.
    q_nom: np.ndarray | None = None


def run_view(ctx: TermContext, ideal) -> TermContext:
    """The context of one run of the set (its own Q*; may be traced, inside ``vmap``)."""
    return dataclasses.replace(ctx, ideal=ideal)


def _ideal_force(scenarios, t):
    """(B, N, n) Q* of every scenario (plants differ by load and mismatch draw)."""
    loop = scenarios.loop
    ref0 = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], scenarios.params.reference)
    q, qd, qdd = fj.sample(loop.reference, ref0, jnp.asarray(t))
    inv = jax.vmap(loop.plant.inverse, in_axes=(None, 0, 0, 0))
    return np.asarray(jax.jit(jax.vmap(inv, in_axes=(0, None, None, None)))(
        scenarios.params.plant, q, qd, qdd))


def term_context(scenarios, options: TermOptions | None = None) -> TermContext:
    """Build the context of a :class:`ScenarioSet` (segments only for set-point runs)."""
    options = TermOptions() if options is None else options
    loop = scenarios.loop
    t = np.arange(loop.n_steps) * loop.dt
    w = scenarios.window
    lo = -np.inf if w is None or w[0] is None else w[0]
    hi = np.inf if w is None or w[1] is None else w[1]
    mask = (t >= lo) & (t <= hi)
    if not mask.any():
        raise ValueError(f"window {w} holds no sample of the {t[-1] + loop.dt:g} s run")
    segments, q_nom = (), None
    if scenarios.experiment == "setpoints":
        ref0 = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], scenarios.params.reference)
        q_nom = np.asarray(jax.vmap(lambda s: loop.reference.position(ref0, s))(jnp.asarray(t)))
        q_nom = q_nom[:, 0]
        starts = fj.segment_bounds(q_nom)
        ends = np.append(starts[1:], len(t))
        q0 = float(np.asarray(scenarios.params.q0).reshape(scenarios.size, -1)[0, 0])
        prev = np.concatenate([[q0], q_nom[starts[:-1]]])
        segments = tuple(
            (int(s), int(e), float(q_nom[s]), float(q_nom[s] - p))
            for s, e, p in zip(starts, ends, prev, strict=True)
            if q_nom[s] != p
        )
    return TermContext(loop.dt, t, mask, segments, options, _ideal_force(scenarios, t),
                       None if w is None else tuple(w), q_nom)


def _m(ctx, e):
    return jnp.reshape(jnp.asarray(ctx.mask), (-1,) + (1,) * (e.ndim - 1))


def _masked_abs(ctx, e):
    return jnp.where(_m(ctx, e), jnp.abs(jnp.where(_m(ctx, e), e, 0.0)), 0.0)


def iae(tr, ctx):
    """∫|e| dt over the window, summed over joints [rad·s]."""
    return jnp.sum(_masked_abs(ctx, tr.e)) * ctx.dt


def ise(tr, ctx):
    """∫e² dt over the window [rad²·s]."""
    return jnp.sum(_masked_abs(ctx, tr.e) ** 2) * ctx.dt


def itae(tr, ctx):
    """∫(t − t0)|e| dt over the window, t0 its start [rad·s²]."""
    t0 = ctx.t[ctx.mask][0]
    w = jnp.asarray(np.where(ctx.mask, ctx.t - t0, 0.0))
    return jnp.sum(w[:, None] * _masked_abs(ctx, tr.e)) * ctx.dt


def mu_e(tr, ctx):
    """mean |e| over the window and joints (Table IV μ_e) [rad]."""
    return jnp.sum(_masked_abs(ctx, tr.e)) / (ctx.mask.sum() * tr.e.shape[-1])


def e_max(tr, ctx):
    """Smooth max of |e| over the window: log-sum-exp at temperature rel·max|e| [rad]."""
    a = _masked_abs(ctx, tr.e)
    temp = ctx.options.emax_rel_temp * jnp.max(a) + 1e-300  # scale-free; AD sees it too
    where = jnp.broadcast_to(_m(ctx, tr.e), a.shape)
    return fj.smooth_max(jnp.ravel(a), temp, where=jnp.ravel(where))


def effort(tr, ctx):
    """RMS of Q over the window (all joints) [Q units]."""
    q = jnp.where(_m(ctx, tr.Q), tr.Q, 0.0)
    return jnp.sqrt(jnp.sum(q * q) / (ctx.mask.sum() * tr.Q.shape[-1]) + 1e-300)


def effort_excess(tr, ctx):
    """RMS of Q − Q* over the window [Q units]: the effort beyond the force of perfect tracking
    (Q* from the exact plant along the nominal trajectory). RMS Q itself is set by the
    trajectory and gravity; this is the part the gains decide."""
    d = jnp.where(_m(ctx, tr.Q), tr.Q - ctx.ideal, 0.0)
    return jnp.sqrt(jnp.sum(d * d) / (ctx.mask.sum() * tr.Q.shape[-1]) + 1e-300)


def smooth_variation(tr, ctx):
    """The ``chattering`` term: the total variation of Q per second over the window, summed
    over joints, each |ΔQ| smoothed at 1e-6 so that it is differentiable at 0 [Q units / s]
    (:func:`fpic_jax.chattering` is the exact per-joint figure)."""
    pairs = ctx.mask[1:] & ctx.mask[:-1]
    m = jnp.asarray(pairs)[:, None]
    d = jnp.where(m, jnp.diff(jnp.where(_m(ctx, tr.Q), tr.Q, 0.0), axis=0), 0.0)
    tv = jnp.sum(jnp.where(m, jnp.sqrt(d * d + 1e-12), 0.0))
    return tv / (max(int(pairs.sum()), 1) * ctx.dt)


def oscillation(tr, ctx):
    """The largest share over joints of Q's power above ``oscillation_hz`` in the window, in
    [0, 1] (:func:`fpic_jax.oscillation_share`): a limit cycle or chattering."""
    share = fj.oscillation_share(tr.Q, ctx.dt, ctx.options.oscillation_hz,
                                 jnp.asarray(ctx.mask))
    return jnp.max(jnp.nan_to_num(share, nan=0.0))


def oscillation_excess(tr, ctx):
    """Penalty relu(oscillation − oscillation_limit)²: "no limit cycle", absolute (a start
    that limit-cycles does not excuse the tuned set, as a relative ``*_rise`` would)."""
    return jax.nn.relu(oscillation(tr, ctx) - ctx.options.oscillation_limit) ** 2


def saturation(tr, ctx):
    """mean of relu(|Q| − u_limit)² over the window [Q units²] (a penalty)."""
    q = jnp.where(_m(ctx, tr.Q), tr.Q, 0.0)
    return jnp.mean(jax.nn.relu(jnp.abs(q) - ctx.options.u_limit) ** 2)


def _need_segments(ctx, name):
    if not ctx.segments:
        raise ValueError(f"term {name!r} needs a set-point scenario (experiment='setpoints')")


def _soft_overshoots(tr, ctx):
    q = tr.q[:, 0]
    out = []
    for s, e, level, delta in ctx.segments:
        x = (q[s:e] - level) * np.sign(delta)
        xz = jnp.concatenate([jnp.zeros((1,), x.dtype), x])
        sm = fj.smooth_max(xz, ctx.options.overshoot_temp)
        out.append(100.0 * sm / abs(delta))
    return jnp.stack(out)


def overshoot(tr, ctx):
    """Largest soft overshoot over the set-points (smooth upper bound of Table III σ%) [%]."""
    _need_segments(ctx, "overshoot")
    return jnp.max(_soft_overshoots(tr, ctx))


def overshoot_excess(tr, ctx):
    """Penalty Σ relu(soft overshoot − limit)² over set-points [%²]: "overshoot ≤ limit"."""
    _need_segments(ctx, "overshoot_excess")
    return jnp.sum(jax.nn.relu(_soft_overshoots(tr, ctx) - ctx.options.overshoot_limit) ** 2)


def settle(tr, ctx):
    """Smooth settling proxy: max over set-points of ∫σ((|q − L| − band)/width) dt [s]."""
    _need_segments(ctx, "settle")
    q = tr.q[:, 0]
    o = ctx.options
    vals = [
        jnp.sum(jax.nn.sigmoid((jnp.abs(q[s:e] - level) - o.band) / o.band_width)) * ctx.dt
        for s, e, level, _ in ctx.segments
    ]
    return jnp.max(jnp.stack(vals))


TERMS: dict[str, Callable] = {
    "iae": iae,
    "ise": ise,
    "itae": itae,
    "mu_e": mu_e,
    "e_max": e_max,
    "effort": effort,
    "effort_excess": effort_excess,
    "chattering": smooth_variation,
    "saturation": saturation,
    "oscillation": oscillation,
    "oscillation_excess": oscillation_excess,
    "overshoot": overshoot,
    "overshoot_excess": overshoot_excess,
    "settle": settle,
    "chattering_rise": smooth_variation,
    "effort_rise": effort,
    "overshoot_rise": overshoot,
}
#: Terms of a set-point run (they read the reference's segments).
SETPOINT_TERMS = ("overshoot", "overshoot_excess", "overshoot_rise", "settle")
#: Penalty terms: zero when satisfied, so never normalised by their initial value.
PENALTIES = ("saturation", "overshoot_excess", "oscillation_excess")
#: Relative constraints: ``relu(x / x₀ − rise_limit)²`` of the named term's value x against its
#: value x₀ at the start ("the motor must not work harder than with the starting gains").
#: Computed from the raw term and its normalisation scale, zero when satisfied.
RISES = ("chattering_rise", "effort_rise", "overshoot_rise")


def rise(x, x0, limit):
    """``relu(x / x₀ − limit)²``: the penalty of a relative constraint ``x ≤ limit·x₀``."""
    return jax.nn.relu(x / x0 - limit) ** 2


def _flat_masked(ctx, x):
    return jnp.ravel(jnp.where(_m(ctx, x), x, 0.0))


def _itae_weighted(tr, ctx):
    t0 = ctx.t[ctx.mask][0]
    w = np.sqrt(np.where(ctx.mask, ctx.t - t0, 0.0))
    return jnp.ravel(jnp.asarray(w)[:, None] * jnp.where(_m(ctx, tr.e), tr.e, 0.0))


def _chatter_samples(tr, ctx):
    pairs = jnp.asarray(ctx.mask[1:] & ctx.mask[:-1])[:, None]
    return jnp.ravel(jnp.where(pairs, jnp.diff(jnp.where(_m(ctx, tr.Q), tr.Q, 0.0), axis=0),
                               0.0))


def _root(term):
    return lambda tr, ctx: jnp.sqrt(jnp.maximum(term(tr, ctx), 0.0) + 1e-30)[None]


#: Least-squares forms of the terms, ``(trajectory, ctx) -> r (m,)``: each ``½‖r‖²`` grows
#: with its term and is smooth where the term is. Tracking terms keep every sample of the
#: window (e, √(t−t0)·e; e² for e_max, a peak-weighted L4 proxy), effort terms every Q (Q − Q*,
#: ΔQ, relu(|Q| − u_limit)); the set-point terms their root. Normalised per scenario at the start
#: (:meth:`Objective.with_residual_scales`).
RESIDUALS: dict[str, Callable] = {
    "iae": lambda tr, ctx: _flat_masked(ctx, tr.e),
    "ise": lambda tr, ctx: _flat_masked(ctx, tr.e),
    "itae": _itae_weighted,
    "mu_e": lambda tr, ctx: _flat_masked(ctx, tr.e),
    "e_max": lambda tr, ctx: _flat_masked(ctx, tr.e) ** 2,
    "effort": lambda tr, ctx: _flat_masked(ctx, tr.Q),
    "effort_excess": lambda tr, ctx: _flat_masked(ctx, tr.Q - ctx.ideal),
    "chattering": _chatter_samples,
    "saturation": lambda tr, ctx: _flat_masked(
        ctx, jax.nn.relu(jnp.abs(tr.Q) - ctx.options.u_limit)),
    "oscillation": _root(oscillation),
    "oscillation_excess": _root(oscillation_excess),
    "overshoot": _root(overshoot),
    "overshoot_excess": _root(overshoot_excess),
    "settle": _root(settle),
    # relative constraints: the raw scalar; Objective.residuals applies relu(x/x0 - limit)
    "chattering_rise": lambda tr, ctx: smooth_variation(tr, ctx)[None],
    "effort_rise": lambda tr, ctx: effort(tr, ctx)[None],
    "overshoot_rise": lambda tr, ctx: overshoot(tr, ctx)[None],
}


def _window(ctx):
    """The window of ``ctx``: its own, or the span of its mask (a context made by hand)."""
    if ctx.window is not None or ctx.mask.all():
        return ctx.window
    inside = ctx.t[ctx.mask]
    return (float(inside[0]), float(inside[-1]))


def _reference(ctx) -> np.ndarray | None:
    """The (N,) set-point reference of ``ctx``: its own, or rebuilt from its segments (a
    context made by hand): each segment at its level, the samples before at the level before."""
    if ctx.q_nom is not None or not ctx.segments:
        return ctx.q_nom
    s0, _, level0, step0 = ctx.segments[0]
    q_nom = np.full(len(ctx.t), level0 - step0)
    for s, _, level, _ in ctx.segments:
        q_nom[s:] = level
    return q_nom


def true_metrics(tr, ctx) -> dict[str, jax.Array]:
    """Exact (non-smooth) metrics of one run: :meth:`fpic_jax.RunMetrics.pooled` of
    :func:`fpic_jax.run_metrics` over the window (Table IV pooled over joints, effort,
    chattering; for set-point runs Table III's worst overshoot [%] of the true position
    ``overshoot_pct`` and of the measured one ``overshoot_meas_pct`` (the encoder's reading on
    the rig, as the paper measured it), settling time [s] (inf if never) and |e_ss| [rad]), plus
    ``rms_Q_excess`` (RMS of Q − Q*) inside one run's evaluation."""
    m = fj.run_metrics(tr, ctx.dt, _window(ctx), setpoints=bool(ctx.segments),
                       q_nom=_reference(ctx), band=ctx.options.band)
    out = m.pooled()
    if ctx.ideal is not None and np.ndim(ctx.ideal) == 2:
        out["rms_Q_excess"] = effort_excess(tr, ctx)
    return out
