"""Identifiability from the scaled Jacobian: covariance, near-singular directions, their names.

Everything here is NumPy on the host, on the Jacobian of the weighted residuals with respect to
the **log** of the fitted parameters (so a column is a relative sensitivity and a direction's
standard error is a relative one), with the nuisance unknowns (segment initial states) projected
out: ``J⊥ = J_p − J_x·J_x⁺·J_p`` (the Schur complement; ``J⊥ᵀJ⊥`` is the information about the
parameters once the initial states are estimated too).

A direction ``v`` (unit, in log-parameter space) with singular value ``s`` of ``J⊥/σ`` has
standard error ``1/s``: moving every ``log p_i`` by ``ε·v_i`` changes the predictions by about
``ε·s`` noise standard deviations. A direction whose standard error exceeds ``max_rel_std``
(or ``s/s_max < 1e-8``: structural, exactly invisible) is *not identifiable from these logs*.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["Direction", "describe_direction", "profile_out", "weak_directions",
           "choose_to_fix", "correlation_time"]

#: Below this ratio of singular values a direction is structurally invisible (round-off).
STRUCTURAL_RATIO = 1e-8


class Direction(NamedTuple):
    """A near-singular direction: ``vector`` {name: component} (unit, log space), ``std`` its
    standard error in log space (relative), ``structural`` (exactly invisible), ``text``."""

    vector: dict
    std: float
    structural: bool
    text: str


def profile_out(Jp: np.ndarray, Jx: np.ndarray | None) -> np.ndarray:
    """``J⊥``: the columns ``Jp (m, k)`` with their projection on the span of ``Jx (m, r)``
    removed (least squares, so a rank-deficient ``Jx`` is fine)."""
    if Jx is None or Jx.shape[1] == 0:
        return Jp
    coef, *_ = np.linalg.lstsq(Jx, Jp, rcond=None)
    return Jp - Jx @ coef


def describe_direction(names: Sequence[str], v: np.ndarray, values: Sequence[float]) -> str:
    """Plain words for the invisible move ``v`` (log space) of the parameters ``names`` (at
    ``values``): a common scale (only ratios identifiable), a sum of two, a product or ratio of
    two, or the components themselves."""
    v = np.asarray(v, float)
    v = v / np.max(np.abs(v))
    big = [i for i in range(len(v)) if abs(v[i]) >= 0.005]
    comp = ", ".join(f"{v[i]:+.2f}·log {names[i]}" for i in big)
    lead = f"the logs cannot see a move along ({comp})"
    if len(big) == 1:
        return f"{lead}: {names[big[0]]} has no visible effect on these logs"
    main = [i for i in big if abs(v[i]) >= 0.1]  # small components: second-order terms
    signs = {np.sign(v[i]) for i in main}
    mags = np.array([abs(v[i]) for i in main])
    if len(main) > 2 and len(signs) == 1 and mags.min() > 0.8 * mags.max():
        group = ", ".join(names[i] for i in main)
        return f"{lead}: {group} scale together; only their ratios are identifiable"
    if len(big) == 2:
        a, b = big
        x, y = float(values[a]), float(values[b])
        if v[a] * v[b] < 0:
            # sum a + b constant: d log a = δ/a, d log b = −δ/b, so |v_a/v_b| = b/a
            if abs(abs(v[a] / v[b]) - y / x) < 0.2 * (y / x):
                return f"{lead}: only the sum {names[a]} + {names[b]} is identifiable"
            if abs(abs(v[a]) - abs(v[b])) < 0.2:
                return f"{lead}: only the product {names[a]}·{names[b]} is identifiable"
        elif abs(abs(v[a]) - abs(v[b])) < 0.2:
            return f"{lead}: only the ratio {names[a]}/{names[b]} is identifiable"
        small, large = (a, b) if abs(v[a]) < abs(v[b]) else (b, a)
        return (f"{lead}: a change of {names[large]} is undone by a {abs(v[small]):.2g}× "
                f"change of {names[small]} (in log); only their combination is identifiable")
    return f"{lead}: only the combinations orthogonal to it are identifiable"


def _sparse_basis(V: np.ndarray, names: Sequence[str], priority: Sequence[str]) -> np.ndarray:
    """Rows spanning the same space as the rows of ``V`` (d, k), in reduced row echelon form
    with pivots chosen in ``priority`` order (then by size): each basis vector has one
    parameter to hold and as few others as possible (an SVD mixes degenerate directions)."""
    A = np.array(V, float)
    order = [names.index(n) for n in priority if n in names]
    order += [j for j in np.argsort(-np.max(np.abs(A), axis=0)) if j not in order]
    rows = []
    for j in order:
        if len(rows) == A.shape[0]:
            break
        free = [i for i in range(A.shape[0]) if i not in [r for r, _ in rows]]
        if not free:
            break
        i = max(free, key=lambda i: abs(A[i, j]))
        if abs(A[i, j]) < 1e-6 * np.max(np.abs(A)):
            continue
        A[i] = A[i] / A[i, j]
        for other in range(A.shape[0]):
            if other != i:
                A[other] -= A[other, j] * A[i]
        rows.append((i, j))
    out = np.array([A[i] / np.linalg.norm(A[i]) for i, _ in rows])
    return out if len(out) else np.zeros((0, len(names)))


def weak_directions(Jperp: np.ndarray, names: Sequence[str], values: Sequence[float],
                    sigma: float = 1.0, max_rel_std: float = 0.5,
                    priority: Sequence[str] = ()) -> list[Direction]:
    """The directions of ``J⊥/σ`` (log parameters ``names`` at ``values``) whose standard error
    exceeds ``max_rel_std`` or that are structurally invisible, weakest first; several
    structural ones are given as a sparse basis whose pivots follow ``priority``."""
    names = list(names)
    if Jperp.shape[1] == 0:
        return []
    _, s, Vt = np.linalg.svd(Jperp / sigma, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    structural, weak = [], []
    for i in range(len(s) - 1, -1, -1):
        is_structural = smax == 0.0 or s[i] < STRUCTURAL_RATIO * smax
        std = np.inf if s[i] == 0 else 1.0 / float(s[i])
        if not (is_structural or std > max_rel_std):
            break
        (structural if is_structural else weak).append((Vt[i], std))
    out = []
    if structural:
        basis = _sparse_basis(np.array([v for v, _ in structural]), names, priority)
        for v in basis:
            out.append(Direction({n: float(c) for n, c in zip(names, v, strict=True)}, np.inf,
                                 True, describe_direction(names, v, values)))
    for v, std in weak:
        out.append(Direction({n: float(c) for n, c in zip(names, v, strict=True)}, std, False,
                             describe_direction(names, v, values)))
    return out


def choose_to_fix(direction: Direction, priority: Sequence[str]) -> str:
    """The parameter to hold so that ``direction`` disappears: among those that move most
    (≥ 20 % of the largest component), the first of ``priority``, else the largest."""
    comps = direction.vector
    top = max(abs(c) for c in comps.values())
    movers = [n for n, c in comps.items() if abs(c) >= 0.2 * top]
    for name in priority:
        if name in movers:
            return name
    return max(movers, key=lambda n: abs(comps[n]))


def correlation_time(residuals: Sequence[np.ndarray], max_lag: int = 2000) -> float:
    """Integrated autocorrelation time [samples] ≥ 1 of residual series (a list of 1-D arrays,
    pooled): ``1 + 2·Σ ρ_k`` over the lags before ρ first drops below 0.05. Parameter variances
    from ``(JᵀJ)⁻¹`` are scaled by it (correlated residuals carry fewer independent samples)."""
    series = [np.asarray(r, float) - np.mean(r) for r in residuals if len(r) > 4]
    if not series:
        return 1.0
    var = sum(float(r @ r) for r in series)
    if var == 0:
        return 1.0
    tau = 1.0
    L = min(max_lag, min(len(r) for r in series) // 2)
    for k in range(1, max(L, 1)):
        rho = sum(float(r[:-k] @ r[k:]) for r in series) / var
        if rho < 0.05:
            break
        tau += 2.0 * rho
    return float(tau)
