"""The firmware core builds for the DUE's Cortex-M3 (``arm-none-eabi-g++ -mcpu=cortex-m3
-mthumb``, warnings as errors, no exceptions, no RTTI) and needs nothing from the C++ runtime
but libm and memcpy/memset: no heap, no exceptions. Skipped when the ARM toolchain (Debian:
``gcc-arm-none-eabi libnewlib-arm-none-eabi``) is not on PATH."""

from __future__ import annotations

import re
import shutil
import struct
import subprocess

import pytest

from hardware.firmware.build import ARM_CXX, CORE, build_arm_object, translation_units

EM_ARM = 40
# Undefined symbols an object may have: soft-float helpers, libm, memcpy/memset.
ALLOWED = re.compile(
    r"__aeabi_\w+|memcpy|memset|(asin|exp|expm1|floor|log|log1p|nearbyint|sin|cos|sqrt|tan|tanh|fabs|round)f?"
)
# What a heap or exceptions would pull in.
FORBIDDEN = re.compile(r"malloc|calloc|realloc|free|_Zn[wa]\w*|_Zd[la]\w*|__cxa_\w+|_Unwind\w*")


@pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")
def test_the_translation_units_include_every_core_header():
    """Every core header is compiled by some translation unit of the builds (the C ABI, the
    timing image, the fast variant's ABI), so none escapes the warning-free build."""
    included = set()
    for unit in translation_units():
        deps = subprocess.run(
            ["g++", "-std=c++17", "-MM", str(unit)], capture_output=True, text=True, check=True
        ).stdout
        included |= {p.rsplit("/", 1)[-1] for p in deps.split()}
    headers = {p.name for p in CORE.glob("*.hpp")}
    assert headers and not headers - included, sorted(headers - included)


@pytest.mark.skipif(shutil.which(ARM_CXX) is None, reason=f"no {ARM_CXX} on PATH")
@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.slow
def test_core_builds_for_cortex_m3(tmp_path, scalar):
    obj = build_arm_object(tmp_path, scalar=scalar)
    elf = obj.read_bytes()
    assert elf[:4] == b"\x7fELF" and elf[4] == 1 and elf[5] == 1  # 32-bit, little-endian
    assert struct.unpack_from("<H", elf, 18)[0] == EM_ARM
    assert build_arm_object(tmp_path, scalar=scalar) == obj  # cached
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        return
    undefined = subprocess.run(
        [nm, "-u", "--format=just-symbols", str(obj)], capture_output=True, text=True, check=True
    ).stdout.split()
    assert undefined and not [s for s in undefined if FORBIDDEN.fullmatch(s)]
    assert all(ALLOWED.fullmatch(s) for s in undefined), undefined
