"""What every ``fpic`` command shares (public; not in the top-level ``fpic_jax`` namespace).

* :class:`Command` and :func:`register`: how a package declares a subcommand (see
  :mod:`fpic_jax._commands`);
* :data:`PROG` (the program name in messages), :data:`MAX_SEED` (the largest seed, 2**63 - 1);
* :func:`parse_sets` (``NAME=VALUE`` assignments checked against the parameter registry),
  :func:`parse_window` (``t0:t1`` [s]), :func:`set_keys` and :func:`set_keys_help` (the names
  ``--set`` accepts, for one plant and controller);
* :func:`use_every_core` (one JAX device per core unless told otherwise) and
  :func:`report_devices` (the command's device count on stderr);
* :func:`enable_command_cache` (the persistent compilation cache every command turns on:
  ``FPIC_CACHE_DIR``, :data:`CACHE_DIR_ENV`; ``off`` for none), :func:`compilation_cache_dir`,
  :func:`enable_compilation_cache`, :func:`restore_compilation_cache`;
* :func:`handling_signals`, :func:`raise_for_signal`, :func:`signal_status`: SIGTERM treated as
  Ctrl-C (``fpic_jax.Terminated``, exit 143; see :mod:`fpic_jax._signals`).

The dispatcher itself is :mod:`fpic_jax.cli`.
"""

from ._batch import report_devices, use_every_core
from ._commands import Command, register
from ._compile_cache import (
    CACHE_DIR_ENV,
    compilation_cache_dir,
    enable_command_cache,
    enable_compilation_cache,
    restore_compilation_cache,
)
from ._options import MAX_SEED, PROG, parse_sets, parse_window, set_keys, set_keys_help
from ._signals import handling_signals, raise_for_signal, signal_status

__all__ = ["CACHE_DIR_ENV", "MAX_SEED", "PROG", "Command", "compilation_cache_dir",
           "enable_command_cache", "enable_compilation_cache", "handling_signals", "parse_sets",
           "parse_window", "raise_for_signal", "register", "report_devices",
           "restore_compilation_cache", "set_keys", "set_keys_help", "signal_status",
           "use_every_core"]
