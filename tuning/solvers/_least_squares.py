"""Levenberg–Marquardt on the objective's residuals, steps accepted only when the true loss falls
(the pure kernel is :class:`tuning.LMKernel`)."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from .._lsq import JACOBIANS, LMKernel, check_start
from ._solver import AbstractSolver, Step, fmt


class LMSolverState(NamedTuple):
    """The kernel's state and the point its residuals are scaled at."""

    lm: Any
    u_scale: np.ndarray


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(AbstractSolver):
    """Levenberg–Marquardt with true-loss acceptance; stops (``terminate``) when its trust
    region falls below ``min_step`` (no shorter step lowers the loss).

    The residuals are normalised at the start (``Objective.with_residual_scales``), so their
    ``½‖r‖²`` equals the normalised loss there. Options as :class:`tuning.LMKernel`:
    ``jacobian`` ("auto", "dense", "matrix-free"), ``mu0``, ``max_step``, ``min_step``,
    ``cg_iters``.
    """

    jacobian: str = "auto"
    mu0: float = 0.1
    max_step: float = 1.0
    min_step: float = 1e-3
    cg_iters: int = 50

    def __post_init__(self):
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {', '.join(JACOBIANS)}; got "
                             f"{self.jacobian!r}")
        self._kernel_for(None)  # the kernel checks the other options

    @property
    def name(self) -> str:
        return "lm"

    def _kernel_for(self, objective) -> LMKernel:
        residuals = objective.residuals if objective is not None else (lambda u: u)
        loss = objective.value if objective is not None else None
        return LMKernel(residuals, loss, jacobian=self.jacobian, mu0=self.mu0,
                        max_step=self.max_step, min_step=self.min_step, cg_iters=self.cg_iters)

    def _compiled(self, problem, u_scale, which, example):
        at = np.asarray(u_scale, np.float64).tobytes()
        kernel = problem.memo(("lm-kernel", self, at), lambda: self._kernel_for(
            problem.objective.with_residual_scales(u_scale)))
        return problem.compile(("lm", self, which, at), getattr(kernel, which), example)

    def init(self, problem, u0, seed, budget):
        u = jnp.asarray(u0, jnp.float64)
        state = self._compiled(problem, u0, "init", u)(u)
        check_start(state)
        self._compiled(problem, u0, "update", state)
        return LMSolverState(state, np.asarray(u0)), Step(np.asarray(u0), float(state.loss), 0)

    def step(self, problem, state, clock):
        lm, info = self._compiled(problem, state.u_scale, "update", state.lm)(state.lm)
        ok = bool(info.accepted)
        s = Step(np.asarray(lm.u) if ok else None, float(info.loss), 1,
                 int(not np.isfinite(float(info.loss))),
                 {"accepted": ok, "mu": float(info.mu), "grad_norm": float(info.grad_norm),
                  "stalled": bool(info.stalled)},
                 f"mu={fmt(info.mu)} |g|={fmt(info.grad_norm)}" + ("" if ok else " refused"))
        return state._replace(lm=lm), s

    def terminate(self, state):
        return bool(state.lm.radius < self.min_step)

    def stats(self, state):
        dense = self._kernel_for(None)._use_dense(int(np.shape(state.lm.u)[0]))
        return {"jacobian": "dense" if dense else "matrix-free",
                "rejected": int(state.lm.n_rejected)}
