"""Progress meters of :func:`tuning.minimise` (diffrax's ``progress_meter=`` as a model).

A meter is told when a run starts (``start(total, desc)``), after every step (``update(text)``)
and when it ends (``close()``). :class:`AutoProgress` (the default) draws a tqdm bar on a
terminal and writes one line every few seconds otherwise (a log file or a CI job then gets a
line per interval, not a redraw per step).
"""

from __future__ import annotations

import sys
import time
from typing import IO


class NoProgress:
    """Prints nothing."""

    def start(self, total: int | None, desc: str) -> None:
        pass

    def update(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


class TqdmProgress:
    """A tqdm bar on ``file`` (stderr) with the step's text as its postfix."""

    def __init__(self, file: IO | None = None):
        self.file = file
        self._bar = None

    def start(self, total, desc):
        from tqdm.auto import tqdm

        self._bar = tqdm(total=total, desc=desc, file=self.file or sys.stderr,
                         dynamic_ncols=True, leave=True)

    def update(self, text):
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class LineProgress:
    """One line ``desc: step N[/total] t=…s text`` every ``every`` seconds (and at the end)."""

    def __init__(self, every: float = 10.0, file: IO | None = None):
        if not every > 0:
            raise ValueError(f"every must be > 0 seconds; got {every!r}")
        self.every, self.file = float(every), file
        self._desc, self._total, self._n, self._t0, self._last, self._text = "", None, 0, 0, 0, ""

    def start(self, total, desc):
        self._desc, self._total, self._n = desc, total, 0
        self._t0 = self._last = time.monotonic()

    def _line(self):
        total = "" if self._total is None else f"/{self._total}"
        print(f"{self._desc}: step {self._n}{total} t={time.monotonic() - self._t0:.1f}s "
              f"{self._text}", file=self.file or sys.stderr, flush=True)

    def update(self, text):
        self._n, self._text = self._n + 1, text
        if time.monotonic() - self._last >= self.every:
            self._last = time.monotonic()
            self._line()

    def close(self):
        if self._n:
            self._line()


class AutoProgress:
    """:class:`TqdmProgress` when ``file`` (stderr) is a terminal, else :class:`LineProgress`."""

    def __init__(self, every: float = 10.0, file: IO | None = None):
        self.every, self.file = every, file
        self._meter = None

    def start(self, total, desc):
        f = self.file or sys.stderr
        tty = bool(getattr(f, "isatty", lambda: False)())
        self._meter = TqdmProgress(f) if tty else LineProgress(self.every, f)
        self._meter.start(total, desc)

    def update(self, text):
        self._meter.update(text)

    def close(self):
        if self._meter is not None:
            self._meter.close()


def as_meter(progress) -> NoProgress | TqdmProgress | LineProgress | AutoProgress:
    """``True`` -> :class:`AutoProgress`, ``False``/None -> :class:`NoProgress`, a meter as is."""
    if progress is True:
        return AutoProgress()
    if progress is False or progress is None:
        return NoProgress()
    for name in ("start", "update", "close"):
        if not callable(getattr(progress, name, None)):
            raise ValueError(f"progress must be True, False or a progress meter with start, "
                             f"update and close; got {progress!r}")
    return progress
