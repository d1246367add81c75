"""Build the firmware core: a host shared library (for the ctypes cross-check) and an ARM object.

``build_host_library(out_dir)`` compiles ``core/capi.cpp`` with the host ``g++`` (C++17, warnings
as errors) into ``out_dir`` and returns the library's path. ``build_arm_object(out_dir)`` compiles
the same translation unit (which includes every core header) with ``arm-none-eabi-g++`` for the
DUE's Cortex-M3 (``-mcpu=cortex-m3 -mthumb``, no exceptions, no RTTI) into an object file, to
prove the core builds for the chip. File names carry a hash of the sources, the flags and the
scalar type, so an unchanged core is not rebuilt.

The timing runs (``timing/``): ``build_timing_image(out_dir, opt, program)`` links a bare-metal
Cortex-M3 image for qemu's ``mps2-an385`` (``main.cpp``: every controller variant over a fixed
scenario; ``app_main.cpp``: the application tick of ``core/app.hpp``; both print outputs and
timer ticks), ``build_timing_host(out_dir, program)`` the same program for the host (its
outputs are the reference the image is compared with), and ``build_variant_library(out_dir,
scalar)`` the fast variant's C ABI (``timing/variant_capi.cpp``, ``FixedSumController``) for the
ctypes check against fpic_jax.

The qemu rig (``qemu_rig/``): ``build_qemu_rig_image(out_dir, load)`` links the firmware
(``App`` with ``FixedSumController<float>``, as the DUE sketch) on a board for qemu's
``mps2-an385`` (UART0 as the serial link, RAM flash, the motor emulated inside the image) with
the timing image's start-up and linker script; ``hardware/firmware/qemu_rig.py`` runs it with
the UART on a pseudo-terminal.

The DUE sketch (``due/``): ``stage_due_sketch(dest)`` writes the sketch folder the Arduino tools
build (``dest/due``: ``due.ino``, the board binding, and the core's headers in ``src/fpic/``);
``check_due_sketch(out_dir)`` stages it and compiles it with ``arm-none-eabi-g++`` against the
stub ``Arduino.h`` of ``due/stubs`` (a compile check only: the SAM core is not installed here).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parent / "core"
TIMING = Path(__file__).resolve().parent / "timing"
DUE = Path(__file__).resolve().parent / "due"
FLAGS = ("-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC")
ARM_CXX = "arm-none-eabi-g++"
ARM_FLAGS = (
    "-std=c++17",
    "-mcpu=cortex-m3",
    "-mthumb",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-fno-exceptions",
    "-fno-rtti",
    "-c",
)


def translation_units() -> list[Path]:
    """The C++ translation units the builds compile: the core's C ABI (and any other ``.cpp``
    in ``core/``), the timing image's program and the fast variant's C ABI."""
    timing = [TIMING / name for name in (*PROGRAMS.values(), "variant_capi.cpp")]
    return sorted(CORE.glob("*.cpp")) + timing


def compiler() -> str | None:
    """The host C++ compiler (``$CXX`` or ``g++``), or ``None`` when there is none."""
    return shutil.which(os.environ.get("CXX", "g++"))


def arm_compiler() -> str | None:
    """``arm-none-eabi-g++`` (Debian's ``gcc-arm-none-eabi``), or ``None`` when not on PATH."""
    return shutil.which(ARM_CXX)


def source_hash(
    scalar: str = "double", flags: tuple[str, ...] = FLAGS, dirs: tuple[Path, ...] = (CORE,)
) -> str:
    """Hash of every source in ``dirs`` (the core by default), the flags and the scalar type
    (16 hex digits)."""
    h = hashlib.sha256()
    for path in sorted(p for d in dirs for p in d.glob("*.[ch]pp")) + sorted(
        p for d in dirs for p in d.glob("*.ld")
    ):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(" ".join(flags).encode())
    h.update(scalar.encode())
    return h.hexdigest()[:16]


def _host_library_compiler(scalar: str) -> tuple[str, str]:
    """The host compiler and the shared library suffix for a ``scalar`` build; raises
    ``ValueError`` for another scalar, ``RuntimeError`` when there is no compiler."""
    if scalar not in ("double", "float"):
        raise ValueError(f"scalar must be 'double' or 'float'; got {scalar!r}")
    cxx = compiler()
    if cxx is None:
        raise RuntimeError("no host C++ compiler (g++) on PATH")
    return cxx, ".dylib" if sys.platform == "darwin" else ".so"


def build_host_library(out_dir, scalar: str = "double") -> Path:
    """Compile the core's C ABI into ``out_dir`` (cached by source hash); returns its path.

    Raises ``RuntimeError`` when there is no compiler or the build fails (with its output).
    """
    cxx, suffix = _host_library_compiler(scalar)
    name = f"libfpic_core_{scalar}_{source_hash(scalar)}{suffix}"
    return _compile(cxx, FLAGS, scalar, Path(out_dir) / name)


def build_arm_object(out_dir, scalar: str = "float") -> Path:
    """Compile the core for the Cortex-M3 (``ARM_FLAGS``) into ``out_dir``; returns the object.

    ``scalar`` defaults to float, the type the DUE runs (no FPU: soft float either way).
    Raises ``RuntimeError`` when ``arm-none-eabi-g++`` is missing or the build fails.
    """
    if scalar not in ("double", "float"):
        raise ValueError(f"scalar must be 'double' or 'float'; got {scalar!r}")
    cxx = arm_compiler()
    if cxx is None:
        raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    name = f"fpic_core_cortex-m3_{scalar}_{source_hash(scalar, ARM_FLAGS)}.o"
    return _compile(cxx, ARM_FLAGS, scalar, Path(out_dir) / name)


#: Link flags of the bare-metal timing image: newlib-nano's libc/libm with the nosys stubs,
#: libgcc's soft float, our own start-up (timing/startup.cpp) and linker script.
IMAGE_FLAGS = (
    "-ffunction-sections",
    "-fdata-sections",
    "-nostartfiles",
    "--specs=nano.specs",
    "--specs=nosys.specs",
    "-Wl,--gc-sections",
    f"-Wl,-T,{TIMING / 'mps2_an385.ld'}",
)
IMAGE_OPTS = ("-O2", "-Os")  # -Os: what the Arduino SAM core builds with
#: The timing programs: the controller variants (main.cpp), the whole application tick of
#: core/app.hpp on a fake board (app_main.cpp).
PROGRAMS = {"controllers": "main.cpp", "app": "app_main.cpp", "app_fixed": "app_fixed_main.cpp"}


def _program(program: str) -> Path:
    if program not in PROGRAMS:
        raise ValueError(f"program must be one of {tuple(PROGRAMS)}; got {program!r}")
    return TIMING / PROGRAMS[program]


def build_timing_image(out_dir, opt: str = "-O2", program: str = "controllers") -> Path:
    """Link a Cortex-M3 timing image (``timing/``: start-up and the ``program``, a key of
    ``PROGRAMS``) for qemu's ``mps2-an385`` into ``out_dir`` (cached by source hash); returns
    the ELF's path.

    ``opt`` is one of ``IMAGE_OPTS``. Raises ``RuntimeError`` when ``arm-none-eabi-g++`` is
    missing or the build fails (newlib: Debian's ``libnewlib-arm-none-eabi``).
    """
    if opt not in IMAGE_OPTS:
        raise ValueError(f"opt must be one of {IMAGE_OPTS}; got {opt!r}")
    main = _program(program)
    cxx = arm_compiler()
    if cxx is None:
        raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    flags = tuple(f for f in ARM_FLAGS if f not in ("-c", "-O2")) + (opt, *IMAGE_FLAGS)
    digest = source_hash("timing", flags, (CORE, TIMING))
    name = f"fpic_timing_{program}_mps2-an385_{opt.lstrip('-')}_{digest}.elf"
    sources = (TIMING / "startup.cpp", main)
    return _compile(cxx, flags, "float", Path(out_dir) / name, sources, ("-lm",))


def build_timing_host(out_dir, program: str = "controllers") -> Path:
    """Compile a timing program (a key of ``PROGRAMS``) as a host program (stdio, no ticks)
    into ``out_dir``; its printed outputs are what the qemu run of the image is compared
    with."""
    main = _program(program)
    cxx = compiler()
    if cxx is None:
        raise RuntimeError("no host C++ compiler (g++) on PATH")
    flags = tuple(f for f in FLAGS if f not in ("-shared", "-fPIC"))
    name = f"fpic_timing_{program}_host_{source_hash('timing', flags, (CORE, TIMING))}"
    sources = (main, TIMING / "host.cpp")
    return _compile(cxx, flags, "double", Path(out_dir) / name, sources)


def build_variant_library(out_dir, scalar: str = "double") -> Path:
    """Compile the fast variant's C ABI (``timing/variant_capi.cpp``: ``FixedSumController``,
    functions ``fpicx_*``) with the host flags into ``out_dir``; returns the library's path."""
    cxx, suffix = _host_library_compiler(scalar)
    name = f"libfpic_fixedsum_{scalar}_{source_hash(scalar, FLAGS, (CORE, TIMING))}{suffix}"
    return _compile(cxx, FLAGS, scalar, Path(out_dir) / name, (TIMING / "variant_capi.cpp",))


QEMU_RIG = Path(__file__).resolve().parent / "qemu_rig"
#: The qemu rig's spring loads (fpic_jax.motor_params) and their -DFPIC_RIG_LOAD values.
QEMU_RIG_LOADS = {"none": 0, "1": 1, "2": 2}


def build_qemu_rig_image(out_dir, load: str = "1") -> Path:
    """Link the qemu rig image (``qemu_rig/main.cpp`` with ``timing/startup.cpp`` and
    ``timing/mps2_an385.ld``) for spring load ``load`` ("none", "1" or "2") into ``out_dir``
    (cached by source hash); returns the ELF's path. Raises ``RuntimeError`` when
    ``arm-none-eabi-g++`` is missing or the build fails."""
    load = str(load)
    if load not in QEMU_RIG_LOADS:
        raise ValueError(f"load must be one of {tuple(QEMU_RIG_LOADS)}; got {load!r}")
    cxx = arm_compiler()
    if cxx is None:
        raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    flags = tuple(f for f in ARM_FLAGS if f != "-c") + IMAGE_FLAGS
    flags += (f"-DFPIC_RIG_LOAD={QEMU_RIG_LOADS[load]}",)
    digest = source_hash("float", flags, (CORE, TIMING, QEMU_RIG))
    name = f"fpic_qemu_rig_load-{load}_mps2-an385_{digest}.elf"
    sources = (TIMING / "startup.cpp", QEMU_RIG / "main.cpp")
    return _compile(cxx, flags, "float", Path(out_dir) / name, sources, ("-lm",))


#: What the Arduino SAM core passes to g++ (platform.txt), with C++17 instead of its gnu++11
#: (the core needs C++17: README's build instructions override the flag the same way).
DUE_FLAGS = (
    "-std=gnu++17",
    "-mcpu=cortex-m3",
    "-mthumb",
    "-Os",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-ffunction-sections",
    "-fdata-sections",
    "-nostdlib",
    "-fno-threadsafe-statics",
    "-fno-rtti",
    "-fno-exceptions",
    "-DF_CPU=84000000L",
    "-DARDUINO_SAM_DUE",
    "-DARDUINO_ARCH_SAM",
    "-D__SAM3X8E__",
    "-c",
)


def stage_due_sketch(dest) -> Path:
    """Write the DUE sketch folder ``dest/due`` (``due.ino``, ``due_board.{hpp,cpp}``, and every
    ``core/*.hpp`` in ``src/fpic/``: the Arduino builder compiles a sketch's ``src/`` and copies
    the sketch elsewhere, so the core cannot be reached by a relative path); returns it. Only
    headers are copied (the host ABIs in ``core/*.cpp`` stay out of the board build)."""
    sketch = Path(dest) / "due"
    (sketch / "src" / "fpic").mkdir(parents=True, exist_ok=True)
    for path in sorted(DUE.glob("*.ino")) + sorted(DUE.glob("*.[ch]pp")):
        shutil.copy2(path, sketch / path.name)
    for path in sorted(CORE.glob("*.hpp")):
        shutil.copy2(path, sketch / "src" / "fpic" / path.name)
    return sketch


def check_due_sketch(out_dir, defines: tuple[str, ...] = ()) -> list[Path]:
    """Stage the sketch into ``out_dir`` and compile each of its translation units (``due.ino``
    as C++, with ``Arduino.h`` included first as the Arduino builder does, and
    ``due_board.cpp``) with ``arm-none-eabi-g++`` and ``DUE_FLAGS`` against ``due/stubs``;
    returns the objects. ``defines``: extra macros, e.g. ``("FPIC_ENCODER_ISR",)`` for the
    pin-interrupt decoder. Raises ``RuntimeError`` when the compiler is missing or a unit
    fails."""
    cxx = arm_compiler()
    if cxx is None:
        raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    sketch = stage_due_sketch(out_dir)
    objects = []
    for unit, extra in (("due.ino", ("-x", "c++", "-include", "Arduino.h")), ("due_board.cpp", ())):
        obj = sketch / f"{unit}.o"
        macros = [f"-D{d}" for d in defines]
        cmd = [cxx, *DUE_FLAGS, *macros, f"-I{DUE / 'stubs'}", *extra, str(sketch / unit)]
        cmd += ["-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
        objects.append(obj)
    return objects


def _compile(
    cxx: str,
    flags: tuple[str, ...],
    scalar: str,
    target: Path,
    sources: tuple[Path, ...] = (CORE / "capi.cpp",),
    libs: tuple[str, ...] = (),
) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        return target
    tmp = target.with_name(target.name + f".{os.getpid()}.tmp")
    cmd = [cxx, *flags, f"-DFPIC_SCALAR={scalar}", "-o", str(tmp), *map(str, sources), *libs]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    os.replace(tmp, target)
    return target
