"""The speed bench's native C++ anchor (bench/native/anchor.cpp) compiles and runs fpic_jax's loops.

Not a timing test: the anchor must build with the bench's flags (-O3 -march=native, -Werror)
and follow JAX on the same scenario, e to ≤ 1e-12 rad on the PUMA loop (measured 2.2e-16, exact
and soe, at 10 s) and ≤ 1e-10 rad on the motor rig loop (measured 3.5e-13 at 20 s: libm and
FMA contraction in the plant, through the encoder's quantisation), one set and a batch. Skipped
without a host g++. The end-to-end cases (soe, the motor, a threaded batch) are slow.
"""

from __future__ import annotations

import shutil

import jax
import numpy as np
import pytest

import fpic_jax as fj
from bench import native_anchor as na

pytestmark = pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")

roll = jax.jit(fj.rollout, static_argnums=0)


@pytest.fixture(scope="module")
def lib():
    """The anchor as the bench builds it (its cache: rebuilt only when a source changes, so
    the fast loop pays the ~4 s compile once)."""
    return na.load()


def test_puma_exact_follows_jax(lib):
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.3)  # 300 steps > H = 200
    e = np.asarray(roll(loop, params).trajectory.e)
    a = na.puma(lib, loop, params)
    assert a["status"] == 0 and a["step"] == loop.n_steps
    assert np.max(np.abs(a["e"] - e)) <= 1e-12
    assert a["mean_abs_e"] == pytest.approx(np.mean(np.abs(e)), rel=1e-12)


def test_unavailable_without_a_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("CXX", "no-such-compiler")
    monkeypatch.setenv(na.CACHE_ENV, str(tmp_path))
    with pytest.raises(na.AnchorUnavailable, match="no host C\\+\\+ compiler"):
        na.build()


def test_refuses_a_kernel_it_lacks():
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.01, kernel="taps")
    with pytest.raises(ValueError, match="kernel must be one of exact, soe"):
        na.puma_config(loop, params)


@pytest.mark.slow
def test_puma_soe_and_a_threaded_batch_follow_jax(lib):
    loop, params = fj.puma_scenario("wspd", "rotation", T=0.3, kernel="soe")
    e = np.asarray(roll(loop, params).trajectory.e)
    assert np.max(np.abs(na.puma(lib, loop, params)["e"] - e)) <= 1e-12
    c = params.control
    control_b = c._replace(Lambda=np.array([10.0, 12.0, 14.0]), p=np.array([1.0, 2.0, 3.0]))
    batch = na.puma_call(lib, loop, params, control_b, threads=2)()
    for b in range(3):
        pb = params._replace(control=c._replace(Lambda=control_b.Lambda[b], p=control_b.p[b]))
        eb = np.asarray(roll(loop, pb).trajectory.e)
        assert batch["status"][b] == 0
        assert batch["mean_abs_e"][b] == pytest.approx(np.mean(np.abs(eb)), rel=1e-10)


@pytest.mark.slow
def test_motor_rig_loop_follows_jax(lib):
    loop, params = fj.motor_scenario("wspd", "rotation", load="1", T=2.0)  # 500 steps > H
    out = roll(loop, params)
    a = na.motor(lib, loop, params)
    assert a["status"] == 0
    assert np.max(np.abs(a["e"] - np.asarray(out.trajectory.e))) <= 1e-10
    Q = np.asarray(out.trajectory.Q)
    assert np.max(np.abs(a["Q"] - Q)) <= 1e-9 * np.max(np.abs(Q))
