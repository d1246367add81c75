"""Naming what the logs cannot see (tuning.identification._identifiability, NumPy only)."""

from __future__ import annotations

import numpy as np

from tuning.identification import choose_to_fix, correlation_time, weak_directions

NAMES = ["a", "b", "c", "d"]


def _jacobian_with_nulls(nulls, m=200, seed=0):
    """A Jacobian (m, 4) whose null space is spanned by ``nulls`` (rows), mixed on purpose."""
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((m, 4))
    N = np.array(nulls, float).T
    P = np.eye(4) - N @ np.linalg.pinv(N)
    return J @ P


def test_degenerate_null_space_is_sparse_and_named():
    # a and b only as a product (log a + log b fixed), c and d as a common scale
    J = _jacobian_with_nulls([[1, -1, 0, 0], [0, 0, 1, 1]])
    found = weak_directions(J, NAMES, [1.0, 2.0, 1.0, 1.0], priority=("b", "d"))
    assert len(found) == 2 and all(d.structural for d in found)
    texts = " | ".join(d.text for d in found)
    assert "only the product a·b is identifiable" in texts
    assert "only the ratio c/d is identifiable" in texts
    assert sorted(choose_to_fix(d, ("b", "d")) for d in found) == ["b", "d"]


def test_sum_and_weak_directions():
    # a + b constant at a = 1, b = 3: d log a = 1/1, d log b = -1/3
    J = _jacobian_with_nulls([[1.0, -1.0 / 3.0, 0, 0]])
    (d,) = weak_directions(J, NAMES, [1.0, 3.0, 1.0, 1.0])
    assert "only the sum a + b" in d.text
    # a practically weak direction: a column 1e-3 as sensitive, noise σ = 1
    rng = np.random.default_rng(1)
    J = rng.standard_normal((100, 4))
    J[:, 3] *= 1e-3
    (w,) = weak_directions(J, NAMES, [1.0] * 4, sigma=1.0, max_rel_std=0.5)
    assert not w.structural and w.std > 0.5 and "d has no visible effect" in w.text
    assert weak_directions(rng.standard_normal((100, 4)), NAMES, [1.0] * 4) == []


def test_correlation_time():
    rng = np.random.default_rng(2)
    white = rng.standard_normal(20000)
    assert correlation_time([white]) < 1.2
    red = np.convolve(white, np.ones(10) / 10, mode="valid")  # correlated over ~10 samples
    assert 8 < correlation_time([red]) < 12
