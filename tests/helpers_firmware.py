"""The C++ firmware's host builds driven through their C ABIs, for the test modules that share
them: the application layer (tests/test_firmware_app.py, tests/test_experiments.py) and the
controller in the rig's closed loop (tests/test_firmware_crosscheck.py,
tests/test_firmware_timing.py)."""

from __future__ import annotations

import ctypes
import struct

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax
from fpic_jax import ControlParams
from hardware import frames, messages
from hardware.firmware.bindings import BLOCKS, Output, Params
from hardware.frames import Frame, FrameType
from hardware.params_table import SCHEMA
from hardware.storage import slot_size

T = FrameType
N = len(SCHEMA)

# -- the application layer (app.hpp: frames in and out, flash, ticks) ------------------------------


def load_app(path):
    """The host library at ``path`` with the argument types of the application ABI."""
    so = ctypes.CDLL(str(path))
    p, n, i, vp = ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_void_p
    dp = ctypes.POINTER(ctypes.c_double)
    so.fpic_format_g.argtypes = [ctypes.c_double, vp, n]
    so.fpic_schema.argtypes = [vp, n]
    so.fpic_schema_hash.argtypes = [vp]
    so.fpic_values_hash.argtypes = [dp, vp]
    so.fpic_param_stage.argtypes = [i, ctypes.c_double, ctypes.POINTER(i), vp, n]
    so.fpic_param_check_all.argtypes = [dp, ctypes.POINTER(i), vp, n]
    so.fpic_app_create.argtypes = [p, n]
    so.fpic_app_create_strided.argtypes = [p, n, n]
    so.fpic_app_feed.argtypes = [i, p, n]
    so.fpic_app_take.argtypes = [i, vp, n]
    so.fpic_app_set_time.argtypes = [i, ctypes.c_ulong]
    so.fpic_app_set_encoder.argtypes = [i, ctypes.c_int32]
    so.fpic_app_set_tx_room.argtypes = [i, n]
    so.fpic_app_tick.argtypes = [i, ctypes.c_int32, dp]
    so.fpic_app_flash.argtypes = [i, vp, n]
    so.fpic_app_flash_cut.argtypes = [i, ctypes.c_long]
    so.fpic_app_applied.argtypes = [i, dp]
    so.fpic_app_tx_dropped.restype = ctypes.c_uint
    assert so.fpic_param_count() == N
    assert so.fpic_slot_size() == slot_size(N)
    return so


class App:
    """One C++ firmware instance on the host board (RAM serial and flash)."""

    def __init__(self, lib, flash: bytes | None = None, stride: int = 0):
        self.lib = lib
        n = len(flash) if flash is not None else 0
        self.h = lib.fpic_app_create_strided(flash, n, stride)
        assert self.h >= 0, self.h
        self.boot = self.take()  # the boot HELLO

    def close(self):
        self.lib.fpic_app_destroy(self.h)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def take(self) -> bytes:
        out = bytearray()
        buf = ctypes.create_string_buffer(65536)
        while True:
            k = self.lib.fpic_app_take(self.h, buf, len(buf))
            assert k >= 0
            out += buf.raw[:k]
            if k < len(buf):
                return bytes(out)

    def feed(self, data: bytes) -> bytes:
        assert self.lib.fpic_app_feed(self.h, data, len(data)) == 0
        return self.take()

    def request(self, seq, type_, payload=b"", version=frames.PROTOCOL_VERSION) -> list[Frame]:
        return read_frames(self.feed(request_bytes(seq, type_, payload, version)))

    def tick(self, count: int) -> tuple[int, float]:
        pwm = ctypes.c_double()
        r = self.lib.fpic_app_tick(self.h, count, ctypes.byref(pwm))
        assert r >= 0
        return r, pwm.value

    def time(self, us: int):
        self.lib.fpic_app_set_time(self.h, us)

    def flash(self) -> bytes:
        buf = ctypes.create_string_buffer(4 * slot_size(N))
        n = self.lib.fpic_app_flash(self.h, buf, len(buf))
        return buf.raw[:n]

    def applied(self) -> tuple[float, ...]:
        out = (ctypes.c_double * N)()
        assert self.lib.fpic_app_applied(self.h, out) == N
        return tuple(out)


def request_bytes(seq, type_, payload=b"", version=frames.PROTOCOL_VERSION) -> bytes:
    """A request as the host sends it (a 0x00 first, then the frame)."""
    return b"\x00" + frames.encode(Frame(seq, type_, payload, version))


def read_frames(data: bytes) -> list[Frame]:
    reader = frames.FrameReader()
    out = reader.feed(data)
    assert not reader.errors and not reader._buf, reader.errors  # whole, valid frames only
    return out


def set_msg(index, value):
    return struct.pack("<Bd", index, value)


def commit_msg(staged, session=0):
    """COMMIT's payload: the session (0: none since boot) and the values it staged."""
    return struct.pack("<HH", session, staged)


def start_run(app, seq, kind=0, duration=0.2, decimation=5):
    return app.request(seq, T.START, struct.pack("<BfH", kind, duration, decimation))


def telemetry_samples(frames_):
    return [messages.Sample.unpack(f.payload) for f in frames_ if f.type == T.TELEMETRY]


# -- the controller in the rig's closed loop -------------------------------------------------------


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
