"""The fit: :func:`identify` (checks, identifiability before and after, each fit a
:func:`tuning.minimise` run of :class:`tuning.LevenbergMarquardt`, the covariance) and
:func:`residual_problem` (the same residuals and Jacobian for another solver)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import jax
import numpy as np

import fpic_jax as fj
from fpic_jax import ExperimentLog

from ..solvers import Budget, LevenbergMarquardt, minimise
from ..solvers._lsq_problem import LeastSquaresProblem
from ._identifiability import (
    Direction,
    choose_to_fix,
    correlation_time,
    profile_out,
    weak_directions,
)
from ._quality import fit_problems
from ._report import (
    _combinations,
    _held_sensitivity,
    _log_report,
    _relative_statements,
    _statements,
)
from ._result import Identification
from ._shooting import _n_hidden, _prepare, _Problem, _recarried, device_array
from ._specs import PlantSpec, _get, _replace, check_plausible, motor_spec

#: Default bound factor around the start value of a fitted parameter (the box [p/F, F·p]).
BOUND_FACTOR = 10.0


class Scan(NamedTuple):
    """The start grid of a :attr:`PlantSpec.scan` parameter: ``points`` values from
    ``start/factor`` to ``start·factor`` (geometric, inside the box), each tried with ``steps``
    Levenberg–Marquardt steps of the whole fit (one compile: the fit's own update)."""

    points: int = 13
    factor: float = 3.0
    steps: int = 4


#: The scan of identify (13 starts 20 % apart over [p₀/3, 3·p₀], 4 steps each).
SCAN = Scan()


def _bounds(spec: PlantSpec, fit, start, bounds):
    out = {}
    for name in fit:
        p0 = float(_get(start, name))
        if not (math.isfinite(p0) and p0 > 0):
            raise ValueError(f"{name} = {p0!r} cannot be fitted in log space: give a start "
                             "value > 0")
        if bounds and name in bounds:
            lo, hi = (float(x) for x in bounds[name])
            if not (0 < lo < hi and lo <= p0 <= hi):
                raise ValueError(f"bounds of {name} must satisfy 0 < lo ≤ start ({p0:g}) ≤ hi; "
                                 f"got ({lo:g}, {hi:g})")
        else:
            lo, hi = p0 / BOUND_FACTOR, p0 * BOUND_FACTOR
            if name in fj.PARAMS:
                reg = fj.PARAMS[name]
                lo = max(lo, reg.lo * (1 + 1e-9) if reg.lo > 0 else lo)
                hi = min(hi, reg.hi * (1 - 1e-9)) if math.isfinite(reg.hi) else hi
        out[name] = (lo, hi)
    return out


#: Largest dense Jacobian [bytes] a fit may build (rows × (parameters + segment states)).
MAX_JACOBIAN_BYTES = 2 * 2**30


def _check_jacobian_size(data, k: int, segment: float) -> None:
    """``ValueError`` before any work when the dense Jacobian would not fit: it grows with the
    logs' length squared (rows × segment states)."""
    rows = sum(d.y.size for d in data)
    cols = k + sum(d.x0.size for d in data)
    size = 8.0 * rows * cols
    if size > MAX_JACOBIAN_BYTES:
        raise ValueError(
            f"identify: the logs are too long for one fit: its Jacobian would take "
            f"{size / 2**30:.1f} GiB ({rows} rows × {cols} columns, more than "
            f"{MAX_JACOBIAN_BYTES / 2**30:.0f} GiB); fit fewer or shorter logs, or longer "
            f"segments (segment = {segment:g} s now)")


def _analyse(prob: _Problem, u, J=None):
    """Host-side: residuals, the log-parameter Jacobian with the states profiled out."""
    r = np.asarray(prob.residuals_jit(u))
    J = np.asarray(prob.jacobian_jit(u)) if J is None else J
    th = np.asarray(u[: prob.k])
    Jp = J[:, : prob.k] / prob.dlogp_np(th)[None, :]
    Jperp = profile_out(Jp, J[:, prob.k:])
    return r, Jperp, J[:, prob.k:]


def fit_solver(tol: float) -> LevenbergMarquardt:
    """The fit's Levenberg–Marquardt: small initial damping, a trust region of 2 in ``(θ, X)``,
    converged after two accepted steps that lower the cost by at most ``tol`` (relative), ten
    refusals in a row, or a trust region below 1e-10."""
    return LevenbergMarquardt(mu0=1e-3, max_step=2.0, min_step=1e-10, rtol=tol, max_refused=10)


class _Shooting(LeastSquaresProblem):
    """A fit's problem for :func:`tuning.minimise`: the multiple-shooting residuals and their
    structured Jacobian (:class:`_Problem`), and its compiled update (shared by the fits of one
    structure, so a repeated fit does not compile again)."""

    def __init__(self, prob: _Problem, u0):
        super().__init__(prob.residuals_jit, u0, jacobian=prob.jacobian_jit, label="identify")
        self.prob = prob

    def lm_functions(self, options, u0):
        init, update = super().lm_functions(options, u0)

        def checked_init(u):
            state = init(u)
            if not np.all(np.isfinite(np.asarray(state.r))):
                raise ValueError("identify: the simulation is not finite at the start values; "
                                 "check the start parameters and the logs' units")
            return state

        return checked_init, update


def _run_lm(prob: _Problem, u0, max_steps: int, tol: float, progress):
    """One fit from ``u0`` through the driver: ``(result, steps, converged)`` (a
    :class:`tuning.TuneResult`: ``u`` the fitted unknowns, ``loss`` the cost ``½‖r‖²``).
    ``ValueError`` when the start's residuals are not finite."""
    result = minimise(_Shooting(prob, u0), fit_solver(tol), budget=Budget(steps=max_steps),
                      progress=progress)
    return result, int(result.stats["steps"]), bool(result.stats["converged"])


def _setup(logs, spec, fit, start, bounds, segment, noise, max_steps=1):
    """The checked arguments of :func:`identify` and :func:`residual_problem` (which has no
    ``max_steps``: the default passes), ``ValueError`` before any work: ``(spec, logs, fit,
    params0, box, data)`` with ``fit`` in the plant's order, ``box`` ``{name: (lo, hi)}`` and
    ``data`` the logs cut into segments."""
    spec = motor_spec() if spec is None else spec
    logs = list(logs)
    if not logs:
        raise ValueError("identify needs at least one log")
    for log in logs:
        if not isinstance(log, ExperimentLog):
            raise ValueError(f"logs must be ExperimentLog (tuning.load_log); got "
                             f"{type(log).__name__}")
    ns = {log.n for log in logs}
    if len(ns) != 1 or next(iter(ns)) != getattr(spec.plant, "n", next(iter(ns))):
        raise ValueError(f"the logs have {sorted(ns)} joints; the plant {spec.name} has "
                         f"{getattr(spec.plant, 'n', '?')}")
    if not (math.isfinite(segment) and segment > 0):
        raise ValueError(f"segment must be a finite number > 0 s; got {segment!r}")
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer ≥ 1; got {max_steps!r}")
    if noise is not None and not (math.isfinite(noise) and noise > 0):
        raise ValueError(f"noise must be a finite number > 0 rad; got {noise!r}")
    fit = tuple(spec.default_fit if fit is None else fit)
    unknown = [n for n in fit if n not in spec.names]
    if unknown or not fit:
        raise ValueError(f"fit: unknown parameter(s) {', '.join(unknown) or '(none given)'}; "
                         f"the {spec.name} plant has {', '.join(spec.names)}")
    if len(set(fit)) != len(fit):
        raise ValueError(f"fit names a parameter twice: {', '.join(fit)}")
    fit = tuple(n for n in spec.names if n in fit)  # the plant's order: one kernel per set
    bad = [k for k in (start or {}) if k not in spec.names]
    if bad:
        raise ValueError(f"start: unknown parameter {bad[0]!r}; the {spec.name} plant has "
                         f"{', '.join(spec.names)}")
    params0 = _replace(spec.params, {k: float(v) for k, v in (start or {}).items()})
    check_plausible(spec, params0, [log.q[0] for log in logs])
    box = _bounds(spec, fit, params0, bounds)
    data = [_prepare(log, segment, spec.plant_dt, noise, spec.plant, params0) for log in logs]
    _check_jacobian_size(data, len(fit), segment)
    return spec, logs, fit, params0, box, data


def identify(logs: Sequence[ExperimentLog], spec: PlantSpec | None = None, *,
             fit: Sequence[str] | None = None, start: Mapping[str, float] | None = None,
             bounds: Mapping[str, tuple[float, float]] | None = None, segment: float = 2.0,
             noise: float | None = None, max_steps: int = 60, tol: float = 1e-8,
             max_rel_std: float = 0.5, progress: bool = False) -> Identification:
    """Fit ``spec``'s parameters ``fit`` (default ``spec.default_fit``) to ``logs``.

    Args:
        logs: :class:`tuning.ExperimentLog` s (:func:`tuning.load_log`), one joint count.
        spec: the plant (default :func:`motor_spec`).
        start: start values by name (default ``spec.params``).
        bounds: ``{name: (lo, hi)}`` (default ``[p₀/10, 10·p₀]`` ∩ the registry's interval).
        segment: multiple-shooting segment length [s].
        noise: measurement standard deviation [rad] (default: the encoder count/√12).
        max_steps, tol: Levenberg–Marquardt budget and relative-decrease stop.
        max_rel_std: a direction whose relative standard error exceeds it is undetermined: one
            of its parameters is held and the fit redone.
        progress: the driver's meter (:func:`tuning.minimise`'s ``progress``): a bar on a
            terminal, a line every 10 s otherwise; False for none.

    Returns an :class:`Identification`. ``ValueError`` for bad arguments (before any work).
    A fit that did not converge or whose residuals are far above the noise (more than
    :data:`tuning.identification.MAX_RESIDUAL_RATIO` σ) says so in ``fit["problems"]``
    (:attr:`Identification.problems`), which also open its ``statements``: its standard errors
    are then not the parameters' errors.
    """
    t0 = time.perf_counter()
    spec, logs, fit, params0, box, data = _setup(logs, spec, fit, start, bounds, segment, noise,
                                                 max_steps)
    held = {k: v for k, v in spec.held.items() if k not in fit}
    for name in spec.names:
        if name not in fit and name not in held:
            held[name] = "not fitted (held at its start value)"
    directions: list[Direction] = []
    values = {n: float(_get(params0, n)) for n in fit}
    # before the fit: what the logs cannot see at the start values (noise model σ)
    fit, prob = _drop_invisible(spec, logs, data, fit, params0, box, values, held, directions,
                                max_rel_std, structural_only=False)
    Xs = None
    scan_info = {}
    if any(n in fit for n in spec.scan):
        values, Xs, scan_info = _scan(prob, values, [n for n in spec.scan if n in fit], tol)
    total_steps = 0
    for _attempt in range(len(spec.names) + 1):
        if prob is None or prob.fit != fit:
            prob = _Problem(spec, logs, data, fit, params0, box)
        run, steps, converged = _run_lm(prob, prob.u0(values, Xs), max_steps, tol, progress)
        if _n_hidden(spec.plant):
            run, steps, converged = _refit_recarried(prob, run, steps, converged, max_steps,
                                                     tol, progress)
        total_steps += steps
        u = np.asarray(run.u)
        r, Jperp, Jx = _analyse(prob, u)
        dof = max(1, int(sum(d.mask.sum() for d in data)) * prob.n - u.size)
        s2 = float(r @ r) / dof
        blocks = prob.split_residuals(r)
        res = [b[d.mask[..., 0] > 0].ravel() for b, d in zip(blocks, data, strict=True)]
        tau = correlation_time(res)
        scale = math.sqrt(s2 * tau)
        th = u[: prob.k]
        fitted_vals = np.exp(prob.logp_np(th))
        weak = weak_directions(Jperp, fit, fitted_vals, sigma=scale, max_rel_std=max_rel_std,
                               priority=spec.fix_priority)
        if not weak:
            break
        for d in weak[:1]:
            name = choose_to_fix(d, spec.fix_priority)
            directions.append(d)
            held[name] = f"undetermined by these logs ({d.text}); held at its start value"
            fit = tuple(n for n in fit if n != name)
        if not fit:
            raise ValueError("identify: no parameter is determined by these logs: "
                             + "; ".join(d.text for d in directions))
        values = {n: float(fitted_vals[i]) for i, n in enumerate(prob.fit) if n in fit}
        Xs = [np.asarray(x) for x in prob.split(u)[1]]
        box = {n: box[n] for n in fit}
    # covariance of log p (segment states profiled out), scaled by s²·τ
    F = Jperp.T @ Jperp
    cov_log = np.linalg.pinv(F) * s2 * tau
    std_log = np.sqrt(np.maximum(np.diag(cov_log), 0.0))
    corr = cov_log / np.outer(std_log, std_log) if np.all(std_log > 0) else np.eye(len(fit))
    P = prob.params_np(th)
    values = {n: float(fitted_vals[i]) for i, n in enumerate(fit)}
    std = {n: float(fitted_vals[i] * std_log[i]) for i, n in enumerate(fit)}
    rel = {n: float(std_log[i]) for i, n in enumerate(fit)}
    at_bounds = [n for i, n in enumerate(fit)
                 if min(abs(math.log(fitted_vals[i]) - prob.lo[i]),
                        abs(math.log(fitted_vals[i]) - prob.hi[i])) < 1e-3]
    combos = _combinations(spec, prob, th, cov_log)
    sensitivity = _held_sensitivity(prob, u, Jperp, Jx)
    Xs = [np.asarray(x) for x in prob.split(np.asarray(u))[1]]
    reports = [_log_report(prob, P, Xs, blocks, i) for i in range(len(logs))]
    log_info = [r[0] for r in reports]
    seconds = time.perf_counter() - t0
    problems = fit_problems(residual_std=math.sqrt(s2), converged=converged, steps=total_steps,
                            sigmas=[d.sigma for d in data],
                            free_run_nrmse=[i["simulation"]["nrmse_q"] for i in log_info])
    fit_info = {"cost": float(run.loss), "steps": total_steps, "seconds": seconds,
                "problems": problems,
                "converged": bool(converged), "residual_std": float(math.sqrt(s2)),
                "correlation_time": float(tau), "at_bounds": at_bounds,
                "segment": float(segment), "max_rel_std": float(max_rel_std),
                "held_sensitivity": sensitivity, "scan": scan_info}
    statements = problems + _statements(spec, fit, held, directions, combos, at_bounds, tau)
    statements += _relative_statements(spec, sensitivity)
    return Identification(spec, jax.tree_util.tree_map(float, P), tuple(fit), values, std, rel,
                          corr, held, combos, directions, statements, log_info, fit_info,
                          [r[1] for r in reports], Xs)


#: Refits from the re-carried hidden states at most (each kept only when it lowers the cost).
RECARRY_PASSES = 3


def _refit_recarried(prob: _Problem, run, steps: int, converged: bool, max_steps: int,
                     tol: float, progress):
    """For a plant with hidden state: refit from the fitted values with each segment's hidden
    coordinates re-carried from the fitted segment before it (:func:`_recarried`; the first
    pass carried them at the start values, which may leave a segment on the wrong flank, a
    local minimum), while that lowers the cost by more than 0.1 %: ``(run, steps,
    converged)`` of the best fit, ``steps`` summed."""
    for _ in range(RECARRY_PASSES):
        u = np.asarray(run.u)
        P = prob.params_np(u[: prob.k])
        Xs = _recarried(prob.spec.plant, P, prob.split(u)[1], prob.data,
                        [log.dt for log in prob.logs])
        values = prob.fitted_values(u)
        again, more, conv = _run_lm(prob, prob.u0(values, Xs), max_steps, tol, progress)
        steps += more
        if not float(again.loss) < (1.0 - 1e-3) * float(run.loss):
            if float(again.loss) < float(run.loss):
                run, converged = again, conv
            break
        run, converged = again, conv
    return run, steps, converged


def _scan(prob: _Problem, values: dict, names, tol: float):
    """The start of the fit after :data:`SCAN` of each of ``names`` in turn (the others at
    ``values``, then at the best run's): ``(values, segment states, info)``, ``info[name]``
    the grid and each run's cost."""
    Xs, info = None, {}
    for name in names:
        i = prob.fit.index(name)
        ratios = (np.geomspace(1 / SCAN.factor, SCAN.factor, SCAN.points) if SCAN.points > 1
                  else np.ones(1))  # one point: the start alone (no scan)
        grid = values[name] * ratios
        grid = np.unique(np.clip(grid, math.exp(prob.lo[i]) * (1 + 1e-6),
                                 math.exp(prob.hi[i]) * (1 - 1e-6)))
        runs = [_run_lm(prob, prob.u0({**values, name: float(g)}, Xs), SCAN.steps, tol,
                        False)[0] for g in grid]
        costs = [float(r.loss) for r in runs]
        u = np.asarray(runs[int(np.argmin(costs))].u)
        values = prob.fitted_values(u)
        Xs = [np.asarray(x) for x in prob.split(u)[1]]
        info[name] = {"grid": grid.tolist(), "cost": costs, "best": values[name]}
    return values, Xs, info


def _drop_invisible(spec, logs, data, fit, params0, box, values, held, directions,
                    max_rel_std, structural_only):
    """Hold, one at a time, a parameter of each direction invisible at the start (SVD of the
    profiled Jacobian with the noise model's σ = 1, recomputed on the remaining columns);
    returns the remaining ``fit`` and its problem (compiled, reused by the fit when nothing
    was held)."""
    prob = _Problem(spec, logs, data, fit, params0, box)
    _, Jperp, _ = _analyse(prob, prob.u0(values))
    columns = list(fit)
    while columns:
        idx = [fit.index(n) for n in columns]
        weak = weak_directions(Jperp[:, idx], columns, [values[n] for n in columns], sigma=1.0,
                               max_rel_std=max_rel_std, priority=spec.fix_priority)
        weak = [d for d in weak if d.structural or not structural_only]
        if not weak:
            if tuple(columns) != tuple(fit):
                prob = _Problem(spec, logs, data, tuple(columns), params0, box)
            return tuple(columns), prob
        d = weak[0]
        name = choose_to_fix(d, spec.fix_priority)
        directions.append(d)
        held[name] = f"not identifiable from these logs ({d.text}); held at its start value"
        columns.remove(name)
    raise ValueError("identify: no parameter is determined by these logs: "
                     + "; ".join(d.text for d in directions))


class ResidualProblem(NamedTuple):
    """:func:`residual_problem`'s least-squares problem, for any solver.

    ``residuals(z) -> r`` (m,) and ``jacobian(z) -> (m, K)`` (compiled; JAX arrays, traceable),
    the start ``z0`` (K,) and ``bounds`` ``(lo, hi)``, each (K,). ``z = (log p, X)``: ``z[:k]``
    the log of the fitted parameters in the plant's order (``[n for n in spec.names if n in
    fit]``), bounded by the log of their box; then every segment's initial state ``(q, q̇)``,
    log by log and segment by segment (unbounded: ``±inf``), i.e.
    :attr:`Identification.segment_states` raveled.
    """

    residuals: Callable
    z0: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray]
    jacobian: Callable


def residual_problem(logs: Sequence[ExperimentLog], spec: PlantSpec | None = None, *,
                     fit: Sequence[str] | None = None, start: Mapping[str, float] | None = None,
                     bounds: Mapping[str, tuple[float, float]] | None = None,
                     segment: float = 2.0, noise: float | None = None) -> ResidualProblem:
    """The weighted residuals that :func:`identify` minimises (``½‖r‖²`` is its
    ``fit["cost"]``), as a plain least-squares problem for another solver (scipy's
    ``least_squares``, lmfit, ...): ``(residuals, z0, bounds, jacobian)``, see
    :class:`ResidualProblem`.

    The arguments and their checks are :func:`identify`'s; ``fit`` is fitted as given (no
    identifiability analysis: see :attr:`Identification.fitted` for what the logs determine).
    The held parameters stay at ``start`` (default ``spec.params``). The Jacobian is the fit's
    structured one (one forward-mode pass per segment), in ``log p``::

        fitted = [n for n in spec.names if n in fit]
        res, z0, (lo, hi), jac = tuning.identification.residual_problem(logs, spec, fit=fitted)
        sol = scipy.optimize.least_squares(res, z0, jac=jac, bounds=(lo, hi))
        values = dict(zip(fitted, np.exp(sol.x[:len(fitted)])))
    """
    spec, logs, fit, params0, box, data = _setup(logs, spec, fit, start, bounds, segment, noise)
    prob = _Problem(spec, logs, data, fit, params0, box, bounded=False)
    z0 = prob.u0({n: float(_get(params0, n)) for n in fit})
    inf = np.full(z0.size - prob.k, np.inf)
    lo, hi = np.concatenate([prob.lo, -inf]), np.concatenate([prob.hi, inf])

    def residuals(z):
        return prob.residuals_jit(device_array(z))

    def jacobian(z):
        return prob.jacobian_jit(device_array(z))

    return ResidualProblem(residuals, z0, (lo, hi), jacobian)
