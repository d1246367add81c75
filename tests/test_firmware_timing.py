"""The Cortex-M3 timing image and the fast variant (FixedSumController, fixed-point WSPD sum).

The image (hardware/firmware/timing) runs every variant × scalar × (block, H) over a fixed
scenario on qemu's mps2-an385 (Cortex-M3, -icount shift=0); its printed outputs must equal the
host build of the same program (to libm's last bits), and its timer ticks must convert to a
positive instruction count. No speed target here: bench/bench_firmware_timing.py reports it.
The fast variant's host build is driven against fpic_jax like the default controller
(tests/test_firmware_crosscheck.py). Skipped without g++ (and arm-none-eabi-g++ and
qemu-system-arm for the image).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import types

import numpy as np
import pytest

from hardware.firmware import build, timing
from hardware.firmware.bindings import Output, Params, declare_controller_abi
from tests.helpers_firmware import rel_diffs, run_rig

needs_gxx = pytest.mark.skipif(build.compiler() is None, reason="no host g++")
needs_image = pytest.mark.skipif(
    build.arm_compiler() is None or timing.qemu() is None or build.compiler() is None,
    reason="needs arm-none-eabi-g++, qemu-system-arm and g++",
)

#: ARM against host, same program: double to rounding, float to a few ulps of libm (measured
#: 1.6e-16 and 6.2e-8 relative to each signal's largest value).
IMAGE_RTOL = {"double": 1e-13, "float": 1e-6}
#: The fixed-point sum (Q11.20 samples) against the float64 JAX rollout, double build
#: (measured 1.2e-6 on e in closed loop, 4.6e-7 on PWM).
FIXED_F64_RTOL = 1e-5
#: float build of the fast variant: the float32 tolerances of the default controller
#: (measured 3.3e-5 replayed, 4.1e-5 closed, as the float default).
FIXED_F32_REPLAY_RTOL = 3e-4
FIXED_F32_LOOP_RTOL = 1e-3
KDIVERGED = 2


def rel(got, want):
    return np.max(np.abs(got - want), axis=0) / np.maximum(np.max(np.abs(want), axis=0), 1e-300)


@pytest.fixture(scope="module")
def host_runs(tmp_path_factory):
    exe = build.build_timing_host(tmp_path_factory.mktemp("timing_host"))
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return timing.parse(out)


@needs_image
@pytest.mark.parametrize("opt", build.IMAGE_OPTS)
@pytest.mark.slow
def test_image_under_qemu_matches_host(tmp_path_factory, host_runs, opt):
    elf = build.build_timing_image(tmp_path_factory.mktemp("timing_arm"), opt=opt)
    arm = timing.parse(timing.run_image(elf))
    assert set(arm.runs) == set(host_runs.runs) and len(arm.runs) == 12
    # the 25 MHz timer under -icount shift=0: 40 instructions per tick
    assert arm.instructions_per_tick == pytest.approx(40.0, rel=1e-3)
    for key, run in arm.runs.items():
        ref = host_runs.runs[key]
        d = rel(run.outputs, ref.outputs)
        assert np.all(d <= IMAGE_RTOL[run.scalar]), (key, d)
        assert np.array_equal(run.status, ref.status) and not run.status.any(), key
        assert run.steady_steps > 0 and np.all(run.ticks > 0), key
        assert run.instructions_per_step(arm.instructions_per_tick) > 1000, key
        assert not ref.ticks.any()  # the host has no timer
    # the fast variant computes the same thing (float: as close as float itself gets)
    for (variant, scalar, block, H), run in arm.runs.items():
        if variant == "fixed":
            ref = host_runs.runs[("reference", "double", block, H)]
            assert np.all(rel(run.outputs, ref.outputs) <= 1e-4), (scalar, block, H)


#: The application's duty, ARM against host: float libm (cosf/sinf of the trajectory) differs by
#: an ulp of q_nom ≈ 4π, which the gains Λλ ≈ 2400 make ≈ 5e-6 of the largest duty (measured).
APP_RTOL = 1e-4


@needs_image
@pytest.mark.parametrize("program", ["app", "app_fixed"])
@pytest.mark.slow
def test_app_tick_under_qemu_matches_host(tmp_path, program):
    """App<float> (core/app.hpp) on a fake board, with the float or the integer weighted sum
    (the DUE sketch's): START (trajectory, 2 s, telemetry every tick) runs the experiment
    through all 400 ticks on the Cortex-M3 as on the host, with the same duties (to float
    libm's ulps) and the same bytes sent, and every tick is timed."""
    arm = timing.parse(timing.run_image(build.build_timing_image(tmp_path, program=program)))
    out = subprocess.run(
        [str(build.build_timing_host(tmp_path, program=program))],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    host = timing.parse(out)
    assert arm.app is not None and host.app is not None and not arm.runs
    assert arm.app.running and host.app.running
    assert arm.app.bytes_sent == host.app.bytes_sent > 400 * 20  # telemetry at every tick
    assert len(arm.app.duty) == 400 and np.all(arm.app.duty[1:] != 0)
    d = np.max(np.abs(arm.app.duty - host.app.duty)) / np.max(np.abs(host.app.duty))
    assert d <= APP_RTOL, d
    assert np.all(arm.app.tick_ticks > 0) and arm.app.tick_instructions(40.0) > 1000
    assert not host.app.tick_ticks.any()


def load_fixed(tmp_path_factory, scalar):
    so = ctypes.CDLL(str(build.build_variant_library(tmp_path_factory.mktemp("fx"), scalar)))
    declare_controller_abi(so, "fpicx")
    assert so.fpicx_scalar_size() == {"double": 8, "float": 4}[scalar]
    # the names run_rig (tests/helpers_firmware.py) drives
    return types.SimpleNamespace(
        fpic_create=so.fpicx_create,
        fpic_destroy=so.fpicx_destroy,
        fpic_step=so.fpicx_step,
        fpic_step_count=so.fpicx_step_count,
    )


@needs_gxx
@pytest.mark.parametrize(
    "scalar, replay_rtol, closed_rtol",
    [
        ("double", FIXED_F64_RTOL, FIXED_F64_RTOL),
        ("float", FIXED_F32_REPLAY_RTOL, FIXED_F32_LOOP_RTOL),
    ],
)
@pytest.mark.slow
def test_fixed_variant_matches_jax(tmp_path_factory, scalar, replay_rtol, closed_rtol):
    lib = load_fixed(tmp_path_factory, scalar)
    replay = rel_diffs(*run_rig(lib, "wspd", count=True, replay=True))
    closed = rel_diffs(*run_rig(lib, "wspd", count=True))
    print(f"fixed {scalar} replay", {k: f"{v:.1e}" for k, v in replay.items()})
    print(f"fixed {scalar} closed", {k: f"{v:.1e}" for k, v in closed.items()})
    assert max(replay.values()) <= replay_rtol, replay
    assert max(closed.values()) <= closed_rtol, closed
    if scalar == "double":
        assert max(replay.values()) > 1e-12  # it really summed in fixed point


#: Over 2 s of closed loop (500 steps) any float difference may eventually move the plant a
#: count, so the long run is compared on its metrics: max |e| and RMS e (measured 7e-5, 1.3e-4).
FIXED_F32_METRIC_RTOL = 1e-3


@needs_gxx
@pytest.mark.slow
def test_fixed_variant_float_over_2s_keeps_the_metrics(tmp_path_factory):
    lib = load_fixed(tmp_path_factory, "float")
    ref, rec = run_rig(lib, "wspd", T=2.0, count=True)
    e_ref, e = np.asarray(ref.e)[:, 0], rec["e"]
    for name, f in (
        ("max|e|", lambda x: np.max(np.abs(x))),
        ("rms e", lambda x: np.sqrt(np.mean(x**2))),
    ):
        assert abs(f(e) - f(e_ref)) <= FIXED_F32_METRIC_RTOL * f(e_ref), (name, f(e), f(e_ref))


@needs_gxx
@pytest.mark.slow
def test_fixed_variant_flags_an_error_beyond_its_range(tmp_path_factory):
    """|e| beyond 2048 rad cannot be held in Q11.20: the sample is clipped and DIVERGED set."""
    lib = load_fixed(tmp_path_factory, "double")
    prm = Params(block=1, deformation=0, H=350, dt=0.004, Lambda=25.0, lam=95.0, p=1.0, eps=0.1)
    prm.lambda_a, prm.R, prm.qdd_max, prm.eps_rot = 1.0, 1e6, 255.0, 1e-12
    prm.f_c, prm.resolution, prm.pwm_limit = 15.0, 2 * np.pi / 2096, 1e12
    h = lib.fpic_create(ctypes.byref(prm))
    assert h >= 0
    out = Output()
    statuses = []
    for i, q_nom in enumerate([1.0, 2000.0, 1.0, 3000.0, 1.0]):
        assert lib.fpic_step_count(h, 0, q_nom, 0.0, 0.0, int(i == 0), ctypes.byref(out)) == 0
        statuses.append(out.status & KDIVERGED)
    assert statuses == [0, 0, 0, KDIVERGED, KDIVERGED]  # sticky until reset
    assert lib.fpic_step_count(h, 0, 1.0, 0.0, 0.0, 1, ctypes.byref(out)) == 0
    assert out.status & KDIVERGED == 0  # first step: reset
    lib.fpic_destroy(h)


@needs_gxx
def test_timing_parse_refuses_other_text():
    with pytest.raises(ValueError, match="not in the timing format"):
        timing.parse("run a b c 1 0000000000000000\nbogus\n")
    with pytest.raises(ValueError, match="no runs"):
        timing.parse("end\n")


def test_image_build_refuses_an_unknown_opt(tmp_path):
    with pytest.raises(ValueError, match="opt must be one of"):
        build.build_timing_image(tmp_path, opt="-O3")


@pytest.mark.skipif(build.arm_compiler() is None, reason=f"no {build.ARM_CXX} on PATH")
@pytest.mark.parametrize("defines", [(), ("FPIC_ENCODER_ISR",)], ids=["qdec", "pin-isr"])
@pytest.mark.slow
def test_due_sketch_compiles_against_the_stubs(tmp_path, defines):
    """The DUE sketch (staged with the core headers in src/fpic) compiles for the Cortex-M3
    with the SAM core's flags (C++17) against due/stubs/Arduino.h, needs no heap or C++ runtime
    and reaches the board through the Arduino/libsam calls the stubs declare."""
    objects = build.check_due_sketch(tmp_path, defines)
    assert [o.name for o in objects] == ["due.ino.o", "due_board.cpp.o"]
    assert sorted(p.name for p in (tmp_path / "due" / "src" / "fpic").iterdir()) == sorted(
        p.name for p in build.CORE.glob("*.hpp")
    )
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        return
    undefined = set()
    for obj in objects:
        undefined |= set(
            subprocess.run(
                [nm, "-u", "--format=just-symbols", str(obj)], capture_output=True, text=True
            ).stdout.split()
        )
    forbidden = re.compile(r"malloc|free|_Zn[wa]\w*|_Zd[la]\w*|__cxa_\w+")
    assert not [s for s in undefined if forbidden.fullmatch(s)]
    expected = ["analogWrite", "efc_perform_command", "micros", "SerialUSB"]
    expected += ["attachInterrupt"] if defines else ["PIO_Configure", "pmc_enable_periph_clk"]
    missing = [name for name in expected if not any(name in s for s in undefined)]
    assert not missing, (missing, sorted(undefined))
