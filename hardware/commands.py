"""The ``fpic rig`` and ``fpic demo`` commands, declared for the dispatcher (entry points)."""

from fpic_jax.command_line import Command

RIG = Command("rig", "hardware.cli", "talk to the motor rig (or its emulator) over a serial port")
DEMO = Command("demo", "hardware.demo", "tune, export to the emulated rig, run the experiment")
