"""Cross-check of the C++ firmware core (hardware/firmware/core) against the JAX core.

The host build (double) is driven through its C ABI with the same inputs as fpic_jax and must
give the same outputs: blocks and rotation to ~1e-12, the whole closed rig loop to 1e-9.
Skipped when there is no host ``g++``.
"""

from __future__ import annotations

import ctypes
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fpic_jax
from fpic_jax import BlockInput, ControlParams, ramp_gains
from hardware.firmware.bindings import declare_controller_abi
from tests.helpers_firmware import Controller, make_params, rel_diffs, run_rig

# slow: each module builds its own host library of the firmware (a few s of g++)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")]

H_MAX = 2000  # core/weights.hpp kMaxHistory (the rig: H ≤ 2000)


def load(tmp_path_factory, scalar):
    from hardware.firmware.build import build_host_library

    path = build_host_library(tmp_path_factory.mktemp(f"firmware_{scalar}"), scalar=scalar)
    so = declare_controller_abi(ctypes.CDLL(str(path)))
    d, i = ctypes.c_double, ctypes.c_int
    so.fpic_block_step.argtypes = [i, d, d, d, i, ctypes.POINTER(d)]
    so.fpic_block_step.restype = i
    so.fpic_rotate.argtypes = [d, d, d, d, d, d, ctypes.POINTER(d), ctypes.POINTER(d)]
    so.fpic_rotate.restype = i
    so.fpic_weights.argtypes = [d, d, i, ctypes.POINTER(d)]
    so.fpic_weights.restype = i
    assert so.fpic_scalar_size() == {"double": 8, "float": 4}[scalar]
    assert so.fpic_max_history() == H_MAX
    return so


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return load(tmp_path_factory, "double")


@pytest.fixture(scope="module")
def lib32(tmp_path_factory):
    return load(tmp_path_factory, "float")


def test_weights_match(lib):
    out = (ctypes.c_double * H_MAX)()
    for p, eps, H in [(1.0, 0.1, 350), (2.5, 0.3, 17), (0.0, 0.1, 1)]:
        assert lib.fpic_weights(p, eps, H, out) == 0
        ref = np.asarray(fpic_jax.forgetting_weights(p, eps, float(H), H_MAX))
        np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-13, atol=1e-16)
    assert lib.fpic_weights(1.0, 0.1, H_MAX + 1, out) != 0
    assert lib.fpic_weights(1.0, -0.1, 10, out) != 0


def jax_block_run(block_name, control, dt, e, ed, qdd_nom):
    block = fpic_jax.BLOCKS[block_name]
    aux = block.prepare(control, dt, H_MAX)

    def f(state, x):
        i, ei, edi, qn = x
        inp = BlockInput(ei[None], edi[None], jnp.zeros(1), jnp.zeros(1), qn[None], i, i == 0)
        state, qdd = block.step(ramp_gains(control, i), aux, state, inp, dt)
        return state, qdd[0]

    xs = (
        jnp.arange(len(e), dtype=jnp.int32),
        jnp.asarray(e),
        jnp.asarray(ed),
        jnp.asarray(qdd_nom),
    )
    _, qdd = jax.lax.scan(f, block.init(1, H_MAX, jnp.float64), xs)
    return np.asarray(qdd)


@pytest.mark.parametrize(
    "block_name, control",
    [
        ("wspd", ControlParams(Lambda=25.0, lam=95.0, p=1.0, H=350.0)),
        ("wspd", ControlParams(Lambda=12.0, lam=25.0, p=2.0, eps=0.2, H=40.0, ramp_steps=50.0)),
        ("pid", ControlParams(Lambda=15.0)),
        ("pid", ControlParams(Lambda=15.0, ramp_steps=30.0)),
    ],
)
def test_block_matches_jax(lib, block_name, control):
    dt = 0.004 if block_name == "wspd" else 0.0015
    rng = np.random.default_rng(0)
    n = 900  # more than two windows of H = 350
    e, ed, qn = rng.normal(0, 0.05, n), rng.normal(0, 0.5, n), rng.normal(0, 5.0, n)
    ref = jax_block_run(block_name, control, dt, e, ed, qn)
    ctl = Controller(lib, make_params(control, block_name, dt))
    got = np.empty(n)
    val = ctypes.c_double()
    for i in range(n):
        assert lib.fpic_block_step(ctl.h, e[i], ed[i], qn[i], int(i == 0), ctypes.byref(val)) == 0
        got[i] = val.value
    ctl.close()
    scale = np.max(np.abs(ref))
    assert np.max(np.abs(got - ref)) <= 1e-12 * scale, np.max(np.abs(got - ref)) / scale


def test_rotation_matches_jax(lib):
    rng = np.random.default_rng(1)
    rot = jax.jit(fpic_jax.rotate)
    oc, angle = ctypes.c_double(), ctypes.c_double()
    worst = 0.0
    cases = [
        (*rng.normal(0, 200, 3), 1e6, lam, 1e-12) for lam in (1.0, 0.06, 0.5) for _ in range(60)
    ]
    cases += [(*rng.normal(0, 5, 3), 20.0, 1.0, 1e-12) for _ in range(40)]  # norms near R
    cases += [(3.0, 3.0, -2.0, 1e6, 1.0, 1e-12), (0.0, 0.0, 0.0, 1e6, 1.0, 1e-12)]  # A ∥ B, zero
    for A, B, C, R, lam, eps_rot in cases:
        ref_oc, ref_angle, ref_exc = rot(
            jnp.array([A]), jnp.array([B]), jnp.array([C]), R, lam, eps_rot
        )
        exc = lib.fpic_rotate(A, B, C, R, lam, eps_rot, ctypes.byref(oc), ctypes.byref(angle))
        assert bool(exc) == bool(ref_exc), (A, B, C, R)
        d_oc = abs(oc.value - float(ref_oc[0])) / max(1.0, abs(float(ref_oc[0])))
        d_angle = abs(angle.value - float(ref_angle))
        worst = max(worst, d_oc, d_angle)
    assert worst <= 1e-12, worst
    # the guard: |A| ≥ R flags, and the result stays finite
    assert lib.fpic_rotate(30.0, 1.0, 1.0, 20.0, 1.0, 1e-12, ctypes.byref(oc), None) == 1
    assert np.isfinite(oc.value)


@pytest.mark.parametrize("controller", ["wspd", "pid"])
def test_closed_loop_matches_rollout(lib, controller):
    diffs = rel_diffs(*run_rig(lib, controller))
    print(controller, {k: f"{v:.2e}" for k, v in diffs.items()})
    assert max(diffs.values()) <= 1e-9, diffs


def test_count_input_matches_rollout(lib):
    """The integer-count entry point is the same controller as the position one, in double."""
    diffs = rel_diffs(*run_rig(lib, "pid", count=True))
    assert max(diffs.values()) <= 1e-9, diffs


#: float32 tolerance (the DUE's type), relative to each signal's largest value over the run.
F32_REPLAY_RTOL = 3e-4
F32_LOOP_RTOL = 1e-3


@pytest.mark.parametrize("controller", ["wspd", "pid"])
def test_float32_controller(lib32, controller):
    """float32 core against the float64 JAX rollout: step by step on replayed encoder counts,
    and in closed loop over 0.5 s, both from integer counts (a float32 position rounded to counts
    can land a count off near a boundary, which the backward differences amplify by 1/δt²; a
    longer closed loop eventually drifts a count too)."""
    replay = rel_diffs(*run_rig(lib32, controller, count=True, replay=True))
    closed = rel_diffs(*run_rig(lib32, controller, count=True))
    print(controller, "replay", {k: f"{v:.1e}" for k, v in replay.items()})
    print(controller, "closed", {k: f"{v:.1e}" for k, v in closed.items()})
    assert max(replay.values()) <= F32_REPLAY_RTOL, replay
    assert max(closed.values()) <= F32_LOOP_RTOL, closed
    assert max(replay.values()) > 1e-9  # it really ran in float32
