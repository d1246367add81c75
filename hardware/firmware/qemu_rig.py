"""The rig's ARM firmware on qemu, its UART on a pseudo-terminal: a rig the host tools can open.

:class:`QemuRig` builds (once, cached) the qemu rig image (``qemu_rig/``:
``App<float, QemuBoard, FixedSumController<float>>``, what the DUE sketch runs, with the motor
and spring load emulated inside the image) and boots it on ``qemu-system-arm -M mps2-an385``
with ``-serial pty``; ``.port`` is the pty's path, which :class:`hardware.client.RigClient`,
``fpic rig export --port`` and ``fpic rig run --port`` open like a board's serial port.
Experiments run in virtual time (as fast as qemu goes, paced by the host's reading); the
watchdog is on qemu's clock, which follows the wall clock (the host's heartbeats feed it).

    with QemuRig(load="1") as rig:
        with RigClient(rig.port, timeout=2.0) as client:
            ...

From a shell (the port is printed; Ctrl-C stops qemu)::

    python -m hardware.firmware.qemu_rig --load 1
    fpic rig export gains.json --port /dev/pts/N && fpic rig run --port /dev/pts/N ...

qemu's pty backend notices a host that opens (or reopens) the pty within about a second; until
then it drops what the firmware sends, so the first request may need a retry (RigClient retries).
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import fpic_jax as fj

QEMU = "qemu-system-arm"
_PTY = re.compile(rb"char device redirected to (/dev/\S+)")


def qemu() -> str | None:
    """``qemu-system-arm`` (Debian: ``apt-get install qemu-system-arm``), or ``None``."""
    return shutil.which(QEMU)


class QemuRig:
    """qemu running the rig image with UART0 on a pty. ``close()`` (or leaving the ``with``)
    kills qemu.

    Args:
        load: the emulated spring load "none", "1" or "2" (a build option of the image).
        image: an image to boot instead of building one (``build.build_qemu_rig_image``).
        out_dir: where the image is built (default: the firmware cache of ``bindings``).
        start_timeout: seconds to wait for qemu to name its pty.

    Raises ``RuntimeError`` when qemu or ``arm-none-eabi-g++`` is missing, the build fails, or
    qemu does not start.
    """

    def __init__(self, load: str = "1", image=None, out_dir=None, start_timeout: float = 20.0):
        exe = qemu()
        if exe is None:
            raise RuntimeError(f"no {QEMU} on PATH (Debian: apt-get install qemu-system-arm)")
        if image is None:
            from .bindings import cache_dir
            from .build import build_qemu_rig_image

            image = build_qemu_rig_image(out_dir if out_dir is not None else cache_dir(), load)
        self.image = Path(image)
        self.cmd = [
            exe,
            *("-M", "mps2-an385", "-cpu", "cortex-m3", "-nographic"),
            *("-kernel", str(self.image), "-serial", "pty", "-monitor", "none"),
            # semihosting only for start-up's fault report ("fault", exit 3)
            *("-semihosting-config", "enable=on,target=native"),
        ]
        self.output = bytearray()  #: what qemu printed (its pty line, a fault report)
        self.port = ""
        self._ready = threading.Event()
        t0 = time.monotonic()
        self.proc = subprocess.Popen(
            self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        self._reader = threading.Thread(target=self._drain, name="qemu-rig-output", daemon=True)
        self._reader.start()
        if not self._ready.wait(start_timeout) or not self.port:
            self.close()
            raise RuntimeError(
                f"{' '.join(self.cmd)} did not name its pty within {start_timeout:g} s "
                f"(exit {self.proc.returncode}):\n{self.output.decode(errors='replace')}"
            )
        self.start_s = time.monotonic() - t0  #: seconds from launch to the pty's name

    def _drain(self) -> None:
        stream = self.proc.stdout
        for line in iter(stream.readline, b""):
            self.output += line
            m = _PTY.search(line)
            if m and not self.port:
                self.port = m.group(1).decode()
                self._ready.set()
        self._ready.set()  # qemu exited: stop waiting

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """Kill qemu (idempotent)."""
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass
        self._reader.join(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def main(argv=None) -> int:
    """Boot the qemu rig, print its port, serve until interrupted (or qemu exits)."""
    ap = argparse.ArgumentParser(prog="python -m hardware.firmware.qemu_rig", description=__doc__)
    ap.add_argument("--load", choices=fj.LOAD_NAMES, default="1", help="spring load")
    ap.add_argument("--image", help="an image to boot instead of building one")
    args = ap.parse_args(argv)
    try:
        rig = QemuRig(load=args.load, image=args.image)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    # Ctrl-C and SIGTERM stop it, even where SIGINT was inherited ignored (a background job of
    # a non-interactive shell): leaving the ``with`` kills qemu.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with rig:
        print(f"qemu rig (mps2-an385, load {args.load}) on {rig.port}", flush=True)
        try:
            while rig.alive:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    if rig.proc.returncode not in (None, 0, -9):
        print(rig.output.decode(errors="replace"), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
