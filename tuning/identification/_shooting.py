"""Multiple shooting: the logs cut into segments, the segment simulation, and the compiled
residuals and structured Jacobian of one problem (:class:`_Problem`; the Levenberg–Marquardt
loop on them is :func:`tuning.minimise` with :class:`tuning.LevenbergMarquardt`, see ``_fit``).

Each log is cut into segments of ``segment`` seconds; every segment's initial state ``(q, q̇)``
is an unknown, started from a local quadratic fit of the encoder, and the plant is simulated
from it driven by the logged input (``u[i]`` held over a period, :func:`fpic_jax.integrate` with
the log's period and ``plant_dt`` sub-steps). Residuals: simulated minus measured position over
the measurement's standard deviation. The unknowns ``u = (θ, X)``: ``θ`` (k,) maps to ``log p``
inside the log bounds by :func:`tuning._bijection.logsigmoid` (``bounded=True``: the fit's), or
is ``log p`` itself (``bounded=False``: :func:`tuning.identification.residual_problem`'s, whose
solver keeps the bounds); ``X`` the segment states, log by log, ``(S, 2n)`` each.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj
from fpic_jax import ExperimentLog

from .._bijection import logit_np, logsigmoid, sigmoid_grad_np, sigmoid_np
from ._specs import PlantSpec, _get, _replace


class _LogData(NamedTuple):
    """One log cut into ``S`` segments padded to ``L`` rows: inputs ``u`` (S, L, n), measured
    ``y`` (S, L, n), ``mask`` (S, L, 1), start states ``x0`` (S, 2n), ``sigma`` [rad],
    ``starts`` (S,) and ``lengths`` (S,) in rows, ``substeps``."""

    u: np.ndarray
    y: np.ndarray
    mask: np.ndarray
    x0: np.ndarray
    sigma: float
    starts: np.ndarray
    lengths: np.ndarray
    substeps: int


def device_array(x):
    """``x`` as a float64 JAX array: a traced or JAX array as it is, a host one by
    ``jax.device_put`` (``jnp.asarray`` would compile a copy for every new shape)."""
    if isinstance(x, jax.Array | jax.core.Tracer):
        return x
    return jax.device_put(np.asarray(x, np.float64))


def _local_state(t: np.ndarray, q: np.ndarray, window: int) -> np.ndarray:
    """``(q, q̇)`` (2n,) at ``t[0]`` from a quadratic least-squares fit of the first ``window``
    rows of ``q`` (N, n)."""
    w = min(window, len(t))
    tau = t[:w] - t[0]
    A = np.stack([np.ones(w), tau, tau * tau], axis=1) if w >= 3 else np.stack(
        [np.ones(w), tau], axis=1)
    coef, *_ = np.linalg.lstsq(A, q[:w], rcond=None)
    return np.concatenate([coef[0], coef[1] if len(coef) > 1 else np.zeros(q.shape[1])])


def _n_hidden(plant) -> int:
    """The plant's hidden-state coordinates identification estimates per segment."""
    return int(getattr(plant, "n_hidden", 0) or 0)


def _substeps(dt: float, plant_dt: float | None) -> int:
    return 1 if not plant_dt else max(1, int(round(dt / plant_dt)))


def _prepare(log: ExperimentLog, segment: float, plant_dt, noise, plant=None,
             params=None) -> _LogData:
    """``log`` cut into segments of about ``segment`` [s]; each segment's start state from the
    encoder's local fit, and, for a plant with hidden state (``plant.n_hidden`` > 0), its
    hidden coordinates from :func:`_carried_hidden` at ``params``."""
    N, n = log.q.shape
    L_target = max(10, int(round(segment / log.dt)))
    S = max(1, int(round(N / L_target)))
    edges = np.linspace(0, N, S + 1).round().astype(int)
    starts, lengths = edges[:-1], np.diff(edges)
    L = int(lengths.max())
    u = np.zeros((S, L, n))
    y = np.zeros((S, L, n))
    mask = np.zeros((S, L, 1))
    x0 = np.zeros((S, 2 * n))
    window = max(5, int(round(0.05 / log.dt)))
    for s, (a, m) in enumerate(zip(starts, lengths, strict=True)):
        u[s, :m], y[s, :m], mask[s, :m] = log.u[a:a + m], log.q[a:a + m], 1.0
        u[s, m:] = log.u[a + m - 1]
        x0[s] = _local_state(log.t[a:a + m], log.q[a:a + m], window)
    substeps = _substeps(log.dt, plant_dt)
    if plant is not None and _n_hidden(plant):
        x0 = np.concatenate([x0, _carried_hidden(plant, params, x0, u, lengths, log.dt,
                                                 substeps)], axis=1)
    if noise is not None:
        sigma = float(noise)
    elif log.quantum:
        sigma = float(log.quantum) / math.sqrt(12.0)
    else:
        sigma = 1e-3
    return _LogData(u, y, mask, x0, sigma, starts, lengths, substeps)


def _carried_hidden(plant, P, x0, u, lengths, dt: float, substeps: int) -> np.ndarray:
    """Start values of each segment's hidden coordinates ``(S, plant.n_hidden)``: the first
    segment's the plant's default (``init_internal`` without ``hidden``: the backlash plant's
    mesh centred), each later one's where the simulation of the segment before it, from its
    own start state, left them (``plant.hidden_of``). So a segment that starts at rest, or at
    a change of the input, starts on the flank its history pressed (the encoder alone cannot
    say which), and the fit refines it from there."""
    n = u.shape[-1]
    first = fj.plant_state(plant, P, device_array(x0[0, :n]), device_array(x0[0, n:]))
    X = np.concatenate([x0, np.zeros((x0.shape[0], _n_hidden(plant)))], axis=1)
    X[0, 2 * n:] = np.asarray(plant.hidden_of(P, first.q, first.internal))
    return _carry(plant, P, X, u, lengths, dt, substeps)[:, 2 * n:]


def _recarried(plant, P, Xs, data, dts) -> list[np.ndarray]:
    """The segment states ``Xs`` (per log ``(S, 2n + h)``) with each later segment's hidden
    coordinates replaced by where the simulation of the segment before it, from its own
    (fitted) state, leaves them: the hidden states consistent with the fitted trajectory."""
    return [_carry(plant, P, np.array(X, float), d.u, d.lengths, dt, d.substeps)
            for X, d, dt in zip(Xs, data, dts, strict=True)]


def _carry(plant, P, X, u, lengths, dt: float, substeps: int) -> np.ndarray:
    """``X`` (S, 2n + h) with rows 1.. of its hidden columns set, in order, to where segment
    ``s`` (from its row, under ``u[s]``, ``lengths[s]`` rows) leaves them (in place)."""
    run = _hidden_run_fn(plant, float(dt), int(substeps))
    n = u.shape[-1]
    for s in range(X.shape[0] - 1):
        trail = run(P, device_array(X[s]), device_array(u[s]))
        X[s + 1, 2 * n:] = np.asarray(trail[int(lengths[s]) - 1])
    return X


@functools.lru_cache(maxsize=16)
def _hidden_run_fn(plant, dt: float, substeps: int):
    """Compiled: the hidden coordinates ``(L, h)`` after each row of a segment from ``x0``
    ((2n,) or (2n + h,)) under ``u`` (L, n)."""

    def run(P, x0, u):
        s0 = _segment_start(plant, P, x0, u.shape[-1])

        def body(state, ui):
            new = fj.integrate(plant, P, state, ui, dt, substeps)
            return new, plant.hidden_of(P, new.q, new.internal)

        return jax.lax.scan(body, s0, u)[1]

    return jax.jit(run)


def _segment_start(plant, P, x0, n: int):
    """The plant's state at a segment's start ``x0``: (2n,) ``(q, q̇)``, the hidden state at
    its default, or (2n + h,) with the plant's ``h`` hidden coordinates."""
    hidden = x0[2 * n:] if x0.shape[0] > 2 * n else None
    return fj.plant_state(plant, P, x0[:n], x0[n:2 * n], hidden)


def _segment_sim(plant, P, x0, u, dt: float, substeps: int):
    """Positions and velocities ``(L, n)`` at the rows of one segment from ``x0`` (2n,) under
    the inputs ``u`` (L, n) (row ``i``: the state before ``u[i]`` is applied); ``x0`` (2n + h,)
    also sets the plant's ``h`` hidden coordinates (:func:`fpic_jax.plant_state`)."""
    def body(state, ui):
        new = fj.integrate(plant, P, state, ui, dt, substeps)
        return new, (state.q, state.qd)

    s0 = _segment_start(plant, P, x0, u.shape[-1])
    _, (q, qd) = jax.lax.scan(body, s0, u)
    return q, qd


def _build_params(kind, names: tuple, values):
    """A parameter pytree of ``kind`` (a NamedTuple class, or ``dict``) from ``values`` in
    ``names`` order."""
    items = {n: values[j] for j, n in enumerate(names)}
    return items if kind is dict else kind(**items)


@functools.lru_cache(maxsize=16)
def _kernels(plant, kind, names: tuple, fit_idx: tuple, statics: tuple, bounded: bool):
    """The compiled residuals and Jacobian of one problem structure (plant, parameter names,
    fitted indices, each log's ``(dt, substeps)``, whether ``θ`` is bounded); the data, bounds
    and held values are arguments, so identifications of the same structure and shapes share
    the compiles.

    Arguments of each: ``u`` (k + Σ 2n·S) the unknowns, ``base`` (all names) every parameter's
    value (the fitted ones replaced), ``lo``, ``hi`` (k,) the log bounds, ``data`` per log
    ``(u (S, L, n), y (S, L, n), mask (S, L, 1), sigma)``. The Levenberg–Marquardt updates
    call these two (:func:`tuning.solvers._lsq_problem.composed_lm`), as do the standard
    errors: each is traced and compiled once per structure.
    """
    k = len(fit_idx)
    idx = np.asarray(fit_idx, np.int32) if k else None  # a constant: no eager conversion

    def params(th, base, lo, hi):
        p = logsigmoid(th, lo, hi) if bounded else jnp.exp(th)
        return _build_params(kind, names, base.at[idx].set(p))

    hidden = _n_hidden(plant)

    def split(u, data):
        th, out, o = u[:k], [], k
        for d in data:
            S, _, n = d[0].shape
            r = 2 * n + hidden
            out.append(u[o:o + S * r].reshape(S, r))
            o += S * r
        return th, out

    def sim(P, x0, us, i):
        dt, sub = statics[i]
        return _segment_sim(plant, P, x0, us, dt, sub)

    def residuals(u, base, lo, hi, data):
        th, Xs = split(u, data)
        P = params(th, base, lo, hi)
        out = []
        for i, (us, y, mask, sigma) in enumerate(data):
            q, _ = jax.vmap(lambda x0, v, i=i: sim(P, x0, v, i))(Xs[i], us)
            out.append(((q - y) * mask / sigma).ravel())
        return jnp.concatenate(out)

    def jacobian(u, base, lo, hi, data):
        """``(m, k + Σ 2n·S)``: one forward-mode pass per segment with ``k + 2n`` tangents (the
        parameters and the segment's own state), so the state columns are block diagonal."""
        th, Xs = split(u, data)
        Jth, blocks = [], []
        for i, (us, _, mask, sigma) in enumerate(data):
            def f(t, x0, v, i=i):
                return sim(params(t, base, lo, hi), x0, v, i)[0]

            jt, jx = jax.vmap(jax.jacfwd(f, argnums=(0, 1)), in_axes=(None, 0, 0))(th, Xs[i], us)
            w = (mask / sigma)[..., None]
            S, L, n, r = jx.shape
            Jth.append((jt * w).reshape(S * L * n, k))
            blocks.append(jnp.einsum("slni,st->slnti", jx * w, jnp.eye(S)).reshape(S * L * n,
                                                                                  S * r))
        return jnp.concatenate([jnp.concatenate(Jth, axis=0),
                                jax.scipy.linalg.block_diag(*blocks)], axis=1)

    return jax.jit(residuals), jax.jit(jacobian)


class _Problem:
    """The least-squares problem of one fit: the fitted names, their bounds, the logs.
    ``bounded``: ``θ`` maps into the log bounds (the fit's), else ``θ = log p``."""

    def __init__(self, spec: PlantSpec, logs, data, fit, start, bounds, bounded: bool = True):
        self.spec, self.logs, self.data, self.fit = spec, logs, data, tuple(fit)
        self.bounded = bool(bounded)
        self.start = start
        self.k = len(fit)
        self.n = logs[0].n
        lo, hi = [], []
        for name in fit:
            b_lo, b_hi = bounds[name]
            lo.append(math.log(b_lo))
            hi.append(math.log(b_hi))
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.sizes = [d.x0.size for d in data]
        self.offsets = np.cumsum([self.k] + self.sizes)[:-1]
        # every parameter's value, traced in the residuals (held-parameter sensitivities)
        names = tuple(spec.names)
        self.base0 = np.array([float(_get(start, n)) for n in names])
        kind = dict if isinstance(start, Mapping) else type(start)
        fit_idx = tuple(names.index(n) for n in self.fit)
        statics = tuple((float(log.dt), int(d.substeps)) for log, d in zip(logs, data,
                                                                            strict=True))
        self._res, self._jac = _kernels(spec.plant, kind, names, fit_idx, statics,
                                        self.bounded)
        self._last_jacobian = (None, None)  # (u's bytes, J): a refused step keeps its point
        # on the device once (device_put: jnp.asarray would compile a copy per shape)
        self._base0 = jax.device_put(self.base0)
        self.args = jax.device_put((self.lo, self.hi,
                                    tuple((d.u, d.y, d.mask, d.sigma) for d in data)))

    def residuals_jit(self, u, base=None):
        """The compiled residuals at ``u``, the held parameters at ``base`` (all names, in
        ``spec.names`` order; default: the start values)."""
        base = self._base0 if base is None else jax.device_put(np.asarray(base, np.float64))
        return self._res(device_array(u), base, *self.args)

    def jacobian_jit(self, u):
        """The compiled Jacobian at ``u`` (held parameters at their start values); the last one
        is kept, so the update after a refused step, and the standard errors at the fit's
        last point, do not compute it again (the same values: one graph, one point)."""
        if isinstance(u, jax.core.Tracer):  # traced by a caller: nothing to keep
            return self._jac(u, self._base0, *self.args)
        key = np.asarray(u, np.float64).tobytes()
        if self._last_jacobian[0] != key:
            self._last_jacobian = (key, self._jac(device_array(u), self._base0, *self.args))
        return self._last_jacobian[1]

    # parameter maps -------------------------------------------------------------------
    def logp_np(self, th) -> np.ndarray:
        if not self.bounded:
            return np.asarray(th, float)
        return sigmoid_np(th, self.lo, self.hi)

    def dlogp_np(self, th) -> np.ndarray:
        if not self.bounded:
            return np.ones(np.shape(th))
        return sigmoid_grad_np(th, self.lo, self.hi)

    def params_np(self, th):
        return _replace(self.start, self.fitted_values(th))

    def fitted_values(self, th) -> dict[str, float]:
        """The fitted parameters' values ``{name: value}`` at ``θ`` (the first k unknowns)."""
        vals = np.exp(self.logp_np(th[: self.k]))
        return {n: float(vals[i]) for i, n in enumerate(self.fit)}

    def split_residuals(self, r: np.ndarray) -> list[np.ndarray]:
        """The residual vector as per-log blocks ``(S, L, n)``."""
        sizes = [d.y.size for d in self.data]
        parts = np.split(np.asarray(r), np.cumsum(sizes)[:-1])
        return [p.reshape(d.y.shape) for p, d in zip(parts, self.data, strict=True)]

    def theta_of(self, values: Mapping[str, float]) -> np.ndarray:
        """``θ`` of the fitted ``values`` (inside the bounds: a start on one moves just in)."""
        logp = np.log([values[n] for n in self.fit])
        if not self.bounded:
            return np.clip(logp, self.lo, self.hi)
        return logit_np(logp, self.lo, self.hi, margin=1e-6)

    def split(self, u):
        th = u[: self.k]
        Xs = [u[o:o + s].reshape(d.x0.shape) for o, s, d in
              zip(self.offsets, self.sizes, self.data, strict=True)]
        return th, Xs

    def u0(self, values, Xs=None) -> np.ndarray:
        Xs = Xs if Xs is not None else [d.x0 for d in self.data]
        return np.concatenate([self.theta_of(values)] + [x.ravel() for x in Xs])
