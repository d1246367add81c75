"""How a gradient is taken: one object, forward or reverse mode (with checkpointing)."""

from __future__ import annotations

import dataclasses

from .._gradient import FORWARD_MAX_PARAMS, adjoint_applies, with_checkpoint, with_weights_adjoint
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


def _check_adjoint(adjoint) -> None:
    if adjoint not in ("auto", True, False):
        raise ValueError(f"adjoint must be 'auto', True or False; got {adjoint!r}")


@dataclasses.dataclass(frozen=True)
class Reverse:
    """Reverse mode (``jax.value_and_grad``).

    ``adjoint``: differentiate through the weighted sum with ``ClosedLoop.weights_adjoint``
    (the history never stored, each step rematerialised: about 2.5–3 forward passes a gradient,
    memory per step independent of H): True, False, or "auto" (when every loop's block has a
    weighted sum). Where it is not used, ``checkpoint``: steps per rematerialised chunk of every
    loop (memory O(√N) for one more forward pass), "auto" (⌈√N⌉ for loops over
    :data:`CHECKPOINT_MIN_STEPS` steps) or None/0 (store every step)."""

    checkpoint: int | str | None = "auto"
    adjoint: bool | str = "auto"

    def __post_init__(self):
        _check_checkpoint(self.checkpoint)
        _check_adjoint(self.adjoint)

    def resolve(self, objective: Objective) -> tuple[str, Objective]:
        if self.adjoint is True or (self.adjoint == "auto" and adjoint_applies(objective)):
            return "reverse", with_weights_adjoint(objective)
        return "reverse", _checkpointed(objective, self.checkpoint)


@dataclasses.dataclass(frozen=True)
class AutoGradients:
    """:class:`Forward` up to ``forward_max`` parameters, else :class:`Reverse` with
    ``checkpoint``."""

    forward_max: int = FORWARD_MAX_PARAMS
    checkpoint: int | str | None = "auto"
    adjoint: bool | str = "auto"

    def __post_init__(self):
        if not (isinstance(self.forward_max, int) and self.forward_max >= 0):
            raise ValueError(f"forward_max must be an integer ≥ 0; got {self.forward_max!r}")
        _check_checkpoint(self.checkpoint)
        _check_adjoint(self.adjoint)

    def resolve(self, objective: Objective) -> tuple[str, Objective]:
        if objective.space.size <= self.forward_max:
            return Forward().resolve(objective)
        return Reverse(self.checkpoint, self.adjoint).resolve(objective)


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



