"""Subcommands of ``fpic``: what a command is, and how the dispatcher finds them.

A package adds a command by declaring a :class:`Command` object as an entry point of the group
``fpic_jax.commands`` (``[project.entry-points."fpic_jax.commands"]`` in ``pyproject.toml``:
``tune = "tuning.commands:TUNE"``), or at run time with :func:`register`. ``Command.target`` is
``"package.module"`` or ``"package.module:attribute"`` naming an object (a module or any
namespace) with

* ``add_arguments(parser: argparse.ArgumentParser) -> None``: declare the options (it may set
  ``parser.description``, ``parser.epilog``, ``parser.formatter_class``);
* ``run(args: argparse.Namespace) -> int | None``: do the work, return the exit status
  (``None`` = 0).

The declaring module must be light (no JAX work, no plotting): it is imported for ``--help``;
the target only when its command runs. An entry whose module cannot be found is not listed.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util

__all__ = ["COMMANDS", "ENTRY_POINT_GROUP", "Command", "available_commands", "register"]


@dataclasses.dataclass(frozen=True)
class Command:
    """One subcommand: its name, where its implementation lives, and its one-line help."""

    name: str
    target: str  #: "package.module" or "package.module:attribute"
    help: str

    @property
    def module(self) -> str:
        return self.target.partition(":")[0]

    def available(self) -> bool:
        """Whether the target's module can be found (without importing it)."""
        try:
            return importlib.util.find_spec(self.module) is not None
        except (ImportError, ValueError):  # a missing parent package, a bad name
            return False

    def load(self):
        """Import the target and check that it has ``add_arguments`` and ``run``."""
        module, _, attr = self.target.partition(":")
        obj = importlib.import_module(module)
        for part in filter(None, attr.split(".")):
            obj = getattr(obj, part)
        missing = [f for f in ("add_arguments", "run") if not callable(getattr(obj, f, None))]
        if missing:
            raise ImportError(f"{self.target} does not define {' and '.join(missing)}()")
        return obj


#: Commands registered in this process (:func:`register`); the built-in ``simulate`` first.
COMMANDS: list[Command] = [
    Command("simulate", "fpic_jax.cli:SIMULATE", "simulate one scenario and report its metrics"),
]
#: The entry-point group other packages declare their commands in.
ENTRY_POINT_GROUP = "fpic_jax.commands"


def register(command: Command) -> None:
    """Add (or replace, by name) a command in :data:`COMMANDS`."""
    COMMANDS[:] = [c for c in COMMANDS if c.name != command.name] + [command]


def _declared() -> list[Command]:
    """The :class:`Command` objects the installed packages declare as entry points."""
    from importlib.metadata import entry_points

    out = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cmd = ep.load()
        except ImportError:  # the declaring package is not importable here: not listed
            continue
        if not isinstance(cmd, Command) or cmd.name != ep.name:
            raise TypeError(f"entry point {ep.name} = {ep.value} must name a Command called "
                            f"{ep.name!r}; got {cmd!r}")
        out.append(cmd)
    return sorted(out, key=lambda c: c.name)


def available_commands() -> list[Command]:
    """Registered commands, then the declared ones (a registered name wins), whose
    implementation module can be found."""
    names = {c.name for c in COMMANDS}
    every = list(COMMANDS) + [c for c in _declared() if c.name not in names]
    return [c for c in every if c.available()]
