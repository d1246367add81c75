"""A quadratic model of the loss around a CMA-ES distribution, and the model's minimiser inside a
trust region: the candidate a model step adds to a generation (lq-CMA-ES's global surrogate,
Hansen 2019, used here only to propose, never to rank).

Coordinates: a point x (k,) of the search space is seen in the distribution's whitened
coordinates z = D⁻¹ Bᵀ (x − m) / σ, where ``N(m, σ² B D² Bᵀ)`` is the distribution; there a
sample has ‖z‖ ≈ √k, and a trust region ‖z‖ ≤ r is the same share of the distribution in every
direction.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: The model's minimiser is searched within this radius in whitened coordinates (a sample of
#: the distribution has ‖z‖ ≈ √k: 2 keeps the proposal inside where CMA-ES samples).
MODEL_RADIUS = 2.0
#: Points fitted: this multiple of the model's coefficients (the nearest to the mean).
MODEL_POINTS_FACTOR = 2.0


class Quadratic(NamedTuple):
    """``q(z) = c + g·z + ½ zᵀ H z`` (``g (k,)``, ``H (k, k)`` symmetric)."""

    c: float
    g: np.ndarray
    H: np.ndarray

    def __call__(self, Z) -> np.ndarray:
        Z = np.atleast_2d(Z)
        return self.c + Z @ self.g + 0.5 * np.einsum("ni,ij,nj->n", Z, self.H, Z)


def n_coefficients(k: int, full: bool) -> int:
    """Coefficients of a full (c, g, all of H) or diagonal (c, g, diag H) quadratic in k."""
    return (k + 1) * (k + 2) // 2 if full else 2 * k + 1


def _features(Z: np.ndarray, full: bool) -> np.ndarray:
    k = Z.shape[1]
    cols = [np.ones(len(Z)), *Z.T]
    if full:
        cols += [Z[:, i] * Z[:, j] * (0.5 if i == j else 1.0)
                 for i in range(k) for j in range(i, k)]
    else:
        cols += [0.5 * Z[:, i] ** 2 for i in range(k)]
    return np.stack(cols, axis=1)


def fit_quadratic(Z, y, full: bool) -> Quadratic:
    """The least-squares quadratic through ``(Z (n, k), y (n,))`` (``n`` ≥ its coefficients)."""
    Z, y = np.asarray(Z, np.float64), np.asarray(y, np.float64)
    k = Z.shape[1]
    if len(Z) < n_coefficients(k, full):
        raise ValueError(f"a {'full' if full else 'diagonal'} quadratic in {k} variables needs "
                         f"≥ {n_coefficients(k, full)} points; got {len(Z)}")
    coef = np.linalg.lstsq(_features(Z, full), y, rcond=None)[0]
    H = np.zeros((k, k))
    if full:
        iu = np.triu_indices(k)
        H[iu] = coef[k + 1:]
        H = H + np.triu(H, 1).T
    else:
        H[np.diag_indices(k)] = coef[k + 1:]
    return Quadratic(float(coef[0]), coef[1: k + 1], H)


def trust_region_minimum(model: Quadratic, radius: float) -> np.ndarray:
    """``argmin q(z)`` over ‖z‖ ≤ ``radius``: the interior minimum where H is positive definite
    and it lies inside, else the boundary point ``−(H + μI)⁻¹ g`` with μ ≥ −λ_min(H) found by
    bisection (the hard case, g ⟂ the lowest eigenvector, is taken along that eigenvector)."""
    w, V = np.linalg.eigh(model.H)
    gt = V.T @ model.g

    def norm(mu):
        return np.linalg.norm(gt / (w + mu))

    if w[0] > 0 and norm(0.0) <= radius:
        return V @ (-gt / w)
    lo = max(0.0, -w[0])
    if abs(gt[0]) < 1e-14 * max(1.0, np.abs(gt).max()):  # hard case: along the lowest one
        z = np.zeros_like(gt)
        z[0] = radius
        return V @ z
    hi = lo + max(1.0, np.abs(gt).max() / radius)
    while norm(hi) > radius:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if norm(mid) > radius else (lo, mid)
    return V @ (-gt / (w + hi))


def model_candidate(X, f, mean, sigma, B, D, radius: float = MODEL_RADIUS):
    """The proposal of a model step, or None while there are too few points.

    Args:
        X: evaluated points ``(n, k)`` in the search coordinates; f: their losses ``(n,)``
            (non-finite ones are left out). The model is fitted to f itself: on a smooth bowl
            with a floor a fit of log f misplaces the minimum (measured: a 6-D ellipsoid,
            median after 320 evaluations 3.4 with log f, 0.001 = the floor with f).
        mean, sigma, B, D: the distribution ``N(mean, σ² B diag(D)² Bᵀ)``.
        radius: the trust region in whitened coordinates.

    The model is diagonal until there are 1.2× the coefficients of a full one, and is fitted
    to the :data:`MODEL_POINTS_FACTOR` × coefficients points nearest the mean (whitened).
    """
    X, f = np.asarray(X, np.float64), np.asarray(f, np.float64)
    ok = np.isfinite(f)
    X, f = X[ok], f[ok]
    k = X.shape[1] if X.ndim == 2 else 0
    if k == 0:
        return None
    full = len(X) >= 1.2 * n_coefficients(k, True)
    if not full and len(X) < n_coefficients(k, False) + 1:
        return None
    Z = ((X - mean) @ B) / D / sigma
    near = np.argsort(np.linalg.norm(Z, axis=1))
    near = near[: min(len(X), int(MODEL_POINTS_FACTOR * n_coefficients(k, full)))]
    model = fit_quadratic(Z[near], f[near], full)
    return mean + sigma * (B @ (D * trust_region_minimum(model, radius)))
