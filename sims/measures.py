"""Per-run metrics: the core's (:func:`fpic_jax.run_metrics`) plus what the claims need.

Every value is a plain float or a list of floats per joint (NaN where undefined), so the whole
table serialises with :func:`fpic_jax.to_json`.
"""

from __future__ import annotations

import math

import jax
import numpy as np

import fpic_jax as fj

from .runner import ScenarioResult

#: The "initial stage" of a PUMA run over which the initial forces are compared [s].
INITIAL_STAGE = 0.2


def initial_overshoot_pct(e: np.ndarray) -> np.ndarray:
    """Overshoot of a run that starts with an error: ``100·max(−sign(e₀)·e)/|e₀|`` per joint [%].

    The error starts at ``e₀`` and should decay to 0; a response that crosses the nominal and
    goes beyond it on the other side overshoots by that amount. ``e`` is ``(N, n)``.
    """
    e0 = e[0]
    beyond = np.nanmax(-np.sign(e0) * e, axis=0)
    return np.where(np.abs(e0) > 0, 100.0 * np.maximum(beyond, 0.0) / np.abs(e0), np.nan)


@jax.jit
def _mass_matrices(model, qs):
    M = jax.vmap(lambda q: fj.puma3.mass_matrix(fj.PUMA_EXACT, q))(qs)
    return M, jax.vmap(lambda q: fj.puma3.mass_matrix(model, q))(qs)


def mass_ratio_eigs(model: fj.PumaParams, q_nom: np.ndarray, stride: int = 50) -> np.ndarray:
    """Eigenvalues of ``M(q)⁻¹·M̂(q)`` along ``q_nom`` ``(N, 3)``: ``(K, 3)``, real parts.

    WS without deformation is a one-step law: with a model whose inertia is ``k`` times the
    plant's along an eigen-direction, the error root is about ``1 − k``, so it is stable only
    while every eigenvalue stays below 2 (sign-alternating, i.e. chattering, close to 2).
    """
    M, Mh = _mass_matrices(model, np.asarray(q_nom[::stride]))
    return np.sort(np.linalg.eigvals(np.linalg.solve(np.asarray(M), np.asarray(Mh))).real, 1)


def _window_mask(t, window):
    lo, hi = window
    return (t >= lo) & (t <= hi)


def variant_measures(res: ScenarioResult, k: int, steady: tuple[float, float]) -> dict:
    """Metrics of variant ``k`` of ``res`` (see the module docstring for the conventions)."""
    sc, v = res.scenario, res.scenario.variants[k]
    tr = res.variant(k)
    loop = sc.loop
    window = sc.window if sc.plant == "dc-motor" else steady
    m = fj.run_metrics(tr, loop.dt, window, setpoints=sc.experiment == "setpoints").as_dict()
    Q = np.asarray(tr.Q)
    out = {
        "scenario": sc.name,
        "variant": v.label,
        "sweep": v.sweep,
        "value": v.value,
        "status": int(res.status[k]),
        "status_text": fj.describe(res.status[k]),
        "status_step": int(res.status_step[k]),
        "t_fail": float(res.status_step[k] * loop.dt) if res.status_step[k] >= 0 else None,
        "ok": res.ok(k),
        **{key: m[key] for key in ("window", "e_max", "mu_e", "sigma_e", "rms_Q", "chattering",
                                   "angle_max")},
        "Q_max": np.nanmax(np.abs(Q), axis=0) if np.isfinite(Q).any() else np.full(loop.n, np.nan),
    }
    if not out["ok"]:  # a stopped run has no steady-state figures
        for key in ("e_max", "mu_e", "sigma_e", "rms_Q", "chattering"):
            out[key] = np.full(loop.n, np.nan)
        out["angle_max"] = math.nan
    if "setpoints" in m:
        out["setpoints"] = m["setpoints"]
    if sc.plant == "puma3":
        early = tr.t <= INITIAL_STAGE
        out["overshoot_pct"] = (initial_overshoot_pct(tr.e) if out["ok"]
                                else np.full(loop.n, np.nan))
        out["Q_max_initial"] = np.nanmax(np.abs(Q[early]), axis=0)
        out["qdd_des_max_initial"] = float(np.nanmax(np.abs(tr.qdd_des[early])))
        # Whole-run max |e| and force variation per second (NaN once a run has stopped).
        out["e_max_whole"] = np.max(np.abs(tr.e), axis=0)
        out["chattering_whole"] = np.sum(np.abs(np.diff(Q, axis=0)), axis=0) / (
            (len(Q) - 1) * loop.dt)
        mask = _window_mask(tr.t, steady)
        gap = np.abs(tr.qdd_def[mask] - tr.qdd_des[mask])
        scale = max(float(np.mean(np.abs(tr.qdd_des[mask]))), 1e-300)
        out["deformation_gap"] = float(np.mean(gap)) / scale
        if sc.controller == "ws" and sc.deformation == "none":
            eig = mass_ratio_eigs(fj.PumaParams(*(np.asarray(x) for x in v.params.model)),
                                  tr.q_nom)
            out["eig_min"], out["eig_max"] = float(eig.min()), float(eig.max())
    else:
        sat = np.abs(Q) > float(v.params.plant.u_max)
        out["saturated_pct"] = float(100.0 * np.nanmean(sat)) if np.isfinite(Q).any() else math.nan
    return out


def all_measures(results: dict[str, ScenarioResult], steady: tuple[float, float]) -> dict:
    """``{scenario: {variant label: metrics}}`` for every run."""
    return {name: {v.label: variant_measures(res, k, steady)
                   for k, v in enumerate(res.scenario.variants)}
            for name, res in results.items()}


def first(x) -> float:
    """The first (or only) joint's value of a metric, as a float."""
    return float(np.ravel(np.asarray(x, dtype=float))[0])


def worst(x) -> float:
    """The largest value over joints (NaN-propagating)."""
    a = np.asarray(x, dtype=float)
    return float(np.max(a)) if a.size else math.nan
