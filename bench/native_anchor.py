"""The native C++ anchor of the speed bench (issue 22): build, load, run, check.

``bench/native/anchor.cpp`` is fpic-jax's PUMA loop (WSPD + the 4-D abstract rotation, exact or
soe kernel) and the DC-motor rig loop that ``fpic tune`` runs, in plain C++17 on the firmware's
headers (``hardware/firmware/core``: the weighted sums of ``weights.hpp`` / ``kernel.hpp``, the
motor's ``Controller<double>``; ``qemu_rig/plant.hpp``: the motor). :func:`load` compiles it with
the host compiler (``$CXX`` or ``g++``; :data:`FLAGS`: ``-O3 -march=native``, no fast-math) into
a cache directory (``$FPIC_ANCHOR_CACHE``, else ``$XDG_CACHE_HOME/fpic-jax/anchor``, else
``~/.cache/fpic-jax/anchor``; the file name carries a hash of the sources and flags, so a change
rebuilds it) and raises :class:`AnchorUnavailable` with the reason when there is no compiler or
the build fails. Nothing built is committed.

The runs take their constants from a fpic_jax scenario, ``(loop, params)`` as
``fpic_jax.puma_scenario`` / ``fpic_jax.motor_scenario`` give them, so the bench checks the
anchor against JAX on the very loop it times (:func:`puma`, :func:`motor`: the error
trajectory e (N, n) [rad]; :func:`puma_batch`, :func:`motor_batch`: per set mean and max |e|
[rad] and the status, as ``fpic_jax.Status`` bits).
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import jax
import numpy as np

import fpic_jax as fj

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SOURCE = HERE / "native" / "anchor.cpp"
CORE = ROOT / "hardware" / "firmware" / "core"
QEMU_RIG = ROOT / "hardware" / "firmware" / "qemu_rig"
#: No -ffast-math: the anchor keeps IEEE semantics, as JAX and numba do.
FLAGS = ("-std=c++17", "-O3", "-march=native", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
         "-pthread", f"-I{CORE}", f"-I{QEMU_RIG}")
CACHE_ENV = "FPIC_ANCHOR_CACHE"
KERNELS = {"exact": 0, "soe": 1}


class AnchorUnavailable(RuntimeError):
    """No host C++ compiler, or the anchor did not build (the message says which)."""


class PumaConfig(ctypes.Structure):
    """``struct anchor_puma_config``."""

    _fields_ = [(k, ctypes.c_int) for k in ("n_steps", "H", "kernel", "K", "i_from",
                                            "reserved")] + [
        (k, ctypes.c_double) for k in ("dt", "eps", "R", "qdd_max", "eps_rot", "t_grow")] + [
        (k, ctypes.c_double * 6) for k in ("exact", "approx")] + [
        (k, ctypes.c_double * 3) for k in ("nom_c", "nom_a", "nom_w")]


class PumaGains(ctypes.Structure):
    """``struct anchor_puma_gains`` (``rates``/``weights``: soe's K of each, else unused)."""

    _fields_ = [(k, ctypes.c_double) for k in ("Lambda", "lam", "p", "lambda_a")] + [
        ("rates", ctypes.POINTER(ctypes.c_double)), ("weights", ctypes.POINTER(ctypes.c_double))]


def _motor_set_type():
    from hardware.firmware.bindings import Params

    class MotorSet(ctypes.Structure):
        """``struct anchor_motor_set``."""

        _fields_ = [("params", Params), ("kind", ctypes.c_int), ("n", ctypes.c_int),
                    ("a", ctypes.POINTER(ctypes.c_double)), ("b", ctypes.POINTER(ctypes.c_double)),
                    ("plant", ctypes.c_double * 21), ("q0", ctypes.c_double),
                    ("qd0", ctypes.c_double)]

    return MotorSet


def cache_dir() -> Path:
    """Where :func:`load` builds the library (see the module docstring)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fpic-jax" / "anchor"


def build(out_dir=None) -> Path:
    """Compile the anchor (cached by the hash of its sources and :data:`FLAGS`); its path."""
    from hardware.firmware import build as fw

    cxx = fw.compiler()
    if cxx is None:
        raise AnchorUnavailable("no host C++ compiler ($CXX or g++ on PATH): the native anchor "
                                "is skipped")
    digest = fw.source_hash("anchor", FLAGS, (CORE, QEMU_RIG, SOURCE.parent))
    target = Path(out_dir or cache_dir()) / f"libfpic_anchor_{digest}.so"
    try:
        return fw._compile(cxx, FLAGS, "double", target, (SOURCE,))
    except RuntimeError as exc:
        raise AnchorUnavailable(f"the native anchor did not build: {exc}") from exc


_LIBS: dict = {}


def load(out_dir=None) -> ctypes.CDLL:
    """Build (if needed) and load the anchor; raises :class:`AnchorUnavailable`."""
    path = build(out_dir)
    if path not in _LIBS:
        lib = ctypes.CDLL(str(path))
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        MotorSet = _motor_set_type()
        lib.anchor_puma.argtypes = [ctypes.POINTER(PumaConfig), ctypes.POINTER(PumaGains), dp, dp,
                                    dp, ip]
        lib.anchor_puma_batch.argtypes = [ctypes.POINTER(PumaConfig), ctypes.POINTER(PumaGains),
                                          ctypes.c_int, ctypes.c_int, ip, dp]
        lib.anchor_puma_batch.restype = None
        lib.anchor_motor.argtypes = [ctypes.POINTER(MotorSet), ctypes.c_int, dp, dp, dp,
                                     ctypes.c_double, ctypes.c_int, dp, dp, dp, ip]
        lib.anchor_motor_batch.argtypes = [ctypes.POINTER(MotorSet), ctypes.c_int, ctypes.c_int,
                                           dp, dp, dp, ctypes.c_double, ctypes.c_int, ctypes.c_int,
                                           ip, dp]
        lib.anchor_motor_batch.restype = None
        lib.MotorSet = MotorSet
        _LIBS[path] = lib
    return _LIBS[path]


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _f64(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64))


def kernel_name(loop) -> str:
    """``"exact"`` or ``"soe"``; ``ValueError`` for a kernel the anchor lacks."""
    name = loop.block.kernel.name
    if name not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(KERNELS)} for the anchor; got {name!r}")
    return name


def soe_terms(loop, control):
    """soe's ``(rates, weights)`` ``(K,)`` each (unnormalised weights, as ``kernel.hpp``'s
    ``SoeSum::configure`` takes them) for ``control`` (a ``ControlParams``; when some leaves
    are ``(B,)``, the others are broadcast and the results are ``(B, K)`` each)."""
    def terms(c):
        r, w, _ = loop.block.kernel.terms(loop.block.law(c, loop.dt))
        return r, w

    B = max((np.size(x) for x in control), default=1)
    if max(np.ndim(x) for x in control) == 0:
        r, w = terms(control)
    else:
        r, w = jax.vmap(terms)(type(control)(*(np.broadcast_to(_f64(x), (B,)) for x in control)))
    return _f64(r), _f64(w)


# ------------------------------------------------------------------------------------ PUMA
def puma_config(loop, params, i_from: int = 0) -> PumaConfig:
    """The run's constants from ``fpic_jax.puma_scenario("wspd", "rotation", ...)``."""
    kernel = kernel_name(loop)
    if loop.block.name != "wspd" or loop.deformation.name != "rotation":
        raise ValueError("the anchor runs WSPD + rotation only")
    c, ref = params.control, params.reference
    at_rest = not (np.any(np.asarray(params.q0)) or np.any(np.asarray(params.qd0)))
    if float(c.ramp_steps) != 0.0 or not at_rest:
        raise ValueError("the anchor starts at rest at q = 0 with no gain ramp")
    par = lambda P: (ctypes.c_double * 6)(*(float(getattr(P, k)) for k in
                                            ("Theta1", "L2", "L3", "m2", "m3", "g")))
    vec = lambda x: (ctypes.c_double * 3)(*np.asarray(x, dtype=np.float64))
    return PumaConfig(
        n_steps=loop.n_steps, H=int(c.H), kernel=KERNELS[kernel],
        K=getattr(loop.block.kernel, "K", 0), i_from=i_from, reserved=0, dt=loop.dt,
        eps=float(c.eps), R=float(c.R), qdd_max=float(c.qdd_max), eps_rot=float(c.eps_rot),
        t_grow=float(ref.t_grow), exact=par(params.plant), approx=par(params.model),
        nom_c=vec(ref.c), nom_a=vec(ref.a), nom_w=vec(ref.omega))


def _puma_gains(loop, control):
    """``PumaGains`` array ``(B,)`` for the (B,)-leaved (or scalar: B = 1) ``control``, and the
    arrays it points into (keep them alive)."""
    cols = [np.atleast_1d(_f64(getattr(control, k))) for k in ("Lambda", "lam", "p", "lambda_a")]
    B = max(len(x) for x in cols)
    cols = [np.broadcast_to(x, (B,)) for x in cols]
    keep = []
    if kernel_name(loop) == "soe":
        r, w = soe_terms(loop, control)
        r, w = (np.ascontiguousarray(np.broadcast_to(x, (B, x.shape[-1]))) for x in (r, w))
        keep = [r, w]
    gains = (PumaGains * B)()
    for b in range(B):
        g = gains[b]
        g.Lambda, g.lam, g.p, g.lambda_a = (float(x[b]) for x in cols)
        if keep:
            g.rates, g.weights = _ptr(keep[0][b]), _ptr(keep[1][b])
    return gains, keep


def puma(lib, loop, params, i_from: int = 0) -> dict:
    """One PUMA run: ``{"status", "step", "e" (N, 3), "angle" (N,), "mean_abs_e", "max_abs_e"}``
    (rows from a stopping step on are NaN)."""
    cf = puma_config(loop, params, i_from)
    gains, keep = _puma_gains(loop, params.control)
    N = loop.n_steps
    e = np.full((N, 3), np.nan)
    angle = np.full(N, np.nan)
    stats = np.full(2, np.nan)
    step = ctypes.c_int(0)
    st = lib.anchor_puma(ctypes.byref(cf), gains, _ptr(e), _ptr(angle), _ptr(stats),
                         ctypes.byref(step))
    del keep
    return {"status": int(st), "step": step.value, "e": e, "angle": angle,
            "mean_abs_e": float(stats[0]), "max_abs_e": float(stats[1])}


def puma_call(lib, loop, params, control_b, threads: int = 0, i_from: int = 0):
    """A prepared batch: a callable running the B sets of ``control_b`` (``ControlParams`` with
    (B,) leaves) on ``threads`` threads (0: every core) and returning
    ``{"status" (B,), "mean_abs_e" (B,), "max_abs_e" (B,)}``: only the run is timed."""
    cf = puma_config(loop, params, i_from)
    gains, keep = _puma_gains(loop, control_b)
    B = len(gains)
    status = np.zeros(B, dtype=np.int32)
    stats = np.full((B, 2), np.nan)

    def run():
        lib.anchor_puma_batch(ctypes.byref(cf), gains, B, threads,
                              status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), _ptr(stats))
        return {"status": status.copy(), "mean_abs_e": stats[:, 0].copy(),
                "max_abs_e": stats[:, 1].copy(), "_keep": keep}

    return run


# ----------------------------------------------------------------------------------- motor
def _motor_sets(lib, loop, params, control_b=None):
    """``MotorSet`` array (B,) for ``fpic_jax.motor_scenario(...)``'s loop (control_b: (B,)
    leaves, default the scenario's one set), and the arrays it points into."""
    from hardware.firmware.bindings import BLOCKS, DEFORMATIONS, Params

    if loop.block.name not in BLOCKS or loop.deformation.name not in DEFORMATIONS:
        raise ValueError("the motor anchor runs the firmware's blocks and deformations only")
    if loop.sensing.name != "encoder" or loop.model.name != "identity":
        raise ValueError("the motor anchor runs encoder sensing and the identity model only")
    control = params.control if control_b is None else control_b
    cols = {k: np.atleast_1d(_f64(getattr(control, k))) for k in control._fields}
    B = max(len(x) for x in cols.values())
    kernel = loop.block.kernel.name
    if kernel not in ("exact", "soe"):
        raise ValueError(f"kernel must be exact or soe for the anchor; got {kernel!r}")
    if kernel == "soe":
        r, w = soe_terms(loop, control)
        keep = [np.ascontiguousarray(np.broadcast_to(x, (B, x.shape[-1]))) for x in (r, w)]
    else:
        keep = [np.zeros((B, 1)), np.zeros((B, 1))]
    sets = (lib.MotorSet * B)()
    sensing = params.sensing
    plant = [float(getattr(params.plant, k)) for k in params.plant._fields]
    for b in range(B):
        v = {k: float(np.broadcast_to(x, (B,))[b]) for k, x in cols.items()}
        s = sets[b]
        s.params = Params(block=BLOCKS[loop.block.name],
                          deformation=DEFORMATIONS[loop.deformation.name], H=int(v["H"]),
                          dt=loop.dt, f_c=float(sensing.f_c),
                          resolution=float(sensing.resolution), pwm_limit=float("inf"),
                          **{k: v[k] for k in ("Lambda", "lam", "p", "eps", "lambda_a", "R",
                                               "qdd_max", "eps_rot", "ramp_steps")})
        s.kind, s.n = (1, keep[0].shape[1]) if kernel == "soe" else (0, 0)
        s.a, s.b = _ptr(keep[0][b]), _ptr(keep[1][b])
        s.plant = (ctypes.c_double * 21)(*plant)
        s.q0, s.qd0 = float(np.asarray(params.q0)[0]), float(np.asarray(params.qd0)[0])
    return sets, keep


def _nominal(loop, params):
    xs = fj.step_inputs(loop, params)
    return tuple(_f64(np.asarray(a)[:, 0]) for a in (xs.q_nom, xs.qd_nom, xs.qdd_nom))


def motor(lib, loop, params, i_from: int = 0) -> dict:
    """One motor run: ``{"status", "step", "e" (N, 1), "Q" (N, 1), "mean_abs_e", "max_abs_e"}``."""
    sets, keep = _motor_sets(lib, loop, params)
    qn, qdn, qddn = _nominal(loop, params)
    N = loop.n_steps
    e, Q, stats = np.full(N, np.nan), np.full(N, np.nan), np.full(2, np.nan)
    step = ctypes.c_int(0)
    st = lib.anchor_motor(sets, N, _ptr(qn), _ptr(qdn), _ptr(qddn), float(loop.max_error),
                          i_from, _ptr(e), _ptr(Q), _ptr(stats), ctypes.byref(step))
    del keep
    return {"status": int(st), "step": step.value, "e": e[:, None], "Q": Q[:, None],
            "mean_abs_e": float(stats[0]), "max_abs_e": float(stats[1])}


def motor_call(lib, loop, params, control_b, threads: int = 0, i_from: int = 0):
    """The motor twin of :func:`puma_call`."""
    sets, keep = _motor_sets(lib, loop, params, control_b)
    qn, qdn, qddn = _nominal(loop, params)
    B = len(sets)
    status = np.zeros(B, dtype=np.int32)
    stats = np.full((B, 2), np.nan)

    def run():
        lib.anchor_motor_batch(sets, B, loop.n_steps, _ptr(qn), _ptr(qdn), _ptr(qddn),
                               float(loop.max_error), i_from, threads,
                               status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), _ptr(stats))
        return {"status": status.copy(), "mean_abs_e": stats[:, 0].copy(),
                "max_abs_e": stats[:, 1].copy(), "_keep": keep}

    return run


__all__ = ["AnchorUnavailable", "FLAGS", "build", "cache_dir", "load", "motor", "motor_call",
           "puma", "puma_call", "puma_config", "soe_terms"]
