"""What every ``fpic`` command shares (public; not in the top-level ``fpic_jax`` namespace).

* :class:`Command` and :func:`register`: how a package declares a subcommand (see
  :mod:`fpic_jax._commands`);
* :data:`PROG` (the program name in messages), :data:`MAX_SEED` (the largest seed, 2**63 - 1);
* :func:`parse_sets` (``NAME=VALUE`` assignments checked against the parameter registry),
  :func:`parse_window` (``t0:t1`` [s]), :func:`set_keys` and :func:`set_keys_help` (the names
  ``--set`` accepts, for one plant and controller);
* :func:`handling_signals`, :func:`raise_for_signal`, :func:`signal_status`: SIGTERM treated as
  Ctrl-C (``fpic_jax.Terminated``, exit 143; see :mod:`fpic_jax._signals`).

The dispatcher itself is :mod:`fpic_jax.cli`.
"""

from ._commands import Command, register
from ._options import MAX_SEED, PROG, parse_sets, parse_window, set_keys, set_keys_help
from ._signals import handling_signals, raise_for_signal, signal_status

__all__ = ["MAX_SEED", "PROG", "Command", "handling_signals", "parse_sets", "parse_window",
           "raise_for_signal", "register", "set_keys", "set_keys_help", "signal_status"]
