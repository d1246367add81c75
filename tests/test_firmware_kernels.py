"""The firmware core's kernels (core/kernel.hpp): the soe sum and free taps, against the
definition of the weighted sum in NumPy (and the paper's exact kernel at H = 2000 against JAX).

- double core (``fpic_create_kernel``), block level: soe and taps equal Σ_{ℓ<H} C_ℓ x_{t−ℓ}
  (history padded with the first sample) to rounding, at H = 350 and 2000, rates up to 1;
- bad kernels are refused (rate outside (0, 1], non-finite weight, K > 32, negative taps,
  M > H, taps summing to 0);
- the board's build (float, integer ring, double soe state) keeps the soe kernel as close to the
  double core as the float exact controller is (the accuracy target of issue 12); a float soe
  state does not (measured, printed).
Skipped without g++.
"""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest
from scipy.optimize import nnls

import fpic_jax
from hardware.firmware import build
from hardware.firmware.bindings import BLOCKS, Output, Params, declare_controller_abi

# slow: each module builds its own host library of the firmware (a few s of g++)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")]

D, I, PD = ctypes.c_double, ctypes.c_int, ctypes.POINTER(ctypes.c_double)
H_MAX = 2000
K_MAX = 64


def _declare(lib, prefix):
    declare_controller_abi(lib, prefix)
    f = getattr(lib, f"{prefix}_create_kernel")
    f.argtypes = [ctypes.POINTER(Params), I, I, PD, PD]
    f.restype = I
    return lib


@pytest.fixture(scope="module")
def libs():
    """double core, the board's build (float, FixedSumController, double soe state), and the
    float core (Controller<float>) with the double and with a float soe state; built into the
    firmware cache (hardware.firmware.bindings.cache_dir: shared with the other tests, rebuilt
    when the sources change)."""
    from hardware.firmware.bindings import cache_dir

    d = cache_dir()

    def core_lib(scalar, extra=()):
        if not extra:
            path = build.build_host_library(d, scalar)
        else:
            flags = (*build.FLAGS, *extra)
            name = f"libfpic_core_{scalar}_soe_float_state_{build.source_hash(scalar, flags)}.so"
            path = build._compile(build.compiler(), flags, scalar, d / name)
        lib = _declare(ctypes.CDLL(str(path)), "fpic")
        lib.fpic_block_step.argtypes = [I, D, D, D, I, PD]
        lib.fpic_block_step.restype = I
        return lib

    core = core_lib("double")
    core.fpic_tick_seconds.argtypes = [I, I, I]
    core.fpic_tick_seconds.restype = D
    assert core.fpic_max_history() == H_MAX
    board = _declare(ctypes.CDLL(str(build.build_variant_library(d, "float"))), "fpicx")
    return core, board, core_lib("float"), core_lib("float", ("-DFPIC_SOE_STATE=float",))


def params(H, Lambda=25.0, lam=95.0, dt=0.004, p=1.0, eps=0.1):
    reals = {q.name: float(q.default_for("dc-motor")) for q in fpic_jax.PARAMS.firmware_reals()}
    reals.update(dt=dt, Lambda=Lambda, lam=lam, p=p, eps=eps, ramp_steps=0.0,
                 resolution=float(fpic_jax.SensingParams().resolution), pwm_limit=255.0)
    return Params(block=BLOCKS["wspd"], deformation=0, H=int(H), **reals)


def arr(x):
    x = np.ascontiguousarray(x, dtype=np.float64)
    return x, x.ctypes.data_as(PD)


def create(lib, prefix, prm, kind, a=(), b=()):
    a, pa = arr(a if len(a) else [0.0])
    b, pb = arr(b if len(b) else [0.0])
    n = 0 if kind == 0 else len(a)
    return getattr(lib, f"{prefix}_create_kernel")(ctypes.byref(prm), kind, n, pa, pb)


def fit_soe(p, eps, H, K):
    """Rates on a log grid of decay rates (and r = 1), weights by NNLS on the paper's weights
    (a stand-in for fpic_jax's fit: the tests need a realistic set, not the best one)."""
    s = np.concatenate([[0.0], np.geomspace(0.1 / H, 3.0, K - 1)])
    r = np.exp(-s)
    ell = np.arange(H)
    c = np.exp(-p * (np.log(eps + ell) - np.log(eps)))
    A = r[None, :] ** ell[:, None]
    w, _ = nnls(A / c[:, None], np.ones(H), maxiter=100 * K)  # relative error
    return r, w


def soe_taps(r, w, H):
    ell = np.arange(H)[:, None]
    C = (w * r**ell).sum(axis=1)
    return C / C.sum()


def windowed(x, C):
    """Σ_{ℓ<H} C_ℓ x_{t−ℓ}, x_k = x_0 for k < 0; x: (n,), C: (H,)."""
    H = len(C)
    padded = np.concatenate([np.full(H - 1, x[0]), x])
    return np.array([C @ padded[t + H - 1 :: -1][:H] for t in range(len(x))])


def block_run(core, h, e, ed, qn):
    out, val = np.empty(len(e)), ctypes.c_double()
    for i in range(len(e)):
        assert core.fpic_block_step(h, e[i], ed[i], qn[i], int(i == 0), ctypes.byref(val)) == 0
        out[i] = val.value
    return out


def block_reference(C, e, ed, qn, Lambda=25.0, lam=95.0, dt=0.004):
    se, sed = windowed(e, C), windowed(ed, C)
    return qn + (lam + Lambda) * (ed - Lambda * dt * sed) + Lambda * lam * (e - Lambda * dt * se)


def signals(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.004
    e = 0.05 * np.sin(2.1 * t) + rng.normal(0, 0.01, n)
    return e, rng.normal(0, 0.5, n), rng.normal(0, 5.0, n)


@pytest.mark.parametrize("H, K", [(350, 12), (2000, 20)])
def test_soe_block_matches_definition(libs, H, K):
    core = libs[0]
    r, w = fit_soe(1.0, 0.1, H, K)
    r[1] = 1.0 - 1e-5  # a rate as close to 1 as a fit gives
    n = H + 400
    e, ed, qn = signals(n)
    h = create(core, "fpic", params(H), 1, r, w)
    assert h >= 0
    got = block_run(core, h, e, ed, qn)
    core.fpic_destroy(h)
    want = block_reference(soe_taps(r, w, H), e, ed, qn)
    err = np.max(np.abs(got - want)) / np.max(np.abs(want))
    assert err <= 1e-11, err


@pytest.mark.parametrize("H, M", [(2000, 2000), (350, 37)])
def test_taps_block_matches_definition(libs, H, M):
    core = libs[0]
    rng = np.random.default_rng(3)
    taps = rng.uniform(0.0, 1.0, M).astype(np.float32).astype(np.float64)  # f32 on the wire
    e, ed, qn = signals(M + 300, seed=1)
    h = create(core, "fpic", params(H), 2, taps)
    assert h >= 0
    got = block_run(core, h, e, ed, qn)
    core.fpic_destroy(h)
    want = block_reference(taps / taps.sum(), e, ed, qn)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


def test_paper_kernel_at_2000_matches_jax_weights(libs):
    core = libs[0]
    core.fpic_weights.argtypes = [D, D, I, PD]
    out = (ctypes.c_double * H_MAX)()
    assert core.fpic_weights(1.0, 0.1, 2000, out) == 0
    ref = np.asarray(fpic_jax.forgetting_weights(1.0, 0.1, 2000.0, H_MAX))
    np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-13, atol=1e-16)
    # the paper kernel through the kernel entry is the plain controller
    e, ed, qn = signals(2300, seed=2)
    h = create(core, "fpic", params(2000), 0)
    got = block_run(core, h, e, ed, qn)
    core.fpic_destroy(h)
    want = block_reference(ref, e, ed, qn)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


@pytest.mark.parametrize(
    "kind, a, b, H",
    [
        (1, [0.0, 0.5], [1.0, 1.0], 100),  # rate 0
        (1, [1.5], [1.0], 100),  # rate > 1
        (1, [0.9, 0.5], [np.nan, 1.0], 100),  # weight not finite
        (1, [0.9] * (K_MAX + 1), [1.0] * (K_MAX + 1), 100),  # K > 64
        (1, [0.9, 0.5], [1.0, -10.0], 100),  # Z ≤ 0
        (2, [1.0, -0.5, 1.0], [], 100),  # a negative tap
        (2, [1.0] * 11, [], 10),  # M > H
        (2, [0.0, 0.0], [], 10),  # sum 0
        (0, [], [], H_MAX + 1),  # H beyond the ring
    ],
)
def test_bad_kernels_refused(libs, kind, a, b, H):
    core = libs[0]
    prm = params(min(H, H_MAX))
    prm.H = H
    assert create(core, "fpic", prm, kind, a, b) == -1


def replay(lib, prefix, prm, kind, a=(), b=(), n=20000, seed=5):
    """The whole controller (sensing, WSPD, rotation) replayed on a lagging, noisy trajectory:
    q̈^Des per step."""
    h = create(lib, prefix, prm, kind, a, b)
    assert h >= 0
    rng = np.random.default_rng(seed)
    t = np.arange(n) * prm.dt
    q_nom = 4 * np.pi * np.cos(0.2 * np.pi * t)
    qd_nom = -4 * np.pi * 0.2 * np.pi * np.sin(0.2 * np.pi * t)
    qdd_nom = -4 * np.pi * (0.2 * np.pi) ** 2 * np.cos(0.2 * np.pi * t)
    q = 4 * np.pi * np.cos(0.2 * np.pi * (t - 0.02)) + rng.normal(0, 0.003, n)
    res = prm.resolution
    step = getattr(lib, f"{prefix}_step_count")
    out, got = Output(), np.empty(n)
    for i in range(n):
        assert step(h, int(round(q[i] / res)), q_nom[i], qd_nom[i], qdd_nom[i], int(i == 0),
                    out) == 0
        got[i] = out.qdd_des
    getattr(lib, f"{prefix}_destroy")(h)
    return got


def rel(got, want):
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


def test_board_soe_as_accurate_as_float_exact(libs):
    """80 s at δt = 4 ms (20 000 steps, 10 windows of H = 2000): the board's soe (float
    controller, integer ring as the delay line, double state) against the double core's soe,
    as close as the board's exact sum is to the double exact sum at the rig's H = 350."""
    core, board = libs[:2]
    H = 2000
    r, w = fit_soe(1.0, 0.1, H, 20)
    r[1] = 1.0 - 1e-5
    prm = params(H)
    soe = rel(replay(board, "fpicx", prm, 1, r, w), replay(core, "fpic", prm, 1, r, w))
    exact = rel(replay(board, "fpicx", params(350), 0), replay(core, "fpic", params(350), 0))
    print(f"q̈Des, board vs double core: soe H=2000 {soe:.2e}, exact H=350 {exact:.2e}")
    assert soe <= max(exact, 1e-6) * 3, (soe, exact)
    assert soe <= 3e-4  # the float controller's replay tolerance (test_firmware_crosscheck)


def test_float_state_drifts(libs):
    """Why the state is double: a float state (its rates rounded to float first, r^H, G and Z
    from the rounded rates, as fpic_jax rounds them to the working dtype) accumulates float
    rounding in sums of order H·x: 6.8e-6 relative at r = 1 − 1e-4, H = 2000 (12 000 steps),
    where the double state stays at the float output's rounding (1.9e-6 here), for 18 % less
    work per term only (583 against 707 instructions, -Os). Block level, float core, ė = x,
    e = 0: the sum recovered from q̈^Des."""
    f32, f32_float_state = libs[2:]
    H, n, L, lam, dt = 2000, 12000, 25.0, 95.0, 0.004
    x = 1.0 + np.random.default_rng(0).normal(0, 0.1, n)
    r, w = np.array([1.0 - 1e-4, 0.99]), np.array([1.0, 1.0])
    exact = windowed(x, soe_taps(r, w, H))
    errs = []
    for lib in (f32, f32_float_state):
        h = create(lib, "fpic", params(H), 1, r, w)
        out = block_run(lib, h, np.zeros(n), x, np.zeros(n))
        lib.fpic_destroy(h)
        errs.append(np.max(np.abs((x - out / (lam + L)) / (L * dt) - exact)))
    print(f"sum error, double state {errs[0]:.2e}, float state {errs[1]:.2e}")
    assert errs[0] <= 3e-6 and errs[1] > 2 * errs[0], errs


def test_cost_model(libs):
    """The cost model: soe's tick independent of H, the exact one growing with H."""
    core = libs[0]
    assert core.fpic_tick_seconds(1, 20, 350) == core.fpic_tick_seconds(1, 20, 2000)
    assert core.fpic_tick_seconds(0, 0, 2000) > core.fpic_tick_seconds(0, 0, 350)
    assert core.fpic_tick_seconds(2, 37, 2000) == core.fpic_tick_seconds(0, 0, 37)


def test_soe_block_matches_jax(libs):
    """The WSPD block with fpic_jax's soe kernel (``WSPD(kernel=Soe(16))``, H = 350, 900 steps,
    ramped gains) against the double core given that kernel's set (``Soe(16).terms`` on p, ε,
    H: what the host sends): the same q̈^Des to 1e-12, as the exact blocks are."""
    import jax
    import jax.numpy as jnp

    core = libs[0]
    K, dt, n = 16, 0.004, 900
    control = fpic_jax.ControlParams(Lambda=12.0, lam=25.0, p=2.0, eps=0.2, H=350.0,
                                     ramp_steps=50.0)
    block = fpic_jax.with_kernel(fpic_jax.BLOCKS["wspd"], fpic_jax.Soe(K))
    aux = block.prepare(control, dt, H_MAX)
    e, ed, qn = signals(n, seed=7)

    def f(state, x):
        i, ei, edi, q = x
        inp = fpic_jax.BlockInput(ei[None], edi[None], jnp.zeros(1), jnp.zeros(1), q[None], i,
                                  i == 0)
        state, qdd = block.step(fpic_jax.ramp_gains(control, i), aux, state, inp, dt)
        return state, qdd[0]

    xs = (jnp.arange(n, dtype=jnp.int32), jnp.asarray(e), jnp.asarray(ed), jnp.asarray(qn))
    want = np.asarray(jax.lax.scan(f, block.init(1, H_MAX, jnp.float64), xs)[1])
    r, w, _ = fpic_jax.Soe(K).terms(fpic_jax.PowerLaw(control.p, control.eps, control.H))
    prm = params(350, Lambda=12.0, lam=25.0, p=2.0, eps=0.2)
    prm.ramp_steps = 50.0
    h = create(core, "fpic", prm, 1, np.asarray(r), np.asarray(w))
    assert h >= 0
    got = block_run(core, h, e, ed, qn)
    core.fpic_destroy(h)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


@pytest.mark.skipif(build.arm_compiler() is None or shutil.which("qemu-system-arm") is None,
                    reason="needs arm-none-eabi-g++ and qemu-system-arm")
def test_soe_tick_does_not_grow_with_H(tmp_path):
    """qemu counts of the DUE's controller (timing/kernels_main.cpp, -Os): soe's step at
    H = 2000 within 5 % of H = 350 (soft-float timing depends on the values), the exact one's
    growing by ~10 instructions a weight, and the cost model above every measured tick."""
    from hardware.firmware import timing
    from hardware.params_table import RigKernel, tick_seconds

    t = timing.parse(timing.run_image(build.build_timing_image(tmp_path, "-Os", "kernels")))
    per = t.instructions_per_tick
    n = {(v, H): run.instructions_per_step(per) for (v, _, _, H), run in t.runs.items()}
    for K in (8, 16, 32):
        assert abs(n[f"soe{K:02d}", 2000] / n[f"soe{K:02d}", 350] - 1) < 0.05, K
    slope = (n["exact", 2000] - n["exact", 350]) / 1650
    assert 5 < slope < 11, slope
    app_overhead = 7100  # App.tick − the controller's step at H = 350 (bench: 7 026)
    for (v, H), instr in n.items():
        k = RigKernel() if v == "exact" else RigKernel("soe", (0.5,) * int(v[3:]),
                                                       (1.0,) * int(v[3:]))
        model = tick_seconds(k, H) * 84e6 / 2  # instructions
        assert model >= instr + app_overhead, (v, H, model, instr)
