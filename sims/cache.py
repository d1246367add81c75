"""JAX's persistent compilation cache for the reproduction: the core's
(:func:`fpic_jax.command_line.enable_compilation_cache`, on by default for every ``fpic``
command), under the names the reproduction and its tests use."""

from __future__ import annotations

from fpic_jax.command_line import compilation_cache_dir as default_dir
from fpic_jax.command_line import enable_compilation_cache as enable
from fpic_jax.command_line import restore_compilation_cache as restore

__all__ = ["default_dir", "enable", "restore"]
