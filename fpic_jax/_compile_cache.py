"""JAX's persistent compilation cache, on by default for the ``fpic`` commands.

Compilation dominates a cold ``fpic identify``, ``tune`` or ``reproduce``; with the cache on, a
second process loads the executables from disk instead of compiling them again. Results are
identical: the cache is keyed by the compiled program, its devices and the compiler's flags.

Where: ``~/.cache/fpic-jax/xla`` by default, ``FPIC_CACHE_DIR=DIR`` moves it,
``FPIC_CACHE_DIR=off`` switches it off (``fpic reproduce --cache-dir`` / ``--no-cache`` do the
same for one run). The library never turns it on by itself: the ``fpic`` dispatcher does
(:func:`enable_command_cache`), or a user calls :func:`enable_compilation_cache`.
"""

from __future__ import annotations

import os
import pathlib
import warnings

import jax

#: Default location; ``FPIC_CACHE_DIR`` overrides it.
DEFAULT_CACHE_DIR = pathlib.Path.home() / ".cache" / "fpic-jax" / "xla"
#: Environment variable: the cache's folder, or ``off`` (also ``0``, ``none``) for no cache.
CACHE_DIR_ENV = "FPIC_CACHE_DIR"
_OFF = ("off", "0", "none", "no", "false")


def compilation_cache_dir() -> pathlib.Path | None:
    """The folder ``FPIC_CACHE_DIR`` names (default ``~/.cache/fpic-jax/xla``), ``None`` when it
    says ``off``."""
    value = os.environ.get(CACHE_DIR_ENV, "").strip()
    if value.lower() in _OFF:
        return None
    return pathlib.Path(value).expanduser() if value else DEFAULT_CACHE_DIR


def enable_compilation_cache(path: str | os.PathLike | None = None) -> str | None:
    """Cache every compiled executable under ``path`` (created if missing; default
    :func:`compilation_cache_dir`, ``ValueError`` when that is off).

    Returns the previous cache folder (``None`` if there was none), for
    :func:`restore_compilation_cache`.
    """
    if path is None:
        path = compilation_cache_dir()
        if path is None:
            raise ValueError(f"{CACHE_DIR_ENV}=off: no compilation cache folder")
    path = pathlib.Path(path)
    path.mkdir(parents=True, exist_ok=True)
    previous = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return previous


def restore_compilation_cache(previous: str | None) -> None:
    """Point the cache back where it was before :func:`enable_compilation_cache` (``None``:
    no cache)."""
    jax.config.update("jax_compilation_cache_dir", previous)


def enable_command_cache() -> str | None:
    """The ``fpic`` commands' default: the cache at :func:`compilation_cache_dir` unless
    ``FPIC_CACHE_DIR=off`` or a cache is already set (``JAX_COMPILATION_CACHE_DIR``); a folder
    that cannot be created is a warning, not an error (the cache only saves time). Returns the
    folder in use, or ``None``."""
    if jax.config.jax_compilation_cache_dir is not None:  # JAX_COMPILATION_CACHE_DIR's
        return jax.config.jax_compilation_cache_dir
    path = compilation_cache_dir()
    if path is None:
        return None
    try:
        enable_compilation_cache(path)
    except OSError as err:
        warnings.warn(f"compilation cache off: {err} ({CACHE_DIR_ENV}=DIR to move it, =off to "
                      "silence this)", RuntimeWarning, stacklevel=2)
        return None
    return str(path)
