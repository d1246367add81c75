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
from hardware.firmware.bindings import BLOCKS, Output, Params, declare_controller_abi

pytestmark = pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")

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


def make_params(control: ControlParams, block: str, dt: float, deformation: int = 1, **sens):
    """``fpic_params`` of the firmware's reals (fpic_jax.PARAMS): from ``control``, ``sens`` or the
    rig's defaults."""
    reals = {}
    for p in fpic_jax.PARAMS.firmware_reals():
        if p.name in control._fields:
            reals[p.name] = float(getattr(control, p.name))
        else:
            reals[p.name] = float(sens.get(p.name, p.default_for("dc-motor")))
    reals["dt"] = dt
    return Params(block=BLOCKS[block], deformation=deformation, H=int(control.H), **reals)


class Controller:
    def __init__(self, lib, params: Params):
        self.lib = lib
        self.h = lib.fpic_create(ctypes.byref(params))
        assert self.h >= 0, f"fpic_create returned {self.h}"

    def close(self):
        self.lib.fpic_destroy(self.h)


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


def run_rig(lib, controller, T=0.5, count=False, replay=False):
    """The rig scenario with the C++ controller: returns (rollout trajectory, C++ records).

    The controller reads the plant position in rad (quantised inside), or with ``count`` the
    integer encoder count (the board's input). The loop is closed (the Python plant driven by the
    C++ PWM) unless ``replay``: then the JAX rollout's plant positions are replayed, so the
    controller alone is compared, step by step.
    """
    loop, params = fpic_jax.motor_scenario(controller, "rotation", load="1", T=T)
    run = fpic_jax.rollout(loop, params)
    assert int(run.status) & int(fpic_jax.ERROR_MASK) == 0
    ref = run.trajectory
    xs = fpic_jax.step_inputs(loop, params)
    sens = params.sensing
    res = float(sens.resolution)
    ctl = Controller(
        lib,
        make_params(
            params.control,
            controller,
            loop.dt,
            f_c=float(sens.f_c),
            resolution=res,
            pwm_limit=float(params.plant.u_max),
        ),
    )
    integrate = jax.jit(
        lambda s, Q: fpic_jax.integrate(loop.plant, params.plant, s, Q, loop.dt, loop.substeps)
    )
    state = fpic_jax.PlantState(
        jnp.asarray(params.q0, jnp.float64), jnp.asarray(params.qd0, jnp.float64), jnp.zeros(1)
    )
    q_nom, qd_nom, qdd_nom = (np.asarray(a)[:, 0] for a in (xs.q_nom, xs.qd_nom, xs.qdd_nom))
    q_ref = np.asarray(ref.q)[:, 0]
    N = loop.n_steps
    out = Output()
    rec = {k: np.empty(N) for k in ("e", "Q", "qdd_def", "qdd_des", "angle")}
    for i in range(N):
        first = int(i == 0)
        q = q_ref[i] if replay else float(state.q[0])
        nominal = (q_nom[i], qd_nom[i], qdd_nom[i], first, out)
        if count:
            assert lib.fpic_step_count(ctl.h, int(np.round(q / res)), *nominal) == 0
        else:
            assert lib.fpic_step(ctl.h, q, *nominal) == 0
        if not replay:
            state = integrate(state, jnp.array([out.pwm]))
        assert out.status & 7 == 0
        for k, v in (("e", q_nom[i] - q), ("Q", out.pwm), ("qdd_def", out.qdd_def)):
            rec[k][i] = v
        rec["qdd_des"][i], rec["angle"][i] = out.qdd_des, out.angle
    ctl.close()
    return ref, rec


def rel_diffs(ref, rec):
    diffs = {}
    for name, got in rec.items():
        want = np.asarray(getattr(ref, name)).reshape(got.shape)
        diffs[name] = np.max(np.abs(got - want)) / max(np.max(np.abs(want)), 1e-300)
    return diffs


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
