"""The ARM build of the firmware on qemu's mps2-an385 (hardware/firmware/qemu_rig/), its UART on
a pseudo-terminal, driven by the real host tools: RigClient (handshake, SET/COMMIT/GET, a refused
SET, experiments to END, STOP, the watchdog) and ``fpic rig export``/``run``; its telemetry
against the same float build of the controller on the host (``FirmwareExperiment`` with
``load_library(variant="due")``). Skipped without ``qemu-system-arm`` or ``arm-none-eabi-g++``
(the host comparison also needs ``g++``).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import time

import numpy as np
import pytest

import fpic_jax as fj
from hardware.client import RigClient, RigRefused
from hardware.emulator import RigEmulator
from hardware.firmware import build
from hardware.messages import Flag
from hardware.params_table import SCHEMA, schema_hash, values_hash
from tests.helpers import export_and_run

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-g++") is None,
        reason="needs qemu-system-arm and arm-none-eabi-g++",
    ),
]
needs_gxx = pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")

TIMEOUT = 2.0  # s per reply (qemu's pty backend takes up to 1 s to notice a reopened pty)
RESOLUTION = 2 * math.pi / 2096
NAMES = [p.name for p in SCHEMA]
DEFAULTS = {p.name: float(p.default) for p in SCHEMA}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from hardware.firmware.qemu_rig import QemuRig

    with QemuRig(load="1", out_dir=tmp_path_factory.mktemp("qemu_rig")) as r:
        yield r
    assert not r.alive


@pytest.fixture(scope="module")
def due_lib():
    if shutil.which("g++") is None:
        pytest.skip("no host g++")
    from hardware.firmware.bindings import load_library

    return load_library(variant="due")


def _reference(values, experiment, duration, lib):
    """The host run of the same float controller (FixedSumController<float>) on MotorPlant."""
    from hardware.rig_model import FirmwareExperiment

    exp = FirmwareExperiment(values, experiment, duration, "1", lib=lib)
    out = []
    try:
        while not exp.done:
            out += exp.advance()
    finally:
        exp.close()
    return out


def test_plant_constants_are_fpic_jax_motor_params():
    text = (build.QEMU_RIG / "plant.hpp").read_text()
    body = re.search(r"return \{(.*?)\};", text, re.S).group(1)
    items = [s.strip() for s in body.split(",")]
    fields = list(fj.motor_params("none")._asdict())
    assert len(items) == len(fields) == 21
    for load, flag in build.QEMU_RIG_LOADS.items():
        want = {k: float(v) for k, v in fj.motor_params(load)._asdict().items()}
        for name, item in zip(fields, items, strict=True):
            if name == "D_s":  # "load == 1 ? 1611.0 : load == 2 ? 822.0 : 0.0"
                by_load = dict(re.findall(r"load == (\d) \? ([\d.]+)", item))
                got = float(by_load.get(str(flag), item.rsplit(":", 1)[1]))
            else:
                got = float(item)
            assert got == want[name], (load, name)
    assert 4 * math.pi == float(fj.motor_scenario("wspd", "rotation", T=0.1)[1].q0[0])


def test_build_is_cached_and_loads_checked(tmp_path):
    from hardware.firmware.qemu_rig import QemuRig

    a = build.build_qemu_rig_image(tmp_path, "none")
    assert build.build_qemu_rig_image(tmp_path, "none") == a
    b = build.build_qemu_rig_image(tmp_path, "2")
    assert a != b and a.read_bytes()[:4] == b"\x7fELF"
    with pytest.raises(ValueError, match="load must be one of"):
        build.build_qemu_rig_image(tmp_path, "3")
    nm = shutil.which("arm-none-eabi-nm")
    if nm is not None:  # no heap, no exceptions
        symbols = subprocess.run([nm, str(a)], capture_output=True, text=True, check=True).stdout
        names = {line.split()[-1] for line in symbols.splitlines() if line.strip()}
        assert not {n for n in names if re.match(r"(malloc|free|_sbrk|__cxa_|_Unwind_)", n)}
    with QemuRig(image=b) as r, RigClient(r.port, timeout=TIMEOUT) as c:  # Load 2 boots too
        c.start("setpoints", 0.4, decimation=10)
        end = list(c.telemetry())[-1]
    assert end.flags == Flag.END and end.step == 99 and abs(end.e) < math.pi / 4


def test_handshake_set_commit_get(rig, tmp_path):
    emulator = RigEmulator(str(tmp_path / "eeprom.bin"))  # the Python rig's HELLO, not opened
    with RigClient(rig.port, timeout=TIMEOUT) as c:
        assert c.hello.schema_hash == schema_hash(SCHEMA) and c.schema == SCHEMA
        emulator.session = c.hello.session  # the session this HELLO opened (a token)
        assert c.hello.pack() == emulator._hello()  # byte for byte
        c.set("Lambda", 30.0)
        c.set("lam", 60.0)
        values = dict(DEFAULTS, Lambda=30.0, lam=60.0)
        assert c.commit() == values_hash(SCHEMA, [values[n] for n in NAMES])
        assert c.get() == values
        with pytest.raises(RigRefused) as exc:
            c.set("H", 2400)
        assert exc.value.param == "H"
        assert exc.value.reason == "H must be in [1, 2000] steps, got 2400"
        assert (c.save(), c.save(), c.load()) == (0, 1, 1)
        for n in ("Lambda", "lam"):  # back to the defaults for the next tests
            c.set(n, DEFAULTS[n])
        c.commit()
        assert c.get() == DEFAULTS


def _compare(samples, ref, measured=""):
    """qemu's telemetry against the host float build's: step by step over the first 0.5 s,
    max and mean |e| over the run. Exact agreement is not expected: the App computes the
    reference in float with newlib's sinf/cosf, the host run takes fpic_jax's (double, cast by
    the ABI), and the plant's sin/cos/tanh are newlib's on the ARM and glibc's on the host; the
    last-bit differences change the PWM by ~1e-5 of its range until, at a quantisation boundary,
    one encoder count flips (measured at the defaults: counts identical for the first 525 steps,
    e within 9.5e-7 rad — one float32 ulp of q near 4π — and PWM within 2.2e-5 of its largest
    value; with Lambda 30, lam 80, H 200: one count flips at step 112)."""
    assert [s.step for s in samples] == [s.step for s in ref]
    got = {f: np.array([getattr(s, f) for s in samples]) for f in ("q", "e", "pwm")}
    want = {f: np.array([getattr(s, f) for s in ref]) for f in ("q", "e", "pwm")}
    k = int(0.5 / 0.004)
    dc = np.round(got["q"][:k] / RESOLUTION) - np.round(want["q"][:k] / RESOLUTION)
    assert np.abs(dc).max() <= 1  # at most one count apart
    first = int(np.argmax(dc != 0)) if dc.any() else k  # the first step a count differs
    assert first >= 25, first
    np.testing.assert_allclose(got["e"][:first], want["e"][:first], rtol=0, atol=1e-5)
    np.testing.assert_allclose(got["e"][:k], want["e"][:k], rtol=0, atol=RESOLUTION + 1e-5)
    pwm_scale = np.abs(want["pwm"]).max()
    assert np.abs(got["pwm"][:first] - want["pwm"][:first]).max() <= 1e-3 * pwm_scale
    assert [s.flags for s in samples[:first]] == [s.flags for s in ref[:first]]
    _stats_agree(got["e"], want["e"])
    return first


def _stats_agree(e, e_ref):
    """max |e| within one count and 1 %, mean |e| within 2 % (a flipped count moves single
    samples by one count: e.g. a 1 s run at Lambda 30, lam 80, H 200 gives max |e| 0.08106 vs
    0.07806 rad, one count; mean |e| 0.03836 vs 0.03844)."""
    a, b = np.abs(e).max(), np.abs(e_ref).max()
    assert abs(a - b) <= RESOLUTION + 0.01 * b, ("max", a, b)
    a, b = np.abs(e).mean(), np.abs(e_ref).mean()
    assert abs(a - b) <= 0.02 * b, ("mean", a, b)


def test_trajectory_matches_the_host_float_build(rig, due_lib):
    with RigClient(rig.port, timeout=TIMEOUT) as c:
        values = c.get()
        c.start("trajectory", 2.0, decimation=1)
        samples = list(c.telemetry())
        c.start("trajectory", 2.0, decimation=1)  # homed again: the same run
        again = list(c.telemetry())
    assert [s.step for s in samples] == list(range(500))
    assert samples[-1].flags == Flag.END
    assert again == samples
    ref = _reference(values, "trajectory", 2.0, due_lib)
    _compare(samples, ref)  # measured over 2 s: max|e| 0.085922 vs 0.085923, mean 0.038875
    assert np.abs([s.e for s in samples]).max() < 0.1


def test_the_45_s_trajectory_agrees_on_the_metrics(rig, due_lib):
    with RigClient(rig.port, timeout=TIMEOUT) as c:
        values = c.get()
        t0 = time.monotonic()
        c.start("trajectory", 45.0, decimation=10)
        samples = list(c.telemetry())  # ≈ 2.4 s here: heartbeats keep the watchdog fed
        wall = time.monotonic() - t0
    assert samples[-1].flags == Flag.END and samples[-1].step == 11249
    assert [s.step for s in samples] == list(range(0, 11250, 10)) + [11249]
    ref = _reference(values, "trajectory", 45.0, due_lib)
    e_ref = np.array([ref[s.step].e for s in samples])
    # measured (every step): max |e| 0.099485 vs 0.099477 rad, mean |e| 0.047463 vs 0.047491
    _stats_agree(np.array([s.e for s in samples]), e_ref)
    assert wall < 45.0  # virtual time: faster than the wall clock


def test_stop_with_heartbeats_and_the_watchdog_without(rig):
    with RigClient(rig.port, timeout=TIMEOUT) as c:
        c.start("setpoints", 600.0, decimation=50)
        t0 = time.monotonic()
        seen = []
        for s in c.telemetry():  # heartbeats every 0.1 s keep the (wall-clock) watchdog fed
            seen.append(s)
            if time.monotonic() - t0 > 1.2:
                break
        assert seen[-1].flags & Flag.END == 0
        c.stop()
        end = list(c.telemetry())[-1]
        assert end.flags & Flag.STOPPED and end.flags & Flag.END
        assert end.flags & Flag.WATCHDOG == 0 and end.step >= seen[-1].step
        c.start("setpoints", 600.0, decimation=500)
        t0 = time.monotonic()
        end = list(c.telemetry(heartbeat=False))[-1]
        assert end.flags & Flag.WATCHDOG and end.flags & Flag.END
        assert 0.45 <= time.monotonic() - t0 < 3.0  # watchdog_ms = 500 of wall time


@needs_gxx
def test_fpic_rig_export_and_run_through_the_cli(rig, due_lib, tmp_path, capsys):
    d = export_and_run(rig.port, tmp_path, capsys)
    assert len(d["t"]) == 250 and d["step"][-1] == 249
    with RigClient(rig.port, timeout=TIMEOUT) as c:
        values = c.get()
    assert (values["Lambda"], values["lam"], values["H"]) == (30.0, 80.0, 200.0)
    ref = _reference(values, "trajectory", 1.0, due_lib)
    e_ref = np.array([s.e for s in ref])
    k = int(0.5 / 0.004)
    np.testing.assert_allclose(d["e"][:k], e_ref[:k], rtol=0, atol=RESOLUTION + 1e-5)
    _stats_agree(np.asarray(d["e"]), e_ref)


_FPIC = "import sys; from fpic_jax.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize(
    "launcher, stop",
    [
        (["-m", "hardware.firmware.qemu_rig", "--image", "{image}"], "SIGINT"),
        (["-c", _FPIC, "rig", "emulate", "--controller", "qemu", "--load", "1"], "SIGTERM"),
    ],
    ids=["python -m hardware.firmware.qemu_rig", "fpic rig emulate --controller qemu"],
)
def test_launchers_print_the_port_serve_and_stop_on_a_signal(rig, launcher, stop):
    import os
    import signal
    import sys

    cmd = [sys.executable, *(a.format(image=rig.image) for a in launcher)]
    root = str(build.CORE.parents[2])
    env = dict(  # the image the fixture built: a cache hit, no second build
        os.environ,
        FPIC_FIRMWARE_CACHE=str(rig.image.parent),
        PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])),
    )
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=root, env=env)
    try:
        port = re.search(r"(/dev/\S+)", proc.stdout.readline()).group(1)
        with RigClient(port, timeout=TIMEOUT) as c:
            assert c.hello.schema_hash == schema_hash(SCHEMA)
        proc.send_signal(getattr(signal, stop))
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


_PLANT_DRIVER = r"""
#include <cstdio>
#include "plant.hpp"
int main() {
    qemu_rig::MotorParams p = qemu_rig::motor_params(1);
    p.deadband = 12.0; p.tau_st = 0.024; p.sag = 0.1; p.i_lim = 0.6; p.backlash = %s;
    qemu_rig::MotorPlant plant(p);
    plant.configure(0.004);
    plant.home(0.3);
    double u;
    while (std::scanf("%%lf", &u) == 1) {
        plant.integrate(u);
        std::printf("%%.17g %%.17g\n", plant.q(), plant.qd());
    }
}
"""


@needs_gxx
@pytest.mark.parametrize("backlash", [0.0, 0.02])
def test_plant_effects_match_fpic_jax(tmp_path, backlash):
    """plant.hpp with every effect of issue 24 on (a host build) follows fpic_jax's plant."""
    import jax
    import jax.numpy as jnp

    src = tmp_path / "driver.cpp"
    src.write_text(_PLANT_DRIVER % repr(backlash))
    exe = tmp_path / "driver"
    subprocess.run(["g++", "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{build.QEMU_RIG}", str(src), "-o", str(exe)], check=True)
    u = np.random.default_rng(2).normal(0, 120, 40)
    out = subprocess.run([str(exe)], input="\n".join(map(repr, u.tolist())), text=True,
                         capture_output=True, check=True).stdout
    got = np.array([[float(x) for x in line.split()] for line in out.splitlines()])
    P = fj.motor_params("1", deadband=12.0, tau_st=0.024, sag=0.1, i_lim=0.6, backlash=backlash)
    plant = fj.motor_plant(P)
    state = fj.plant_state(plant, P, jnp.array([0.3]), jnp.array([0.0]))
    step = jax.jit(lambda s, ui: fj.integrate(plant, P, s, ui, 0.004, 8))
    for k, uk in enumerate(u):
        state = step(state, jnp.array([uk]))
        assert abs(got[k, 0] - float(state.q[0])) <= 1e-11, k
        assert abs(got[k, 1] - float(state.qd[0])) <= 1e-10 * max(1, abs(float(state.qd[0]))), k
