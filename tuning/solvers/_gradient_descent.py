"""Gradient solvers: any optax transformation through the closed loop (:class:`GradientDescent`),
with :func:`Adam`, :func:`SGD` and :func:`LBFGS` as conveniences.

The step is :class:`tuning.GradientTuner`'s pure ``update`` (clipping, rejection of non-finite
or, with ``backtrack``, too high points, optional randomised smoothing), compiled once.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np
import optax

from .._gradient import GradientTuner, check_backtrack, finite_difference_check
from .._smoothing import Smoothing
from ._gradients import AutoGradients, Forward, Reverse
from ._solver import AbstractSolver, Step, fmt


class GradientState(NamedTuple):
    """The tuner's state, the seed (of the smoothing's draws), the FD check (or None) and the
    mode ("forward"/"reverse")."""

    tuner: Any
    seed: int
    fd_check: dict | None
    mode: str


@dataclasses.dataclass(frozen=True)
class GradientDescent(AbstractSolver):
    """``optimizer`` (an optax transformation) on the gradient of the loss in u.

    Attributes:
        optimizer: e.g. ``optax.adam(0.05)``.
        clip_norm: ``optax.clip_by_global_norm`` threshold (> 0), or None.
        gradients: :class:`Forward`, :class:`Reverse` or :class:`AutoGradients` (default).
        smoothing: a :class:`tuning.Smoothing`: the gradient of the σ-smoothed loss, first and
            zeroth order blended (:mod:`tuning._smoothing`); None: plain AD.
        backtrack: reject a point whose loss exceeds this multiple (> 1) of the best so far
            (back to the best with half the step); None: only non-finite points are rejected.
        fd_check: compare the gradient with central differences at the start (``stats``).
        line_search: the optimizer takes ``value``, ``grad`` and ``value_fn`` (optax.lbfgs).
        label: the solver's name.
    """

    optimizer: optax.GradientTransformation
    clip_norm: float | None = 1.0
    gradients: Any = AutoGradients()
    smoothing: Smoothing | None = None
    backtrack: float | None = None
    fd_check: bool = False
    line_search: bool = False
    label: str = "gradient"

    def __post_init__(self):
        if not (hasattr(self.optimizer, "init") and hasattr(self.optimizer, "update")):
            raise ValueError(f"optimizer must be an optax GradientTransformation; got "
                             f"{self.optimizer!r}")
        if self.clip_norm is not None and not (math.isfinite(self.clip_norm)
                                               and self.clip_norm > 0):
            raise ValueError(f"clip_norm must be > 0 or None; got {self.clip_norm!r}")
        if not isinstance(self.gradients, (Forward, Reverse, AutoGradients)):
            raise ValueError(f"gradients must be tuning.Forward(), Reverse(checkpoint) or "
                             f"AutoGradients(); got {self.gradients!r}")
        if self.smoothing is not None:
            object.__setattr__(self, "smoothing", Smoothing(*self.smoothing).check())
        check_backtrack(self.backtrack)

    @property
    def name(self) -> str:
        return self.label

    def _tuner(self, problem, seed) -> tuple[str, GradientTuner]:
        """``(mode, tuner)``, built once per problem and seed (resolving the gradients may
        derive a checkpointed objective: not a thing to redo every step)."""

        def build():
            mode, objective = self.gradients.resolve(problem.objective)
            return mode, GradientTuner(objective, self.optimizer, mode, self.clip_norm,
                                       self.smoothing, seed, line_search=self.line_search,
                                       backtrack=self.backtrack)

        return problem.memo(("gradient-tuner", self, seed), build)

    def _update(self, problem, seed, state):
        _, tuner = self._tuner(problem, seed)
        return problem.compile(("gradient", self, seed), tuner.update, state)

    def init(self, problem, u0, seed, budget):
        mode, tuner = self._tuner(problem, seed)
        state = tuner.init(u0)
        update = self._update(problem, seed, state)
        fd = None
        if self.fd_check:
            objective = problem.objective
            vfn = lambda u: objective.jit_evaluate_values(objective.space.to_values(u))[0]
            fd = finite_difference_check(objective, u0, value_fn=vfn,
                                         grad_fn=lambda x: update(tuner.init(x))[1].grad)
        return GradientState(state, seed, fd, mode), None

    def step(self, problem, state, clock):
        update = self._update(problem, state.seed, state.tuner)
        tuner_state, info = update(state.tuner)
        loss, ok = float(info.loss), bool(info.accepted)
        extra = {}
        if self.smoothing is not None:
            extra = {"cosine": float(info.cosine), "fo_weight": float(info.fo_weight)}
        per_step = 1 if self.smoothing is None else 1 + 2 * self.smoothing.samples
        w = info.worst[0]
        text = (f"|g|={fmt(info.grad_norm)} mu_e={fmt(w['mu_e'])} e_max={fmt(w['e_max'])}"
                + ("" if not extra else
                   f" cos={fmt(info.cosine)} alpha={fmt(info.fo_weight)}")
                + ("" if ok else " REJECTED"))
        s = Step(np.asarray(state.tuner.u), loss if ok else float("nan"), per_step,
                 int(not np.isfinite(loss)),
                 {"grad_norm": float(info.grad_norm), "accepted": ok,
                  "scale": float(info.scale), **extra,
                  "values": np.asarray(info.values).tolist()}, text)
        return state._replace(tuner=tuner_state), s

    def final(self, problem, state):
        # the last update's point has not been evaluated yet: evaluate it once
        loss = float(self._update(problem, state.seed, state.tuner)(state.tuner)[1].loss)
        return Step(np.asarray(state.tuner.u), loss, 0, 0)

    def stats(self, state):
        return {"gradients": state.mode, "rejected": int(state.tuner.n_rejected),
                "fd_check": state.fd_check}


def check_rate(learning_rate) -> float:
    if not (isinstance(learning_rate, (int, float)) and math.isfinite(learning_rate)
            and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0; got {learning_rate!r}")
    return float(learning_rate)


def Adam(learning_rate: float = 0.05, **options) -> GradientDescent:  # noqa: N802
    """``optax.adam(learning_rate)`` (in u per step) as a :class:`GradientDescent`."""
    return GradientDescent(optax.adam(check_rate(learning_rate)), label="adam", **options)


def SGD(learning_rate: float = 0.05, **options) -> GradientDescent:  # noqa: N802
    """``optax.sgd(learning_rate)`` as a :class:`GradientDescent`."""
    return GradientDescent(optax.sgd(check_rate(learning_rate)), label="sgd", **options)


def LBFGS(**options) -> GradientDescent:  # noqa: N802
    """``optax.lbfgs()`` with its zoom line search (which sets the step; no clipping)."""
    return GradientDescent(optax.lbfgs(), clip_norm=None, line_search=True, label="lbfgs",
                           **options)
