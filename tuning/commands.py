"""The ``fpic tune``, ``fpic sweep`` and ``fpic identify`` commands, declared for the dispatcher
(entry points)."""

from fpic_jax.command_line import Command

TUNE = Command("tune", "tuning.tune_cli:TUNE",
               "tune controller parameters with gradients (or CMA-ES)")
SWEEP = Command("sweep", "tuning.sweep_cli:SWEEP",
                "sweep parameters over a grid (vmapped, sharded)")
IDENTIFY = Command("identify", "tuning.identification.cli:IDENTIFY",
                   "fit the plant to logged experiments (an fpic-model/1 file)")
