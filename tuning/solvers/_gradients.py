"""How a gradient is taken: one object, forward or reverse mode (with checkpointing)."""

from __future__ import annotations

import dataclasses

from .._gradient import FORWARD_MAX_PARAMS, with_checkpoint
from .._objective import Objective

#: Reverse mode checkpoints loops longer than this many steps (``checkpoint="auto"``).
CHECKPOINT_MIN_STEPS = 2000


def _check_checkpoint(checkpoint) -> None:
    if checkpoint in (None, "auto"):
        return
    if not (isinstance(checkpoint, int) and not isinstance(checkpoint, bool) and checkpoint >= 0):
        raise ValueError(f"checkpoint must be 'auto', None or an integer ≥ 0 (steps per "
                         f"rematerialised chunk; 0 = off); got {checkpoint!r}")


def _checkpointed(objective: Objective, checkpoint) -> Objective:
    if checkpoint is None or checkpoint == 0:
        return objective
    if checkpoint == "auto":
        longest = max(t.scenarios.loop.n_steps for t in objective.tasks)
        return with_checkpoint(objective) if longest > CHECKPOINT_MIN_STEPS else objective
    return with_checkpoint(objective, int(checkpoint))


@dataclasses.dataclass(frozen=True)
class Forward:
    """Forward mode (``jax.jacfwd``): k tangents in one pass, cheapest for a few parameters."""

    def resolve(self, objective: Objective) -> tuple[str, Objective]:
        """``(mode name, the objective to differentiate)``."""
        return "forward", objective


@dataclasses.dataclass(frozen=True)
class Reverse:
    """Reverse mode (``jax.value_and_grad``). ``checkpoint``: steps per rematerialised chunk
    of every loop (memory O(√N) for one more forward pass), "auto" (⌈√N⌉ for loops over
    :data:`CHECKPOINT_MIN_STEPS` steps) or None/0 (store every step)."""

    checkpoint: int | str | None = "auto"

    def __post_init__(self):
        _check_checkpoint(self.checkpoint)

    def resolve(self, objective: Objective) -> tuple[str, Objective]:
        return "reverse", _checkpointed(objective, self.checkpoint)


@dataclasses.dataclass(frozen=True)
class AutoGradients:
    """:class:`Forward` up to ``forward_max`` parameters, else :class:`Reverse` with
    ``checkpoint``."""

    forward_max: int = FORWARD_MAX_PARAMS
    checkpoint: int | str | None = "auto"

    def __post_init__(self):
        if not (isinstance(self.forward_max, int) and self.forward_max >= 0):
            raise ValueError(f"forward_max must be an integer ≥ 0; got {self.forward_max!r}")
        _check_checkpoint(self.checkpoint)

    def resolve(self, objective: Objective) -> tuple[str, Objective]:
        if objective.space.size <= self.forward_max:
            return Forward().resolve(objective)
        return Reverse(self.checkpoint).resolve(objective)


def gradients_from(mode: str, checkpoint="auto"):
    """The gradients object of ``tune``'s ``mode`` ("auto", "forward", "reverse") and
    ``checkpoint`` strings."""
    if mode == "forward":
        return Forward()
    if mode == "reverse":
        return Reverse(checkpoint)
    if mode == "auto":
        return AutoGradients(checkpoint=checkpoint)
    raise ValueError(f"mode must be one of auto, reverse, forward; got {mode!r}")



