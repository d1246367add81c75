"""The ``fpic reproduce`` command, declared for the dispatcher (entry points)."""

from fpic_jax.command_line import Command

REPRODUCE = Command("reproduce", "sims.reproduce", "reproduce the paper's figures and tables")
