"""The DUE sketch (hardware/firmware/due) against the Arduino SAM core's macros, and against the
real core when one is at hand.

- The stub ``due/stubs/Arduino.h`` defines the core's macros that can collide with C++ code
  (``min``, ``max``, ``abs``, ``round``, ``constrain``, ``true``/``false``, ``interrupts()``...)
  exactly as ``cores/arduino/wiring_constants.h`` of arduino:sam 1.6.12 does, after the same C
  headers; the staged sketch compiles against it (``arm-none-eabi-g++``, or the host ``g++`` as
  a syntax check when the ARM compiler is missing), and code that would collide fails against it.
- With ``$FPIC_ARDUINO_SAM_CORE`` naming a real SAM core (a checkout of arduino/ArduinoCore-sam
  at tag 1.6.12) and the ARM toolchain present, the sketch is built and linked against that core
  as the Arduino tools do (``build.build_due_firmware``): no warning from our files, the image
  fits the board, and the sketch's ``__assert_func`` keeps newlib's stdio and malloc out of it.
  Skipped otherwise, with the reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from hardware.firmware import build

STUB = build.DUE / "stubs" / "Arduino.h"

#: The core's macros that collide with ordinary C++ (cores/arduino/wiring_constants.h of
#: arduino:sam 1.6.12, as ``g++ -E -dM`` prints them).
COLLIDING = {
    "min": "#define min(a,b) ((a)<(b)?(a):(b))",
    "max": "#define max(a,b) ((a)>(b)?(a):(b))",
    "abs": "#define abs(x) ((x)>0?(x):-(x))",
    "round": "#define round(x) ((x)>=0?(long)((x)+0.5):(long)((x)-0.5))",
    "constrain": "#define constrain(amt,low,high) ((amt)<(low)?(low):((amt)>(high)?(high):(amt)))",
    "radians": "#define radians(deg) ((deg)*DEG_TO_RAD)",
    "degrees": "#define degrees(rad) ((rad)*RAD_TO_DEG)",
    "sq": "#define sq(x) ((x)*(x))",
    "bit": "#define bit(b) (1UL << (b))",
    "true": "#define true 0x1",
    "false": "#define false 0x0",
    "interrupts": "#define interrupts() __enable_irq()",
    "noInterrupts": "#define noInterrupts() __disable_irq()",
    "DEFAULT": "#define DEFAULT 1",
    "EXTERNAL": "#define EXTERNAL 0",
    "SERIAL": "#define SERIAL 0x0",
    "DISPLAY": "#define DISPLAY 0x1",
}

needs_a_compiler = pytest.mark.skipif(
    build.arm_compiler() is None and build.compiler() is None,
    reason=f"neither {build.ARM_CXX} nor a host g++ on PATH",
)


def _cxx() -> tuple[str, list[str]]:
    """The ARM compiler with the board's flags, else the host g++ (a syntax check)."""
    arm = build.arm_compiler()
    if arm is not None:
        return arm, ["-std=gnu++17", "-mcpu=cortex-m3", "-mthumb"]
    return build.compiler(), ["-std=gnu++17"]


def _macros(cxx: str, flags: list[str], header: str) -> dict[str, str]:
    """``#define`` lines of the macros in COLLIDING after ``#include <header>``."""
    proc = subprocess.run(
        [cxx, *flags, "-E", "-dM", "-x", "c++", "-"],
        input=f"#include <{header}>\n",
        capture_output=True,
        text=True,
        check=True,
    )
    found = {}
    for line in proc.stdout.splitlines():
        match = re.match(r"#define (\w+)", line)
        if match and match[1] in COLLIDING:
            found[match[1]] = line.strip()
    return found


@needs_a_compiler
@pytest.mark.slow
def test_the_stub_defines_the_cores_colliding_macros():
    cxx, flags = _cxx()
    assert _macros(cxx, [*flags, f"-I{STUB.parent}"], "Arduino.h") == COLLIDING


@needs_a_compiler
@pytest.mark.slow
def test_the_stub_macros_behave_as_the_cores():
    """After the stub (as after the core's Arduino.h) the macros are in force for every header
    that follows, <cmath> and <cstdlib> included: ``round`` gives a long, ``true`` an int."""
    cxx, flags = _cxx()
    probe = """
#include <cmath>
#include <cstdlib>
#include <type_traits>
static_assert(min(1, 2) == 1 && max(1, 2) == 2 && abs(-3) == 3, "");
static_assert(constrain(5, 0, 3) == 3 && constrain(-1, 0, 3) == 0, "");
static_assert(std::is_same<decltype(round(2.5)), long>::value, "round is the core's macro");
static_assert(round(2.5) == 3 && round(-2.5) == -3, "");
static_assert(std::is_same<decltype(true), int>::value && false == 0, "true is 0x1");
"""
    cmd = [cxx, *flags, "-fsyntax-only", f"-I{STUB.parent}", "-include", "Arduino.h"]
    proc = subprocess.run([*cmd, "-x", "c++", "-"], input=probe, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


#: Code that compiles on its own and fails after the core's Arduino.h (and the stub).
COLLISIONS = {
    "std::min": "inline int f(int a, int b) { return std::min(a, b); }",
    "std::round": "inline double f(double x) { return std::round(x); }",
    "member round": "struct S { double round() const { return 1.0; } };",
    "numeric_limits max": "inline double f() { return std::numeric_limits<double>::max(); }",
    "<algorithm>": "#include <algorithm>",
}


@needs_a_compiler
@pytest.mark.parametrize("snippet", COLLISIONS.values(), ids=COLLISIONS.keys())
@pytest.mark.slow
def test_code_that_collides_fails_against_the_stub(snippet):
    cxx, flags = _cxx()
    source = f"#include <cmath>\n#include <limits>\n{snippet}\n"
    base = [cxx, *flags, "-fsyntax-only", "-x", "c++", "-"]
    alone = subprocess.run(base, input=source, capture_output=True, text=True)
    assert alone.returncode == 0, alone.stderr
    cmd = [*base[:-3], f"-I{STUB.parent}", "-include", "Arduino.h", *base[-3:]]
    stubbed = subprocess.run(cmd, input=source, capture_output=True, text=True)
    assert stubbed.returncode != 0 and "error" in stubbed.stderr


@needs_a_compiler
@pytest.mark.parametrize("defines", [(), ("FPIC_ENCODER_ISR",)], ids=["qdec", "pin-isr"])
@pytest.mark.slow
def test_the_sketch_compiles_against_the_stub_macros(tmp_path, defines):
    """The staged sketch with every core header under the core's macros: compiled for the
    Cortex-M3 (warnings as errors), or without the ARM compiler a host ``g++ -fsyntax-only``."""
    host = build.arm_compiler() is None
    objects = build.check_due_sketch(tmp_path, defines, host=host)
    assert [o.name for o in objects] == ([] if host else ["due.ino.o", "due_board.cpp.o"])


def test_warnings_are_attributed_to_our_files_or_the_cores(tmp_path):
    ours = tmp_path / "due"
    core = tmp_path / "core"
    stderr = "\n".join(
        [
            f"In file included from {ours}/due_board.cpp:12:",
            f"{core}/libsam/include/adc.h:40:5: warning: this use of \"defined\" may not be"
            " portable [-Wexpansion-to-defined]",
            f"{core}/variants/arduino_due_x/variant.h:89:40: warning: comparison of integer"
            " expressions of different signedness [-Wsign-compare]",
            "   89 | #define digitalPinToInterrupt(p)  ((p) < NUM_DIGITAL_PINS ? (p) : -1)",
            f"{ours}/due_board.cpp:45:21: note: in expansion of macro 'digitalPinToInterrupt'",
            f"{ours}/src/fpic/app.hpp: In member function 'void f()':",
            f"{ours}/src/fpic/app.hpp:3:9: warning: unused variable 'x' [-Wunused-variable]",
        ]
    )
    mine, others = build._split_warnings(stderr, ours)
    assert others == 1
    assert len(mine) == 2 and "digitalPinToInterrupt" in mine[0] and "unused" in mine[1]


# -- against the real SAM core ($FPIC_ARDUINO_SAM_CORE) --------------------------------------------

needs_real_core = pytest.mark.skipif(
    not os.environ.get(build.SAM_CORE_ENV, "").strip() or build.arm_compiler() is None,
    reason=(
        f"{build.SAM_CORE_ENV} is not set (or no {build.ARM_CXX}): point it at an Arduino SAM "
        "core (a checkout of github.com/arduino/ArduinoCore-sam at tag 1.6.12, or "
        "~/.arduino15/packages/arduino/hardware/sam/1.6.12) to build the sketch against it"
    ),
)
#: The sketch's builds: the board image, the pin-interrupt decoder, newlib's __assert_func.
VARIANTS = {
    "default": (),
    "pin-isr": ("FPIC_ENCODER_ISR",),
    "newlib-assert": ("FPIC_NEWLIB_ASSERT",),
}
#: Stack on top of the static RAM: App's deepest path is ≈ 2.4 KB (hardware/firmware/README.md),
#: the USB and timer interrupts a few hundred bytes.
STACK_MARGIN = 8 * 1024
#: What newlib's stdio and heap would bring (what the sketch's __assert_func keeps out).
STDIO_AND_HEAP = re.compile(r"_?malloc|_malloc_r|_free_r|_?v?f?i?printf|_vfiprintf_r|abort|__sinit")


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    out = tmp_path_factory.mktemp("due_core")
    return {name: build.build_due_firmware(out, defines=d) for name, d in VARIANTS.items()}


def _defined(elf) -> set[str]:
    nm = shutil.which(build.ARM_CXX.replace("g++", "nm"))
    cmd = [nm, "--defined-only", "--format=just-symbols", str(elf)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return set(out.split())


@needs_real_core
@pytest.mark.parametrize("name", VARIANTS)
@pytest.mark.slow
def test_the_sketch_builds_against_the_real_core_without_warnings_of_ours(firmware, name):
    fw = firmware[name]
    assert fw.bin.is_file() and fw.flash == fw.bin.stat().st_size > 0
    assert not fw.sketch_warnings, "\n\n".join(fw.sketch_warnings)
    assert "-std=gnu++17" in fw.commands[0]


@needs_real_core
@pytest.mark.parametrize("name", VARIANTS)
@pytest.mark.slow
def test_the_image_fits_the_due(firmware, name):
    """Code and data in flash bank 0 (the storage pages at the end of bank 1 are programmed
    while the code runs from bank 0), static RAM with room for the stack."""
    fw = firmware[name]
    assert fw.flash <= build.DUE_FLASH_BANK, fw.sections
    assert fw.ram + STACK_MARGIN <= build.DUE_RAM_SIZE, fw.sections


@needs_real_core
@pytest.mark.slow
def test_the_assert_handler_keeps_stdio_and_malloc_out(firmware):
    """libsam's PWM driver asserts; with newlib's __assert_func the image carries fiprintf and
    malloc (measured with arduino:sam 1.6.12 and gcc 12.2.1: .bin 58 980 B, RAM 19 996 B);
    with the sketch's it does not (45 556 B, 18 536 B)."""
    ours, newlib = firmware["default"], firmware["newlib-assert"]
    mine = _defined(ours.elf)
    assert "__assert_func" in mine
    assert not sorted(s for s in mine if STDIO_AND_HEAP.fullmatch(s))
    theirs = _defined(newlib.elf)
    assert {"_malloc_r", "_vfiprintf_r"} <= theirs
    assert newlib.flash - ours.flash > 8 * 1024
    assert newlib.ram > ours.ram
