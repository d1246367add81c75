"""The report of a fit: identifiable combinations with their errors, held-parameter
sensitivities, per-log metrics and traces, and the identifiability statements (sentences)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ._identifiability import profile_out
from ._predict import fit_metrics, predict_params
from ._shooting import _Problem, device_array
from ._specs import PlantSpec, _get, _replace


def _combinations(spec: PlantSpec, prob: _Problem, th, cov_log) -> list:
    """Each of ``spec.combinations`` with its standard error (delta method in log space);
    those that do not depend on a fitted parameter (or are 0) are left out."""
    if not spec.combinations:
        return []
    logp = prob.logp_np(th)

    def values(lp):
        P = _replace(prob.start, {n: jnp.exp(lp[i]) for i, n in enumerate(prob.fit)})
        return jnp.stack([jnp.asarray(c.fn(P), jnp.float64) for c in spec.combinations])

    vals, grads = (np.asarray(a) for a in _values_and_jacobian(values, logp))
    out = []
    for c, value, g in zip(spec.combinations, vals, grads, strict=True):
        if value == 0.0 or not np.any(g != 0):
            continue
        out.append({"name": c.name, "text": c.text, "value": float(value),
                    "std_error": float(math.sqrt(max(float(g @ cov_log @ g), 0.0)))})
    return out


def _values_and_jacobian(f, x):
    """``(f(x), ∂f/∂x)`` in one compiled graph (forward mode; the values are the primal of the
    same pass)."""
    def both(x):
        return f(x), jax.jacfwd(f)(x)

    return jax.jit(both)(device_array(x))


def _log_report(prob: _Problem, P, Xs, blocks, i: int) -> tuple[dict, dict]:
    """Log ``i``'s metrics (the fit, from its residual blocks ``(S, L, n)``, and one free run)
    and its traces for plots."""
    log, d = prob.logs[i], prob.data[i]
    q = d.y + blocks[i] * d.sigma  # the fit's positions where the mask is 1
    q_fit = np.concatenate([q[s, :m] for s, m in enumerate(d.lengths)], axis=0)
    free = predict_params(prob.spec, P, log, x0=Xs[i][0])
    info = {"name": log.name, "sha256": log.sha256, "samples": log.n_samples, "dt": log.dt,
            "duration": log.duration, "segments": int(len(d.lengths)),
            "fit": fit_metrics(log, q_fit), "simulation": free.metrics}
    return info, {"t": log.t, "q": log.q, "q_fit": q_fit, "q_sim": free.q,
                  "starts": log.t[d.starts]}


#: |d log p̂ / d log h| from which a fitted p̂ counts as determined *relative to* a held h.
RELATIVE_TO = 0.5


def _held_sensitivity(prob: _Problem, u, Jperp, Jx) -> dict:
    """``{held: {fitted: d log p̂ / d log h}}``: how the estimates move with a held parameter's
    value (central differences of the compiled residuals in log h, the states profiled out:
    ``−(J⊥ᵀJ⊥)⁻¹ J⊥ᵀ J_h⊥``). Held parameters that are 0 or have no effect are left out."""
    names = prob.spec.names
    cols, held = [], []
    u = device_array(u)
    for j, name in enumerate(names):
        v = prob.base0[j]
        if name in prob.fit or not (math.isfinite(v) and v != 0.0):
            continue
        step = 1e-4
        up, down = prob.base0.copy(), prob.base0.copy()
        up[j], down[j] = v * math.exp(step), v * math.exp(-step)
        col = (np.asarray(prob.residuals_jit(u, up)) - np.asarray(prob.residuals_jit(u, down)))
        col = col / (2 * step)
        if not np.all(np.isfinite(col)) or not np.any(col != 0):
            continue
        cols.append(col)
        held.append(name)
    if not cols:
        return {}
    Jh = profile_out(np.stack(cols, axis=1), Jx)
    S = -np.linalg.pinv(Jperp.T @ Jperp) @ (Jperp.T @ Jh)
    return {h: {p: float(S[i, j]) for i, p in enumerate(prob.fit)} for j, h in enumerate(held)}


def _relative_statements(spec: PlantSpec, sensitivity: dict) -> list:
    out = []
    for h, row in sensitivity.items():
        if h in spec.known:
            continue
        strong = {p: s for p, s in row.items() if abs(s) >= RELATIVE_TO}
        if strong:
            moves = ", ".join(f"{p} by {s:+.2f} %" for p, s in strong.items())
            out.append(f"relative to the held {h} = {_get(spec.params, h):g}: a 1 % error in "
                       f"it moves {moves} (these estimates are only as good as {h})")
    return out


def _statements(spec, fit, held, directions, combos, at_bounds, tau) -> list:
    out = [f"fitted: {', '.join(fit)} (log space, bounded), with every segment's initial state"]
    for d in directions:
        out.append(("structurally invisible: " if d.structural else
                    f"undetermined (relative standard error {d.std:.3g}): ") + d.text)
    for name, why in held.items():
        if name in spec.held and spec.held[name] == why:
            out.append(f"{name} held: {why}")
    if combos:
        out.append("what these logs determine: " + ", ".join(c["text"].split(" [")[0]
                                                               for c in combos))
    if at_bounds:
        out.append(f"at a bound (the estimate is the bound, not the data's): "
                   f"{', '.join(at_bounds)}")
    if tau > 1.5:
        out.append(f"residuals correlated over {tau:.1f} samples: standard errors scaled by "
                   f"√{tau:.1f}")
    return out
