"""The ``fpic reproduce`` command, declared for the dispatcher (entry points)."""

from fpic_jax.cli import Command

REPRODUCE = Command("reproduce", "sims.reproduce", "reproduce the paper's figures and tables")
