"""Levenberg–Marquardt on the objective's residuals, steps accepted only when the true loss falls
(the pure kernel is :class:`tuning.LMKernel`), or on a :class:`LeastSquaresProblem`'s residuals
(identification's fit)."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import numpy as np

from .._lsq import JACOBIANS, LMKernel, check_start
from ._lsq_problem import LeastSquaresProblem
from ._solver import AbstractSolver, Step, fmt


class LMSolverState(NamedTuple):
    """The kernel's state, the point its residuals are scaled at, accepted steps in a row below
    ``rtol`` (``small``), refused steps in a row, and the Jacobian used ("dense",
    "matrix-free")."""

    lm: Any
    u_scale: np.ndarray
    small: int = 0
    refused: int = 0
    jacobian: str = "dense"


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(AbstractSolver):
    """Levenberg–Marquardt with true-loss acceptance; stops (``terminate``) when its trust
    region falls below ``min_step`` (no shorter step lowers the loss).

    The residuals are normalised at the start (``Objective.with_residual_scales``), so their
    ``½‖r‖²`` equals the normalised loss there. Options as :class:`tuning.LMKernel`:
    ``jacobian`` ("auto", "dense", "matrix-free"), ``mu0``, ``max_step``, ``min_step``,
    ``cg_iters``. Two more stopping rules (off by default): ``rtol``, converged after two
    accepted steps (not necessarily in a row: refusals between them do not count) that each
    lower the loss by at most ``rtol`` of it; ``max_refused``, after that many refused steps in
    a row (the damping has grown ~2^(n²/2): no step lowers the loss). ``stats["converged"]``
    says whether a rule (these or the trust region's) ended the run rather than the budget.
    """

    jacobian: str = "auto"
    mu0: float = 0.1
    max_step: float = 1.0
    min_step: float = 1e-3
    cg_iters: int = 50
    rtol: float | None = None
    max_refused: int | None = None

    def __post_init__(self):
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {', '.join(JACOBIANS)}; got "
                             f"{self.jacobian!r}")
        self._kernel_for(None)  # the kernel checks the other options
        if self.rtol is not None and not (np.isfinite(self.rtol) and 0 <= self.rtol < 1):
            raise ValueError(f"rtol must be in [0, 1) or None; got {self.rtol!r}")
        if self.max_refused is not None and not (
                isinstance(self.max_refused, int) and self.max_refused >= 1):
            raise ValueError(f"max_refused must be an integer ≥ 1 or None; got "
                             f"{self.max_refused!r}")

    @property
    def name(self) -> str:
        return "lm"

    @property
    def kernel_options(self) -> dict:
        """The :class:`tuning.LMKernel` options of this solver."""
        return dict(jacobian=self.jacobian, mu0=self.mu0, max_step=self.max_step,
                    min_step=self.min_step, cg_iters=self.cg_iters)

    def _kernel_for(self, objective) -> LMKernel:
        residuals = objective.residuals if objective is not None else (lambda u: u)
        loss = objective.value if objective is not None else None
        return LMKernel(residuals, loss, **self.kernel_options)

    def _compiled(self, problem, u_scale, which, example):
        if isinstance(problem, LeastSquaresProblem):
            init, update = problem.lm_functions(self.kernel_options, u_scale)
            return init if which == "init" else update
        at = np.asarray(u_scale, np.float64).tobytes()
        kernel = problem.memo(("lm-kernel", self, at), lambda: self._kernel_for(
            problem.objective.with_residual_scales(u_scale)))
        return problem.compile(("lm", self, which, at), getattr(kernel, which), example)

    def init(self, problem, u0, seed, budget):
        u = jax.device_put(np.asarray(u0, np.float64))  # no per-shape copy compiled
        state = self._compiled(problem, u0, "init", u)(u)
        check_start(state)
        self._compiled(problem, u0, "update", state)
        given = isinstance(problem, LeastSquaresProblem) and problem.jacobian is not None
        dense = given or self._kernel_for(None)._use_dense(int(u.shape[0]))
        return (LMSolverState(state, np.asarray(u0), jacobian="dense" if dense else "matrix-free"),
                Step(np.asarray(u0), float(state.loss), 0))

    def step(self, problem, state, clock):
        lm, info = self._compiled(problem, state.u_scale, "update", state.lm)(state.lm)
        ok = bool(info.accepted)
        s = Step(np.asarray(lm.u) if ok else None, float(info.loss), 1,
                 int(not np.isfinite(float(info.loss))),
                 {"accepted": ok, "mu": float(info.mu), "grad_norm": float(info.grad_norm),
                  "stalled": bool(info.stalled)},
                 f"mu={fmt(info.mu)} |g|={fmt(info.grad_norm)}" + ("" if ok else " refused"))
        small, refused = state.small, 0
        if ok:
            old, new = float(state.lm.loss), float(lm.loss)
            small = small + 1 if (self.rtol is not None
                                  and old - new <= self.rtol * max(old, 1e-300)) else 0
        else:
            refused = state.refused + 1
        return state._replace(lm=lm, small=small, refused=refused), s

    def terminate(self, state):
        return bool(float(state.lm.radius) < self.min_step or state.small >= 2
                    or (self.max_refused is not None and state.refused >= self.max_refused))

    def stats(self, state):
        return {"jacobian": state.jacobian, "rejected": int(state.lm.n_rejected),
                "converged": self.terminate(state)}
