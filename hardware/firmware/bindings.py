"""ctypes binding of the firmware core's C ABI (``core/capi.cpp``) and a one-joint controller.

:func:`load_library` builds the host library with :func:`.build.build_host_library` into a cache
directory (``$FPIC_FIRMWARE_CACHE``, else ``$XDG_CACHE_HOME/fpic-jax/firmware``, else
``~/.cache/fpic-jax/firmware``; rebuilt only when the core's sources change) and loads it once
per process. :class:`FirmwareController` is the C++ controller configured from the rig's
parameter table (:meth:`hardware.params_table.ParamTable.as_dict`): ``step(count, ...)`` takes
the encoder count, as the board does, and returns the PWM and what the core measured.

Two builds (:data:`VARIANTS`): ``"double"`` is ``Controller<double>`` (``core/capi.cpp``,
symbols ``fpic_*``), the reference; ``"due"`` is what the DUE sketch runs,
``FixedSumController<float>`` (``timing/variant_capi.cpp``, symbols ``fpicx_*``): float, with
the integer weighted sum.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
import weakref
from pathlib import Path

import fpic_jax as fj

#: Environment variable naming the directory the host library is built into.
CACHE_ENV = "FPIC_FIRMWARE_CACHE"
#: The core's blocks and deformations (``controller.hpp``), by the rig table's names.
BLOCKS = {"pid": 0, "wspd": 1}
DEFORMATIONS = {"none": 0, "rotation": 1}
#: fpic_create's codes.
_CREATE_ERRORS = {-1: "invalid parameters", -2: "the pool of 8 controllers is full"}
#: Core status bits (``StatusBits``, = fpic_jax.Status).
NONFINITE, DIVERGED, R_EXCEEDED, SATURATED = 1, 2, 4, 8

#: The doubles of ``fpic_params`` after its ints: the firmware law's reals, in registry order.
_SCALARS = tuple(p.name for p in fj.PARAMS.firmware_reals())
_OUTPUTS = "pwm qdd_des qdd_def angle q_meas qd_meas qdd_meas e_meas"


class Params(ctypes.Structure):
    """``struct fpic_params``."""

    _fields_ = [
        ("block", ctypes.c_int),
        ("deformation", ctypes.c_int),
        ("H", ctypes.c_int),
        ("reserved", ctypes.c_int),
        *[(name, ctypes.c_double) for name in _SCALARS],
    ]


class Output(ctypes.Structure):
    """``struct fpic_output``: PWM, q̈^Des, q̈^Def, λ_a·φ and the core's measurements, status."""

    _fields_ = [
        *[(name, ctypes.c_double) for name in _OUTPUTS.split()],
        ("status", ctypes.c_int),
        ("reserved", ctypes.c_int),
    ]


class UnsupportedParameter(ValueError):
    """A rig parameter value the firmware core cannot run: ``name`` and ``reason``."""

    def __init__(self, name: str, reason: str):
        self.name, self.reason = name, reason
        super().__init__(f"{name} {reason}")


def cache_dir() -> Path:
    """Where the host library is built (see the module docstring)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fpic-jax" / "firmware"


#: Library variants: name -> (symbol prefix, scalar type).
VARIANTS = {"double": ("fpic", "double"), "due": ("fpicx", "float")}

_LIBS: dict[str, ctypes.CDLL] = {}
#: ctypes releases the GIL: the core's pool (fpic_create/destroy) is guarded here.
_POOL_LOCK = threading.Lock()


def _destroy(destroy, handle: int) -> None:
    with _POOL_LOCK:
        destroy(handle)


def declare_controller_abi(lib: ctypes.CDLL, prefix: str = "fpic") -> ctypes.CDLL:
    """Declare the controller entries ``{prefix}_create``, ``_destroy``, ``_step`` and
    ``_step_count`` of ``lib`` (``prefix``: ``fpicx`` for the fast variant's
    ``timing/variant_capi.cpp``); returns ``lib``."""
    d, i = ctypes.c_double, ctypes.c_int
    create, destroy = getattr(lib, f"{prefix}_create"), getattr(lib, f"{prefix}_destroy")
    step, step_count = getattr(lib, f"{prefix}_step"), getattr(lib, f"{prefix}_step_count")
    create.argtypes = [ctypes.POINTER(Params)]
    create.restype = i
    destroy.argtypes = [i]
    destroy.restype = i
    step.argtypes = [i, d, d, d, d, i, ctypes.POINTER(Output)]
    step.restype = i
    step_count.argtypes = [i, ctypes.c_int32, d, d, d, i, ctypes.POINTER(Output)]
    step_count.restype = i
    create_kernel = getattr(lib, f"{prefix}_create_kernel")
    create_kernel.argtypes = [ctypes.POINTER(Params), i, i, ctypes.POINTER(d),
                              ctypes.POINTER(d)]
    create_kernel.restype = i
    return lib


def kernel_arrays(kernel) -> tuple[int, int, ctypes.Array, ctypes.Array]:
    """``(kind, n, a, b)`` of ``{prefix}_create_kernel`` for a rig kernel
    (:class:`hardware.params_table.RigKernel`, or ``None``: the paper's)."""
    from ..params_table import KERNEL_KINDS

    if kernel is None or kernel.kind == "paper":
        return 0, 0, (ctypes.c_double * 1)(), (ctypes.c_double * 1)()
    a = kernel.rates if kernel.kind == "soe" else kernel.taps
    b = kernel.weights if kernel.kind == "soe" else ()
    n = len(a)
    return (KERNEL_KINDS.index(kernel.kind), n, (ctypes.c_double * max(n, 1))(*a),
            (ctypes.c_double * max(len(b), 1))(*b))


def load_library(out_dir=None, variant: str = "double") -> ctypes.CDLL:
    """Build (if needed) and load the host library of ``variant`` (:data:`VARIANTS`); cached
    per path.

    Raises ``RuntimeError`` naming the fix when there is no ``g++`` or the build fails.
    """
    from .build import build_host_library, build_variant_library, compiler

    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
    if compiler() is None:
        raise RuntimeError(
            "the firmware controller needs a host C++ compiler: no g++ (or $CXX) on PATH "
            "(Debian/Ubuntu: apt-get install g++), or use the JAX controller (--controller jax)"
        )
    prefix, scalar = VARIANTS[variant]
    build = build_host_library if variant == "double" else build_variant_library
    try:
        path = str(build(cache_dir() if out_dir is None else out_dir, scalar))
    except RuntimeError as exc:
        raise RuntimeError(f"building the firmware core failed: {exc}") from None
    lib = _LIBS.get(path)
    if lib is None:
        lib = declare_controller_abi(ctypes.CDLL(path), prefix)
        size = getattr(lib, f"{prefix}_scalar_size")
        size.restype = ctypes.c_int
        if size() != ctypes.sizeof(ctypes.c_double if scalar == "double" else ctypes.c_float):
            raise RuntimeError(f"{path}: expected the {scalar} build of the core")
        if variant == "double":
            lib.fpic_reset.argtypes = [ctypes.c_int]
            lib.fpic_reset.restype = ctypes.c_int
        lib.fpic_prefix = prefix  # which entry points FirmwareController calls
        _LIBS[path] = lib
    return lib


def _choice(values, key: str, names: tuple[str, ...], supported: dict[str, int]) -> int:
    index = int(values[key])
    name = names[index] if 0 <= index < len(names) else f"#{index}"
    if name not in supported:
        raise UnsupportedParameter(
            key,
            f"{name!r} is not in the firmware core (it has {', '.join(supported)}); "
            "run it with the JAX controller (fpic rig emulate --controller jax)",
        )
    return supported[name]


def params_from_values(values: dict[str, float], resolution: float) -> Params:
    """``fpic_params`` from the rig's applied values; ``resolution``: encoder quantum [rad].

    Raises :class:`UnsupportedParameter` for a block or deformation the core lacks. ``alpha``,
    ``Lambda2`` and ``fo_alpha`` belong to those and are not passed.
    """
    from ..params_table import CONTROLLERS
    from ..params_table import DEFORMATIONS as RIG_DEFORMATIONS

    block = _choice(values, "controller", CONTROLLERS, BLOCKS)
    deformation = _choice(values, "deformation", RIG_DEFORMATIONS, DEFORMATIONS)
    if not (math.isfinite(resolution) and resolution > 0):
        raise UnsupportedParameter("resolution", f"must be > 0 rad, got {resolution!r}")
    scalars = {k: float(values[k]) for k in _SCALARS if k != "resolution"}
    return Params(
        block=block,
        deformation=deformation,
        H=int(values["H"]),
        resolution=float(resolution),
        **scalars,
    )


class FirmwareController:
    """One C++ controller (a slot of the core's static pool of 8); ``close()`` frees it.

    Args:
        values: the rig's parameter values by name (``ParamTable.as_dict()``).
        resolution: encoder quantum [rad] (counts × resolution = position).
        lib: a loaded library (default: :func:`load_library`).
        kernel: the WSPD sum's kernel (a :class:`hardware.params_table.RigKernel`; default
            the paper's forgetting weights of p, ε, H).
    """

    def __init__(self, values: dict[str, float], resolution: float, lib=None, kernel=None):
        self.params = params_from_values(values, resolution)
        self.lib = load_library() if lib is None else lib
        self.prefix = prefix = getattr(self.lib, "fpic_prefix", "fpic")
        kind, n, a, b = self._kernel = kernel_arrays(kernel)
        create_kernel = getattr(self.lib, f"{prefix}_create_kernel")
        self._create = lambda p: create_kernel(p, kind, n, a, b)
        self._destroy_fn = getattr(self.lib, f"{prefix}_destroy")
        self._step_count = getattr(self.lib, f"{prefix}_step_count")
        self.out = Output()
        self._open()

    def _open(self) -> None:
        with _POOL_LOCK:
            self.handle = self._create(ctypes.byref(self.params))
        if self.handle < 0:
            why = _CREATE_ERRORS.get(self.handle, f"code {self.handle}")
            raise UnsupportedParameter("parameters", f"refused by the firmware core: {why}")
        self._first = 1
        self._free = weakref.finalize(self, _destroy, self._destroy_fn, self.handle)

    def reset(self) -> None:
        """Restart the histories: the next :meth:`step` is step 0."""
        if self.prefix == "fpic":
            self.lib.fpic_reset(self.handle)
            self._first = 1
        else:  # the variant ABI has no reset: a fresh controller in the same slot
            self._free()
            self._open()

    def step(self, count: int, q_nom: float, qd_nom: float, qdd_nom: float) -> Output:
        """One control step from the encoder ``count`` and q^N, q̇^N, q̈^N at t_i [rad, /s, /s²].

        Returns the core's output struct (reused: copy what you keep before the next step).
        """
        rc = self._step_count(self.handle, count, q_nom, qd_nom, qdd_nom, self._first, self.out)
        if rc != 0:
            raise RuntimeError(f"step_count failed on handle {self.handle} (closed?)")
        self._first = 0
        return self.out

    def close(self) -> None:
        """Give the slot back to the core's pool (idempotent)."""
        self._free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
