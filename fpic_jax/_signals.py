"""SIGTERM handled as Ctrl-C is: where the process is, an exception that ``with`` blocks and
``except KeyboardInterrupt`` clean up after (temporary files removed, a rig run STOPped), and
the shell's exit status 128 + 15 = 143 (Ctrl-C: 130).

``fpic`` runs every command under :func:`sigterm_raises`; the tuners and sweeps take both
signals as a stop request instead (:func:`tuning.interruptible`): they write what is done,
marked partial, and exit :func:`signal_status` of the signal.
"""

from __future__ import annotations

import contextlib
import signal

__all__ = ["Terminated", "signal_status", "raise_for_signal", "sigterm_raises"]


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (raised where the process was, as Ctrl-C raises KeyboardInterrupt)."""


def signal_status(signum: int) -> int:
    """The exit status of a command stopped by signal ``signum``: 128 + signum."""
    return 128 + int(signum)


def raise_for_signal(signum: int):
    """Raise what signal ``signum`` stands for: :class:`Terminated` (SIGTERM) or
    KeyboardInterrupt (SIGINT and any other)."""
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


@contextlib.contextmanager
def handling_signals(signums, handler):
    """``handler`` for each of ``signums`` inside the block, the previous handlers restored
    after (also where a signal was inherited ignored: a background job of a script still
    stops cleanly); nothing outside the main thread (Python's signals reach only it)."""
    old = {}
    for s in signums:
        try:
            old[s] = signal.signal(s, handler)
        except ValueError:  # not the main thread
            break
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def sigterm_raises():
    """A block in which SIGTERM raises :class:`Terminated` (``with sigterm_raises(): ...``)."""

    def handler(signum, frame):
        raise_for_signal(signum)

    return handling_signals((signal.SIGTERM,), handler)
