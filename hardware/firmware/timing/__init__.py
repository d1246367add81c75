"""Run the Cortex-M3 timing image under qemu and read what it prints.

``run_image(elf)`` boots the image (``build.build_timing_image``) on ``qemu-system-arm -M
mps2-an385`` with ``-icount shift=0`` (the virtual clock advances 1 ns per instruction) and
semihosting, and returns its text; ``parse(text)`` turns it into one ``Run`` per controller
variant × scalar × block × H, and the calibration (timer ticks of a loop of known instruction
count). The timer ticks are instruction counts (40 per tick at mps2-an385's 25 MHz timer clock,
checked by the calibration), not Cortex-M3 cycles: see ``Run.instructions_per_step``.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

QEMU = "qemu-system-arm"


def qemu() -> str | None:
    """``qemu-system-arm`` (Debian: ``apt-get install qemu-system-arm``), or ``None``."""
    return shutil.which(QEMU)


def run_image(elf, timeout: float = 120.0) -> str:
    """Boot ``elf`` on qemu's mps2-an385 (Cortex-M3) under ``-icount shift=0``; returns what it
    wrote through semihosting. Raises ``RuntimeError`` when qemu is missing, the image exits
    with an error, or it does not finish within ``timeout`` s."""
    exe = qemu()
    if exe is None:
        raise RuntimeError(f"no {QEMU} on PATH (Debian: apt-get install qemu-system-arm)")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "semihosting.txt"
        cmd = [
            exe,
            *("-M", "mps2-an385", "-cpu", "cortex-m3", "-nographic"),
            *("-monitor", "none", "-serial", "none"),
            *("-chardev", f"file,id=sh,path={out}"),
            *("-semihosting-config", "enable=on,target=native,chardev=sh"),
            *("-icount", "shift=0", "-kernel", str(elf)),
        ]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"{QEMU} did not finish within {timeout} s: {elf}") from exc
        text = out.read_text() if out.exists() else ""
        if proc.returncode != 0 or not text.endswith("end\n"):
            raise RuntimeError(
                f"{' '.join(cmd)} exited with {proc.returncode}:\n{proc.stderr}\n{text[-2000:]}"
            )
        return text


@dataclass
class Run:
    """One controller over the scenario: outputs (pwm, q̈Des, angle) per step, status bits,
    timer ticks per step (0 on the host), and the steady steps (the history ring full)."""

    variant: str
    scalar: str
    block: str
    H: int
    dt: float
    outputs: np.ndarray  # (steps, 3)
    status: np.ndarray  # (steps,)
    ticks: np.ndarray  # (steps,)
    steady_ticks: int
    steady_steps: int

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.variant, self.scalar, self.block, self.H)

    def instructions_per_step(self, per_tick: float) -> float:
        """Mean instructions of a steady step (``per_tick``: ``Timing.instructions_per_tick``)."""
        return self.steady_ticks * per_tick / self.steady_steps

    def max_instructions(self, per_tick: float) -> float:
        """The most instructions any step took (to one tick)."""
        return float(self.ticks.max()) * per_tick


@dataclass
class AppRun:
    """The application tick (``app_main.cpp``): the duty written to the bridge and the timer
    ticks of ``tick()`` and ``poll()`` per control period; whether START started the
    experiment, and the bytes the app sent."""

    scalar: str
    duty: np.ndarray
    tick_ticks: np.ndarray
    poll_ticks: np.ndarray
    running: bool
    bytes_sent: int

    def tick_instructions(self, per_tick: float, steady_from: int = 350) -> float:
        """Mean instructions of ``tick()`` from step ``steady_from`` on (the history full)."""
        return float(self.tick_ticks[steady_from:].mean()) * per_tick


@dataclass
class Timing:
    runs: dict[tuple[str, str, str, int], Run]
    calib_ticks: int
    calib_instructions: int
    app: AppRun | None = None

    @property
    def instructions_per_tick(self) -> float:
        """Instructions per timer tick, from the calibration loop (0 on the host)."""
        return self.calib_instructions / self.calib_ticks if self.calib_ticks else 0.0


def _double(hex_bits: str) -> float:
    return struct.unpack("<d", int(hex_bits, 16).to_bytes(8, "little"))[0]


def parse(text: str) -> Timing:
    """Parse the image's (or the host program's) output; raises ``ValueError`` on a line that
    does not fit ``timing/main.cpp``'s format."""
    runs: dict = {}
    calib = (0, 0)
    cur = None
    rows: list = []
    app = None
    app_rows: list = []
    for n, line in enumerate(text.splitlines(), 1):
        f = line.split()
        if not f:
            continue
        if f[0] == "run" and len(f) == 6:
            cur, rows = (f[1], f[2], f[3], int(f[4]), _double(f[5])), []
        elif f[0] == "o" and len(f) == 7 and cur is not None:
            rows.append((*map(_double, f[2:5]), int(f[5]), int(f[6])))
        elif f[0] == "t" and len(f) == 5 and cur is not None:
            a = np.array(rows)
            status, ticks = a[:, 3].astype(int), a[:, 4].astype(int)
            run = Run(*cur, a[:, :3], status, ticks, int(f[2]), int(f[3]))
            runs[run.key] = run
            cur = None
        elif f[0] == "app" and len(f) == 2:
            app = f[1]
        elif f[0] == "a" and len(f) == 5 and app is not None:
            app_rows.append((_double(f[2]), int(f[3]), int(f[4])))
        elif f[0] == "A" and len(f) == 4 and isinstance(app, str):
            a = np.array(app_rows).reshape(-1, 3)
            app = AppRun(
                app, a[:, 0], a[:, 1].astype(int), a[:, 2].astype(int), f[1] == "1", int(f[2])
            )
        elif f[0] == "calib" and len(f) == 3:
            calib = (int(f[1]), int(f[2]))
        elif f[0] != "end":
            raise ValueError(f"line {n} not in the timing format: {line!r}")
    if not runs and not isinstance(app, AppRun):
        raise ValueError("no runs in the timing output")
    return Timing(runs, *calib, app=app if isinstance(app, AppRun) else None)
