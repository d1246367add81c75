"""Levenberg–Marquardt on a residual vector, with steps accepted by the true loss.

The tuner sees two functions of the unconstrained vector ``u`` ``(k,)``:

* ``residuals(u) -> r (m,)``: a least-squares model of the objective, ``½‖r‖²``;
* ``loss(u) -> L``: the true objective (its aggregation may be a smooth max, a CVaR, ...; a
  failed run is NaN).

Each step solves the damped Gauss–Newton system ``(JᵀJ + μ·D) δ = −Jᵀr`` (``D`` the diagonal of
``JᵀJ``, floored: Marquardt's scaling), and **accepts ``u + δ`` only if the true loss is finite
and lower** — so the method never steps over a failure cliff or uphill. Accepted: μ shrinks by
the gain ratio ρ of the least-squares model (Nielsen's rule ``μ·max(1/3, 1 − (2ρ − 1)³)``);
refused: μ grows ×ν and ν doubles. The Jacobian comes from forward mode (``jax.jacfwd``: ``k``
tangents in one vmapped pass) for a few parameters, or matrix-free (``jax.linearize`` and its
transpose, conjugate gradients on the damped normal equations) for many.

Pure ``init``/``update`` functions on an :class:`LMState` (optax style); ``update`` is
``propose`` (the step, from a Jacobian the caller may give), the residuals at the candidate, and
``accept``, so a caller holding compiled residuals and Jacobian can compose an update without
compiling them into it again (:func:`tuning.solvers._lsq_problem.composed_lm`). The host loop,
budgets and progress bars live in :mod:`tuning._tune`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

JACOBIANS = ("auto", "dense", "matrix-free")
#: ``jacobian="auto"`` uses the dense forward-mode Jacobian up to this many parameters.
DENSE_MAX_PARAMS = 16


class LMState(NamedTuple):
    """u (k,); r (m,) residuals and loss at u; mu, nu the damping and its growth factor;
    radius the trust region's ‖δ‖ bound in u; n_rejected steps; step count."""

    u: Any
    r: Any
    loss: Any
    mu: Any
    nu: Any
    radius: Any
    n_rejected: Any
    step: Any


class LMInfo(NamedTuple):
    """One update: the candidate's loss, whether it was accepted, |Jᵀr|, |δ|, the gain ratio ρ
    of the least-squares model, μ after the update, and ``stalled``: the trust region has
    shrunk below ``min_step`` (no step that short lowers the loss: a minimum at the loss's
    resolution, e.g. its quantisation)."""

    loss: Any
    accepted: Any
    grad_norm: Any
    step_norm: Any
    rho: Any
    mu: Any
    stalled: Any


class LMProposal(NamedTuple):
    """A step's candidate (:meth:`LMKernel.propose`): ``u`` (k,) the candidate point, ``delta``
    (k,) the step, ``g`` (k,) Jᵀr, ``mu`` the damping used, ``pred`` the least-squares model's
    decrease of ½‖r‖², ``clipped`` whether the trust region shortened the step."""

    u: Any
    delta: Any
    g: Any
    mu: Any
    pred: Any
    clipped: Any


@dataclasses.dataclass(frozen=True, eq=False)
class LMKernel:
    """Levenberg–Marquardt with true-loss acceptance (see the module docstring).

    Attributes:
        residuals: ``u (k,) -> r (m,)``, differentiable.
        loss: ``u (k,) -> L`` (true objective; NaN for a failed run). Default ``½‖r‖²``.
        jacobian: "dense" (``jax.jacfwd``), "matrix-free" (CG on JVP/VJP) or "auto".
        mu0: initial damping (dense: of Marquardt's diag(JᵀJ); matrix-free: relative to the
            mean diagonal of JᵀJ, estimated).
        max_step: the initial trust region, a bound on ‖δ‖ in u (longer steps are scaled
            down to it); it doubles after a good step that reached it (ρ > 0.75), up to
            ``16·max_step``, and halves with every refused step.
        min_step: the trust region below which the method reports ``stalled``.
        cg_iters: conjugate-gradient iterations of the matrix-free solve.
        jac: optional ``u (k,) -> J (m, k)``, the residuals' Jacobian computed by the caller
            (e.g. from a known block structure: identification's segment states); used by
            the dense solve, whatever ``jacobian`` says.
    """

    residuals: Callable
    loss: Callable | None = None
    jacobian: str = "auto"
    mu0: float = 0.1
    max_step: float = 1.0
    min_step: float = 1e-3
    cg_iters: int = 50
    jac: Callable | None = None

    def __post_init__(self):
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {', '.join(JACOBIANS)}; got "
                             f"{self.jacobian!r}")
        for name in ("mu0", "max_step", "min_step"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0; got {v!r}")
        if not (isinstance(self.cg_iters, int) and self.cg_iters >= 1):
            raise ValueError(f"cg_iters must be an integer ≥ 1; got {self.cg_iters!r}")

    def _loss(self, u, r):
        return self.loss(u) if self.loss is not None else 0.5 * jnp.sum(r * r)

    def init(self, u0) -> LMState:
        """The state at ``u0``; ``ValueError`` if the residuals or the loss are not finite."""
        u0 = jnp.asarray(u0, jnp.float64)
        r = self.residuals(u0)
        return self._state(u0, r, self._loss(u0, r))

    def start(self, u0, r) -> LMState:
        """The state at ``u0`` (k,) with its residuals ``r`` (m,) computed by the caller, so
        that a compiled :meth:`propose` and :meth:`accept` see one signature from the first
        step on. The loss is ``½‖r‖²`` (a kernel with its own ``loss`` uses :meth:`init`)."""
        r = jnp.asarray(r, jnp.float64)
        return self._state(jnp.asarray(u0, jnp.float64), r, 0.5 * jnp.sum(r * r))

    def _state(self, u, r, loss) -> LMState:
        """A first step's state at ``u`` with residuals ``r`` and ``loss``: every leaf strongly
        typed (float64, int32)."""
        f64, i32 = jnp.float64, jnp.int32
        return LMState(u, r, loss, jnp.asarray(-1.0, f64), jnp.asarray(2.0, f64),
                       jnp.asarray(self.max_step, f64), jnp.asarray(0, i32),
                       jnp.asarray(0, i32))

    def _dense(self, state):
        J = self.jac(state.u) if self.jac is not None else jax.jacfwd(self.residuals)(state.u)
        return self._dense_from(J, state)

    def _dense_from(self, J, state):
        A = J.T @ J
        g = J.T @ state.r
        d = jnp.maximum(jnp.diag(A), 1e-12 * jnp.max(jnp.diag(A)) + 1e-300)
        mu = jnp.where(state.mu < 0, self.mu0, state.mu)  # dimensionless: D carries the scale
        delta = jnp.linalg.solve(A + mu * jnp.diag(d), -g)
        return delta, g, mu, lambda v: A @ v

    def _matrix_free(self, state):
        _, jvp = jax.linearize(self.residuals, state.u)
        vjp = jax.linear_transpose(jvp, state.u)
        JtJ = lambda v: vjp(jvp(v))[0]
        g = vjp(state.r)[0]
        scale = jnp.sum(jvp(jnp.ones_like(state.u)) ** 2) / state.u.shape[0]
        mu = jnp.where(state.mu < 0, self.mu0 * scale + 1e-300, state.mu)
        delta, _ = jax.scipy.sparse.linalg.cg(lambda v: JtJ(v) + mu * v, -g,
                                              maxiter=self.cg_iters)
        return delta, g, mu, JtJ

    def _use_dense(self, k: int) -> bool:
        return (self.jac is not None or self.jacobian == "dense"
                or (self.jacobian == "auto" and k <= DENSE_MAX_PARAMS))

    def update(self, state: LMState) -> tuple[LMState, LMInfo]:
        """One damped Gauss–Newton step, accepted only if the true loss falls
        (:meth:`propose`, the residuals at its candidate, :meth:`accept`)."""
        proposal = self.propose(state)
        r_new = self.residuals(proposal.u)
        return self.accept(state, proposal, r_new)

    def propose(self, state: LMState, J=None) -> LMProposal:
        """The step's candidate: the damped Gauss–Newton step from ``state``, clipped to the
        trust region. ``J`` (m, k): the Jacobian at ``state.u`` when the caller computed it
        (then the dense solve, whatever ``jacobian`` says); default the kernel's own."""
        if J is not None:
            solve = lambda s: self._dense_from(J, s)
        else:
            solve = self._dense if self._use_dense(state.u.shape[0]) else self._matrix_free
        delta, g, mu, JtJ = solve(state)
        norm = jnp.linalg.norm(delta)
        clipped = norm > state.radius
        delta = delta * jnp.minimum(1.0, state.radius / jnp.maximum(norm, 1e-300))
        pred = -(g @ delta + 0.5 * delta @ JtJ(delta))  # the model's decrease of ½‖r‖²
        return LMProposal(state.u + delta, delta, g, mu, pred, clipped)

    def accept(self, state: LMState, proposal: LMProposal, r_new) -> tuple[LMState, LMInfo]:
        """The state after ``proposal`` given the residuals ``r_new`` (m,) at its ``u``:
        accepted only if the true loss is finite and lower."""
        u_new, delta, g, mu, pred, clipped = proposal
        loss_new = self._loss(u_new, r_new)
        ok = (jnp.isfinite(loss_new) & jnp.all(jnp.isfinite(r_new)) & (loss_new < state.loss)
              & jnp.all(jnp.isfinite(delta)))
        actual = 0.5 * (jnp.sum(state.r**2) - jnp.sum(r_new**2))
        rho = actual / jnp.where(pred > 0, pred, jnp.inf)
        mu_ok = mu * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        new = LMState(
            u=jnp.where(ok, u_new, state.u),
            r=jnp.where(ok, r_new, state.r),
            loss=jnp.where(ok, loss_new, state.loss),
            mu=jnp.where(ok, mu_ok, mu * state.nu),
            nu=jnp.where(ok, 2.0, 2.0 * state.nu),
            radius=jnp.where(ok, jnp.where(clipped & (rho > 0.75),
                                           jnp.minimum(2.0 * state.radius, 16 * self.max_step),
                                           state.radius),
                             0.5 * state.radius),
            n_rejected=state.n_rejected + jnp.where(ok, 0, 1),
            step=state.step + 1,
        )
        info = LMInfo(loss_new, ok, jnp.linalg.norm(g), jnp.linalg.norm(delta), rho, new.mu,
                      new.radius < self.min_step)
        return new, info


def least_squares(residuals: Callable, u0, *, loss: Callable | None = None, steps: int = 50,
                  **options) -> tuple[LMState, list[LMInfo]]:
    """Run :class:`LMKernel` for ``steps`` updates from ``u0`` (one compile).

    Returns the final state (its ``u`` is the best point: only improving steps are taken) and
    the per-step infos. ``ValueError`` if the start is not finite.
    """
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be an integer ≥ 1; got {steps!r}")
    lm = LMKernel(residuals, loss, **options)
    state = jax.jit(lm.init)(u0)
    check_start(state)
    update = jax.jit(lm.update)
    infos = []
    for _ in range(steps):
        state, info = update(state)
        infos.append(info)
    return state, infos


def check_start(state: LMState) -> None:
    """``ValueError`` if the residuals or the loss at the start are not finite."""
    r, loss = np.asarray(state.r), float(state.loss)
    if not (np.all(np.isfinite(r)) and np.isfinite(loss)):
        bad = int(np.sum(~np.isfinite(r)))
        raise ValueError(f"least squares: the residuals are not finite at the start ({bad} of "
                         f"{r.size} non-finite, loss {loss:g}): start from a working point")
