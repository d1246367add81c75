"""Kernels on the rig (issue 12, item 6; protocol 3): the gains record's ``kernel`` field,
export through the emulated rig (staged with the gains, one COMMIT, read back, saved, booted
again), the JAX controller and the firmware core running the same soe kernel, and the board's
cycle: a kernel refused on the host before anything is sent, naming the limit.

The emulator ↔ core/app.hpp byte-for-byte session (tests/test_firmware_app.py) covers the
messages themselves. Needs g++ for the firmware-in-the-loop parts.
"""

from __future__ import annotations

import ctypes
import shutil
import warnings

import numpy as np
import pytest

import fpic_jax as fj
from hardware import gains as rig_gains
from hardware.client import RigClient, RigRefused
from hardware.emulator import RigEmulator
from hardware.frames import FrameType
from hardware.params_table import SCHEMA, RigKernel, tick_seconds

needs_gxx = pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")

SOE = {"kind": "soe", "rates": [1.0, 0.999, 0.99, 0.9, 0.5], "weights": [0.2, 1.0, 2.0, 3.0, 1.0]}


def _record(**extra):
    return fj.make_gains_record(controller="wspd", deformation="rotation", plant="dc-motor",
                                dt=0.004, params=fj.MOTOR_CONTROL, git_commit_sha=None, **extra)


def _client(emu) -> RigClient:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = RigClient(emu.path, timeout=5.0)
        c.handshake()
    return c


@pytest.mark.parametrize(
    "kernel, field",
    [
        ({"kind": "exact"}, "kernel.kind"),
        ({"kind": "soe", "rates": [1.2], "weights": [1.0]}, "kernel.rates[0]"),
        ({"kind": "soe", "rates": [0.5, 0.9], "weights": [1.0]}, "kernel.weights"),
        ({"kind": "soe", "rates": [0.5], "weights": [float("nan")]}, "kernel.weights[0]"),
        ({"kind": "soe", "K": 0}, "kernel.K"),
        ({"kind": "soe", "K": 8, "rates": [0.5], "weights": [1.0]}, "kernel.K"),
        ({"kind": "taps", "taps": [1.0, -0.1]}, "kernel.taps[1]"),
        ({"kind": "taps", "taps": [0.0, 0.0]}, "kernel.taps"),
        ({"kind": "taps", "taps": [1.0] * 351}, "kernel.taps"),  # more than H = 350
        ({"kind": "paper", "p": 1.0}, "kernel.p"),
    ],
)
def test_gains_record_kernel_validated(kernel, field):
    rec = _record()
    rec["kernel"] = kernel
    pattern = "gains record: " + field.replace("[", r"\[").replace("]", r"\]") + " "
    with pytest.raises(ValueError, match=pattern):
        fj.validate_gains(rec)


def test_gains_record_kernel_optional():
    fj.validate_gains(_record())  # no kernel: the paper's (records before issue 12)
    for k in (SOE, {"kind": "paper"}, {"kind": "soe", "K": 16}, {"kind": "taps", "taps": [1, 0.5]}):
        fj.validate_gains(_record(kernel=k))
    assert rig_gains.plan_kernel(_record(), {}) == RigKernel()


def test_cost_model_is_the_boards():
    """The host's copy of the cost model (params_table) gives the C++ core's seconds."""
    from hardware.firmware.bindings import load_library

    lib = load_library()
    lib.fpic_tick_seconds.argtypes = [ctypes.c_int] * 3
    lib.fpic_tick_seconds.restype = ctypes.c_double
    for kind, n, H in [(0, 0, 350), (0, 0, 2000), (1, 8, 350), (1, 64, 2000), (2, 37, 350)]:
        k = (RigKernel() if kind == 0 else
             RigKernel("soe", (0.5,) * n, (1.0,) * n) if kind == 1 else
             RigKernel("taps", taps=(1.0,) * n))
        assert tick_seconds(k, H) == lib.fpic_tick_seconds(kind, n, H)


def test_host_refuses_a_kernel_that_misses_the_cycle(tmp_path):
    """64 terms at δt = 1 ms: refused by plan() on the host, naming the limit; nothing sent."""
    rec = _record(kernel={"kind": "soe", "rates": [0.5 + 0.007 * k for k in range(64)],
                          "weights": [1.0] * 64})
    rec["dt"] = 0.001
    current = dict(zip((p.name for p in SCHEMA), (p.default for p in SCHEMA), strict=True))
    with pytest.raises(ValueError, match=r"kernel/dt .*soe K = 64 takes 1550 µs .* 60 % of dt "
                                         r"= 600 µs: the board would miss its cycle"):
        rig_gains.plan(rec, current, SCHEMA)
    rec["kernel"] = {"kind": "soe", "K": 8}
    rig_gains.plan(rec, current, SCHEMA)  # 8 terms fit at 1 ms


@needs_gxx
@pytest.mark.slow
def test_export_get_save_boot_with_a_kernel(tmp_path):
    """The soe kernel of a gains record: staged with the gains and applied by the same COMMIT,
    read back, saved; ``fpic rig get --json``'s record carries it; a rebooted rig (a new
    emulator on the storage) holds it; the firmware core and the JAX core run it alike."""
    from hardware.gains import gains_record

    storage = str(tmp_path / "rig.bin")
    rec = _record(kernel=SOE)
    runs = {}
    with RigEmulator(storage, controller="firmware") as emu:
        c = _client(emu)
        target, _ = rig_gains.plan(rec, c.get(), c.schema)
        kernel = rig_gains.plan_kernel(rec, target)
        assert rig_gains.export(c, target, kernel=kernel) == 0  # saved, generation 0
        assert emu.received[FrameType.KERNEL] == 1 and emu.received[FrameType.COMMIT] == 1
        assert c.get_kernel() == kernel and emu.table.kernel == kernel
        back = gains_record(c.get(), emu.path, c.get_kernel())
        fj.validate_gains(back)
        assert back["kernel"] == SOE
        c.start("trajectory", 0.6, 1)
        runs["firmware"] = [s.qdd_des for s in c.telemetry()]
        c.close()
    with RigEmulator(storage, controller="jax") as emu:  # boots on the saved set and kernel
        c = _client(emu)
        assert c.get_kernel() == kernel
        c.start("trajectory", 0.6, 1)
        runs["jax"] = [s.qdd_des for s in c.telemetry()]
        rig_gains.export(c, target, kernel=RigKernel(), save=False)  # back to the paper's
        assert c.get_kernel() == RigKernel()
        c.start("trajectory", 0.6, 1)
        runs["paper"] = [s.qdd_des for s in c.telemetry()]
        c.close()
    a, b, p = (np.asarray(runs[k]) for k in ("firmware", "jax", "paper"))
    scale = np.max(np.abs(b))
    assert a.shape == b.shape == p.shape
    assert np.max(np.abs(a - b)) <= 1e-5 * scale  # the same kernel (f32 telemetry)
    assert np.max(np.abs(p - b)) > 1e-3 * scale  # and not the paper's


@needs_gxx
@pytest.mark.slow
def test_soe_fitted_on_the_host_and_a_commit_that_fails_applies_nothing(tmp_path):
    """``{"kind": "soe", "K": 16}``: the host fits the 16 terms (fpic_jax.Soe) to p, ε, H; a
    COMMIT the rig refuses (taps M > H) leaves the gains and the kernel as they were."""
    with RigEmulator(str(tmp_path / "rig.bin"), controller="firmware") as emu:
        c = _client(emu)
        rec = _record(kernel={"kind": "soe", "K": 16})
        target, _ = rig_gains.plan(rec, c.get(), c.schema)
        kernel = rig_gains.plan_kernel(rec, target)
        assert kernel.kind == "soe" and kernel.n == 16
        rig_gains.export(c, target, kernel=kernel, save=False)
        assert c.get_kernel() == kernel
        before = c.get()
        c.set("Lambda", before["Lambda"] + 1.0)
        c.set_kernel(RigKernel("taps", taps=(1.0,) * 400))  # M = 400 > H = 350
        with pytest.raises(RigRefused, match="kernel/H taps M = 400 exceed H = 350"):
            c.commit()
        assert c.get() == before and c.get_kernel() == kernel
        c.close()
