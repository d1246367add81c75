"""AdaBelief (Zhuang et al., NeurIPS 2020): adam whose second moment tracks the gradient's
deviation from its mean, through the closed loop: ``optax.adabelief`` as a solver."""

from __future__ import annotations

import optax

from ._gradient_descent import GradientDescent, check_rate


def AdaBelief(learning_rate: float = 0.05, **options) -> GradientDescent:  # noqa: N802
    """``optax.adabelief(learning_rate)`` (in u per step) as a :class:`GradientDescent`."""
    return GradientDescent(optax.adabelief(check_rate(learning_rate)), label="adabelief",
                           **options)
