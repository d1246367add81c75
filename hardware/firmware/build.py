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
stub ``Arduino.h`` of ``due/stubs`` (a compile check; ``host=True``: a syntax check with the host
``g++`` where the ARM compiler is missing); ``build_due_firmware(out_dir, core)`` builds and links
the whole board image against a real Arduino SAM core (``arduino:sam``, e.g. a checkout of
arduino/ArduinoCore-sam 1.6.12 named by ``$FPIC_ARDUINO_SAM_CORE``) as the Arduino tools do.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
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
PROGRAMS = {
    "controllers": "main.cpp",
    "app": "app_main.cpp",
    "app_fixed": "app_fixed_main.cpp",
    "kernels": "kernels_main.cpp",  # exact vs soe kernels at H = 350, 2000 (issue 12)
}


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


def check_due_sketch(out_dir, defines: tuple[str, ...] = (), host: bool = False) -> list[Path]:
    """Stage the sketch into ``out_dir`` and compile each of its translation units (``due.ino``
    as C++, with ``Arduino.h`` included first as the Arduino builder does, and
    ``due_board.cpp``) with ``arm-none-eabi-g++`` and ``DUE_FLAGS`` against ``due/stubs``;
    returns the objects. ``defines``: extra macros, e.g. ``("FPIC_ENCODER_ISR",)`` for the
    pin-interrupt decoder. ``host=True``: the host ``g++`` with ``-fsyntax-only`` instead (the
    same flags less the ARM ones: a check of the C++ and of the stub's macros where the ARM
    compiler is missing; returns no objects). Raises ``RuntimeError`` when the compiler is
    missing or a unit fails."""
    if host:
        cxx = compiler()
        flags = [f for f in DUE_FLAGS if f not in ("-mcpu=cortex-m3", "-mthumb", "-c")]
        flags.append("-fsyntax-only")
        if cxx is None:
            raise RuntimeError("no host C++ compiler (g++) on PATH")
    else:
        cxx, flags = arm_compiler(), list(DUE_FLAGS)
        if cxx is None:
            raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    sketch = stage_due_sketch(out_dir)
    objects = []
    for unit, extra in (("due.ino", ("-x", "c++", "-include", "Arduino.h")), ("due_board.cpp", ())):
        obj = sketch / f"{unit}.o"
        macros = [f"-D{d}" for d in defines]
        cmd = [cxx, *flags, *macros, f"-I{DUE / 'stubs'}", *extra, str(sketch / unit)]
        cmd += [] if host else ["-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
        if not host:
            objects.append(obj)
    return objects


# -- the board image against a real Arduino SAM core -----------------------------------------------

#: The environment variable naming a real Arduino SAM core: a checkout of
#: github.com/arduino/ArduinoCore-sam (tag 1.6.12) or the installed
#: ``~/.arduino15/packages/arduino/hardware/sam/1.6.12``.
SAM_CORE_ENV = "FPIC_ARDUINO_SAM_CORE"
#: What arduino-cli passes as ``-DARDUINO`` (``runtime.ide.version``).
ARDUINO_VERSION = "10607"
#: The Arduino DUE's memories (variants/arduino_due_x/linker_scripts/gcc/flash.ld): 512 KB of
#: flash in two 256 KB banks (the code runs from bank 0), 96 KB of SRAM.
DUE_FLASH_BANK = 256 * 1024
DUE_RAM_SIZE = 96 * 1024


def sam_core() -> Path | None:
    """The Arduino SAM core named by ``$FPIC_ARDUINO_SAM_CORE``, or ``None`` when the variable
    is unset or empty. Raises ``RuntimeError`` when it names something else than a SAM core
    (``cores/arduino/Arduino.h``, ``variants/arduino_due_x``, ``system/libsam``)."""
    value = os.environ.get(SAM_CORE_ENV, "").strip()
    if not value:
        return None
    core = Path(value).expanduser()
    _check_sam_core(core)
    return core


def _check_sam_core(core: Path) -> None:
    need = (
        "cores/arduino/Arduino.h",
        "variants/arduino_due_x/variant.cpp",
        "variants/arduino_due_x/libsam_sam3x8e_gcc_rel.a",
        "variants/arduino_due_x/linker_scripts/gcc/flash.ld",
        "system/libsam/chip.h",
        "system/CMSIS/CMSIS/Include/core_cm3.h",
    )
    missing = [p for p in need if not (core / p).is_file()]
    if missing:
        raise RuntimeError(f"{core} is not an Arduino SAM core (arduino:sam): no {missing}")


def sam_core_version(core) -> str:
    """The ``version=`` of the core's ``platform.txt`` (``""`` when it has none)."""
    text = (Path(core) / "platform.txt").read_text(errors="replace")
    match = re.search(r"^version=(.*)$", text, re.M)
    return match.group(1).strip() if match else ""


@dataclass
class DueFirmware:
    """A board image built by ``build_due_firmware``."""

    elf: Path
    bin: Path
    #: bytes written to flash (the ``.bin``: code, read-only data, initialised data)
    flash: int
    #: static RAM: ``.relocate`` (initialised data) + ``.bss``; the stack comes on top
    ram: int
    #: the ELF's section sizes (``arm-none-eabi-size -A``)
    sections: dict[str, int]
    #: compiler warnings located in the sketch's files (its ``.ino``, ``due_board.*`` and the
    #: core headers in ``src/fpic``), each with its notes; must be empty
    sketch_warnings: list[str]
    #: how many warnings the compiler gave in the SAM core's own headers (not ours; the core's
    #: CMSIS/libsam headers warn under ``-Wall -Wextra -std=gnu++17``)
    core_header_warnings: int
    core_version: str
    compiler_version: str
    commands: list[list[str]] = field(default_factory=list)


def _sam_includes(core: Path) -> list[str]:
    system = core / "system"
    return [
        f"-I{system / 'libsam'}",
        f"-I{system / 'CMSIS' / 'CMSIS' / 'Include'}",
        f"-I{system / 'CMSIS' / 'Device' / 'ATMEL'}",
        f"-I{core / 'cores' / 'arduino'}",
        f"-I{core / 'variants' / 'arduino_due_x'}",
    ]


def _sam_flags(core: Path) -> tuple[list[str], list[str], list[str], list[str]]:
    """platform.txt's and boards.txt's (arduino_due_x) compile flags: common, C, C++, asm."""
    common = [
        "-mcpu=cortex-m3",
        "-mthumb",
        "-DF_CPU=84000000L",
        f"-DARDUINO={ARDUINO_VERSION}",
        "-DARDUINO_SAM_DUE",
        "-DARDUINO_ARCH_SAM",
        "-D__SAM3X8E__",
        "-DUSB_VID=0x2341",
        "-DUSB_PID=0x003e",
        "-DUSBCON",
        '-DUSB_MANUFACTURER="Arduino LLC"',
        '-DUSB_PRODUCT="Arduino Due"',
        *_sam_includes(core),
    ]
    c = ["-c", "-g", "-Os", "-std=gnu11", "-ffunction-sections", "-fdata-sections", "-nostdlib"]
    c += ["--param", "max-inline-insns-single=500", "-Dprintf=iprintf"]
    cxx = ["-c", "-g", "-Os", "-std=gnu++11", "-ffunction-sections", "-fdata-sections"]
    cxx += ["-nostdlib", "-fno-threadsafe-statics", "--param", "max-inline-insns-single=500"]
    cxx += ["-fno-rtti", "-fno-exceptions", "-std=gnu++17"]  # compiler.cpp.extra_flags last
    asm = ["-c", "-g", "-x", "assembler-with-cpp"]
    return common, c, cxx, asm


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    return proc


def _sam_core_archive(out_dir: Path, core: Path, cxx: str) -> tuple[Path, Path]:
    """Compile the core (``cores/arduino``: ``core.a``) and the variant (``variant.o``) as the
    Arduino builder does, at its default warning level (``-w``); cached in ``out_dir`` by a hash
    of their sources, headers and flags."""
    common, cflags, cxxflags, asmflags = _sam_flags(core)
    sources = sorted(
        p
        for p in (core / "cores" / "arduino").rglob("*")
        if p.suffix in (".c", ".cpp", ".S") and p.is_file()
    )
    variant = core / "variants" / "arduino_due_x" / "variant.cpp"
    headers = sorted((core / "cores" / "arduino").rglob("*.h"))
    headers += sorted((core / "variants" / "arduino_due_x").glob("*.h"))
    h = hashlib.sha256()
    for path in (*sources, variant, *headers):
        h.update(str(path.relative_to(core)).encode())
        h.update(path.read_bytes())
    h.update(" ".join(common + cflags + cxxflags + asmflags + [cxx]).encode())
    folder = out_dir / f"sam-core-{h.hexdigest()[:16]}"
    archive, variant_obj = folder / "core.a", folder / "variant.o"
    if archive.exists() and variant_obj.exists():
        return archive, variant_obj
    folder.mkdir(parents=True, exist_ok=True)
    gcc = str(Path(cxx).with_name(Path(cxx).name.replace("g++", "gcc")))

    def command(src: Path, obj: Path) -> list[str]:
        if src.suffix == ".c":
            return [gcc, *cflags, "-w", *common, str(src), "-o", str(obj)]
        if src.suffix == ".S":
            return [gcc, *asmflags, *common, str(src), "-o", str(obj)]
        return [cxx, *cxxflags, "-w", *common, str(src), "-o", str(obj)]

    jobs = [
        (src, folder / (str(src.relative_to(core)).replace("/", "_") + ".o")) for src in sources
    ]
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(lambda job: _run(command(*job)), jobs))
    _run(command(variant, variant_obj))
    ar = str(Path(cxx).with_name(Path(cxx).name.replace("g++", "ar")))
    tmp = archive.with_name(f"core.{os.getpid()}.a")
    tmp.unlink(missing_ok=True)
    _run([ar, "rcs", str(tmp), *(str(obj) for _, obj in jobs)])
    os.replace(tmp, archive)
    return archive, variant_obj


_WARNING = re.compile(r"^(?P<path>[^\s:][^:]*):\d+:(?:\d+:)? warning: ")
_NOTE = re.compile(r"^(?P<path>[^\s:][^:]*):\d+:(?:\d+:)? note: ")


def _split_warnings(stderr: str, ours: Path) -> tuple[list[str], int]:
    """The warnings of a compiler's output, split into those located in our files (under
    ``ours``: at the warning itself or at a macro expansion of its notes) and a count of the
    others (the core's headers)."""
    mine, others = [], 0
    ours = ours.resolve()

    def is_ours(path: str) -> bool:
        try:
            Path(path).resolve().relative_to(ours)
            return True
        except ValueError:
            return False

    lines = stderr.splitlines()
    for i, line in enumerate(lines):
        match = _WARNING.match(line)
        if not match:
            continue
        block = [line]
        for nxt in lines[i + 1 :]:
            if _WARNING.match(nxt) or " error: " in nxt or nxt.startswith("In file included"):
                break
            if ": In function" in nxt or ": In member function" in nxt:
                break
            block.append(nxt)
        paths = [match["path"]] + [m["path"] for m in map(_NOTE.match, block[1:]) if m]
        if any(is_ours(p) for p in paths):
            mine.append("\n".join(block))
        else:
            others += 1
    return mine, others


def build_due_firmware(out_dir, core=None, defines: tuple[str, ...] = ()) -> DueFirmware:
    """Build the DUE board image against a real Arduino SAM core as ``arduino-cli compile
    --fqbn arduino:sam:arduino_due_x --warnings all`` with ``compiler.cpp.extra_flags=
    -std=gnu++17`` does (the flags and link line of the core's ``platform.txt`` and
    ``boards.txt``), with this machine's ``arm-none-eabi-g++``:

    - the core (``cores/arduino``) into ``core.a`` and the variant (``variant.cpp``) at the
      tools' default warning level (``-w``), cached in ``out_dir``;
    - the staged sketch's ``due.ino`` (as C++ with ``Arduino.h`` first) and ``due_board.cpp``
      with ``-Wall -Wextra``; the warnings located in our files are returned, not raised;
    - the link with the variant's ``flash.ld``, ``libsam_sam3x8e_gcc_rel.a``, libm and libgcc;
      ``objcopy -O binary`` gives the ``.bin`` that bossac writes.

    ``core``: the core's folder (default ``$FPIC_ARDUINO_SAM_CORE``); ``defines``: extra macros
    for the sketch (``FPIC_ENCODER_ISR``, ``FPIC_NEWLIB_ASSERT``). Raises ``RuntimeError`` when
    the compiler or the core is missing or a step fails."""
    cxx = arm_compiler()
    if cxx is None:
        raise RuntimeError(f"no {ARM_CXX} on PATH (Debian: apt-get install gcc-arm-none-eabi)")
    core = Path(core).expanduser() if core is not None else sam_core()
    if core is None:
        raise RuntimeError(f"no SAM core: set {SAM_CORE_ENV}=/path/to/ArduinoCore-sam")
    core = core.resolve()
    _check_sam_core(core)
    out_dir = Path(out_dir)
    archive, variant_obj = _sam_core_archive(out_dir, core, cxx)
    common, _, cxxflags, _ = _sam_flags(core)
    tag = "-".join(d.lower() for d in defines) or "default"
    work = out_dir / f"sketch-{tag}"
    shutil.rmtree(work, ignore_errors=True)
    sketch = stage_due_sketch(work)
    macros = [f"-D{d}" for d in defines]
    objects, warnings, others, commands = [], [], 0, []
    for unit, extra in (("due.ino", ["-x", "c++", "-include", "Arduino.h"]), ("due_board.cpp", [])):
        obj = work / f"{unit}.o"
        cmd = [cxx, *cxxflags, "-Wall", "-Wextra", *common, *macros, *extra, str(sketch / unit)]
        cmd += ["-o", str(obj)]
        commands.append(cmd)
        proc = _run(cmd)
        mine, theirs = _split_warnings(proc.stderr, sketch)
        warnings += mine
        others += theirs
        objects.append(obj)
    variant = core / "variants" / "arduino_due_x"
    elf, binary = work / "due.ino.elf", work / "due.ino.bin"
    gcc = str(Path(cxx).with_name(Path(cxx).name.replace("g++", "gcc")))
    link = [gcc, "-mcpu=cortex-m3", "-mthumb", "-Os", "-Wl,--gc-sections"]
    link += [f"-T{variant / 'linker_scripts' / 'gcc' / 'flash.ld'}"]
    link += [f"-Wl,-Map,{work / 'due.ino.map'}", "-o", str(elf), f"-L{work}"]
    link += ["-Wl,--cref", "-Wl,--check-sections", "-Wl,--gc-sections"]
    link += ["-Wl,--entry=Reset_Handler", "-Wl,--unresolved-symbols=report-all"]
    link += ["-Wl,--warn-common", "-Wl,--warn-section-align", "-Wl,--start-group"]
    for sym in ("_sbrk", "link", "_close", "_fstat", "_isatty", "_lseek", "_read", "_write"):
        link += ["-u", sym]
    link += ["-u", "_exit", "-u", "kill", "-u", "_getpid"]
    link += [*map(str, objects), str(variant_obj), str(variant / "libsam_sam3x8e_gcc_rel.a")]
    link += [str(archive), "-Wl,--end-group", "-lm", "-lgcc"]
    commands.append(link)
    _run(link)
    objcopy = str(Path(cxx).with_name(Path(cxx).name.replace("g++", "objcopy")))
    _run([objcopy, "-O", "binary", str(elf), str(binary)])
    size = str(Path(cxx).with_name(Path(cxx).name.replace("g++", "size")))
    sections = {}
    for line in _run([size, "-A", str(elf)]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    version = _run([cxx, "--version"]).stdout.splitlines()[0]
    return DueFirmware(
        elf=elf,
        bin=binary,
        flash=binary.stat().st_size,
        ram=sections.get(".relocate", 0) + sections.get(".bss", 0),
        sections=sections,
        sketch_warnings=warnings,
        core_header_warnings=others,
        core_version=sam_core_version(core),
        compiler_version=version,
        commands=commands,
    )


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
