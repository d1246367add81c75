"""The ``fpic tune`` and ``fpic sweep`` commands, declared for the dispatcher (entry points)."""

from fpic_jax import Command

TUNE = Command("tune", "tuning.cli:TUNE", "tune controller parameters with gradients (or CMA-ES)")
SWEEP = Command("sweep", "tuning.cli:SWEEP", "sweep parameters over a grid (vmapped, sharded)")
