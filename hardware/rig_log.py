"""The emulated rig's event log (issue 23, item 7): one line per event, stamped with rig time.

A run client that exits seconds after an ESTOP could not tell whether the rig or the client
lagged. The emulator (``fpic rig emulate --log FILE``) writes what it did and when, by its own
clock: every request and its reply, START and END (with the reason, the step, the experiment
time, how far the rig itself ran behind the wall clock and the bytes still queued for the
host), ESTOP (running or not: the latch), the watchdog, and a ``RUN`` line per second of
experiment time. A line::

    12.345678 END reason=ESTOP step=1234 t=4.936 rig_behind=0.004 queued=3456

``12.345678``: rig time [s] since the emulator started (monotonic); then the event and its
fields. ``rig_behind`` [s] (realtime only): wall time since START minus the experiment time
of the last sample computed (negative: computed ahead, a chunk at a time); ``queued`` [bytes]:
replies and telemetry written but not yet read by the host. A large ``queued`` with a small
``rig_behind`` means the client lagged, not the rig.
"""

from __future__ import annotations

import time
from typing import TextIO


def _text(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class EventLog:
    """Events written to ``stream`` (None: nothing is logged), stamped by ``clock`` [s]
    relative to the log's creation."""

    def __init__(self, stream: TextIO | None = None, clock=time.monotonic):
        self.stream, self.clock = stream, clock
        self.t0 = clock()

    def __bool__(self) -> bool:
        return self.stream is not None

    def now(self) -> float:
        """Rig time [s]: seconds since the log (the emulator) started."""
        return self.clock() - self.t0

    def event(self, name: str, **fields) -> None:
        """One line: rig time, ``name``, then ``key=value`` for each field (None: left out)."""
        if self.stream is None:
            return
        items = " ".join(f"{k}={_text(v)}" for k, v in fields.items() if v is not None)
        self.stream.write(f"{self.now():.6f} {name}{' ' + items if items else ''}\n")
        self.stream.flush()
