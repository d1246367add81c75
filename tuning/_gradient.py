"""Gradient tuner as an optax-style ``init``/``update`` pair of pure functions.

Gradients by reverse mode (``jax.value_and_grad``; long horizons rematerialise chunks via
``ClosedLoop(checkpoint=K)``) or forward mode (``jax.jacfwd``, cheaper for a handful of
parameters). A step whose loss, gradient or update is non-finite is rejected, never applied:
the state goes back to the best point seen, the optimiser's moments are reset and the step scale
is halved (a backtracking line search in effect); the rejection is counted and reported.

With ``backtrack=r`` a point whose loss is above ``r`` × the best so far is rejected the same
way (the optimiser walked off a cliff or into a chaotic region: go back, with half the step),
and each accepted step grows the scale back by :data:`BACKTRACK_GROWTH`, up to 1: a trust
region on the loss, for closed loops whose landscape has failure cliffs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._objective import Objective
from ._smoothing import Smoothing, smoothed_gradient

MODES = ("auto", "reverse", "forward")
#: ``mode="auto"`` picks forward mode up to this many parameters.
FORWARD_MAX_PARAMS = 6
#: With ``backtrack``: the step scale's growth per accepted step (after a rejection halved it).
BACKTRACK_GROWTH = 2.0 ** 0.25


def check_backtrack(backtrack) -> None:
    """``ValueError`` unless ``backtrack`` is None or a finite ratio > 1."""
    if backtrack is not None and not (math.isfinite(backtrack) and backtrack > 1):
        raise ValueError(f"backtrack must be a ratio > 1 (the loss over the best so far) "
                         f"or None; got {backtrack!r}")


class TunerState(NamedTuple):
    """u (k,) unconstrained; opt_state; step; n_rejected; best_u/best_loss; step scale."""

    u: Any
    opt_state: Any
    step: Any
    n_rejected: Any
    best_u: Any
    best_loss: Any
    scale: Any


class StepInfo(NamedTuple):
    """Diagnostics of one update, all evaluated at the state's ``u`` before the step.

    loss; grad (k,) and grad_norm (unclipped, in u); accepted; scale; values (k,) the
    parameters [their units]; worst (per task: ``{metric: max over scenarios}``).
    """

    loss: Any
    grad: Any
    grad_norm: Any
    accepted: Any
    scale: Any
    values: Any
    worst: Any
    #: smoothed tuners only (NaN otherwise): cosine between the first- and zeroth-order
    #: estimates, and the weight α of the first-order one in the blend
    cosine: Any = float("nan")
    fo_weight: Any = float("nan")


def resolve_mode(mode: str, k: int) -> str:
    """``"auto"`` -> ``"forward"`` for ``k ≤ FORWARD_MAX_PARAMS`` parameters, else ``"reverse"``."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
    if mode == "auto":
        return "forward" if k <= FORWARD_MAX_PARAMS else "reverse"
    return mode


def with_checkpoint(objective: Objective, chunk: int | None = None) -> Objective:
    """The objective with every loop rematerialising chunks of ``chunk`` steps in reverse mode
    (default ``ceil(sqrt(N))``: memory O(√N) for one extra forward pass)."""
    tasks = []
    for t in objective.tasks:
        n = t.scenarios.loop.n_steps
        k = chunk if chunk is not None else max(1, math.ceil(math.sqrt(n)))
        tasks.append(dataclasses.replace(t, scenarios=t.scenarios.with_loop(checkpoint=int(k))))
    # its own compiled functions: the loops differ, so the original's cache would run them wrong
    return dataclasses.replace(objective, tasks=tuple(tasks), shared={})


def adjoint_applies(objective: Objective) -> bool:
    """Whether every task's loop has a block with a weighted sum (ws, wspd, foctc), which
    ``ClosedLoop.weights_adjoint`` differentiates."""
    return all(hasattr(t.scenarios.loop.block, "kernel") for t in objective.tasks)


def with_weights_adjoint(objective: Objective) -> Objective:
    """The objective with every loop on ``ClosedLoop.weights_adjoint`` (reverse mode through
    the weighted sum without storing its history per step, each step rematerialised: memory
    per step independent of H, no chunk checkpointing needed). Reverse mode only."""
    if not adjoint_applies(objective):
        raise ValueError("weights_adjoint needs every loop's block to have a weighted sum "
                         "(ws, wspd, foctc); use checkpointing instead")
    tasks = tuple(dataclasses.replace(t, scenarios=t.scenarios.with_loop(
        weights_adjoint=True, checkpoint=0)) for t in objective.tasks)
    return dataclasses.replace(objective, tasks=tasks, shared={})


def _worst(ev) -> tuple[dict[str, Any], ...]:
    return tuple({k: jnp.max(v) for k, v in m.items()} for m in ev.metrics)


def value_and_grad(objective: Objective, mode: str):
    """``f(u) -> ((loss, Evaluation), grad)`` by the chosen mode (pure, unjitted)."""
    mode = resolve_mode(mode, objective.space.size)
    if mode == "reverse":
        vg = jax.value_and_grad(objective.evaluate, has_aux=True)
        return vg

    def fwd(u):
        def f(u):
            loss, ev = objective.evaluate(u)
            return loss, (loss, ev)

        g, aux = jax.jacfwd(f, has_aux=True)(u)
        return aux, g

    return fwd


def loss_and_grad(objective: Objective, mode: str):
    """``f(u) -> (loss, grad (k,))`` by the chosen mode: :func:`value_and_grad` without the
    evaluation's diagnostics (what :func:`tuning.smoothed_gradient` takes)."""
    vg = value_and_grad(objective, mode)

    def f(u):
        (loss, _), g = vg(u)
        return loss, g

    return f


@dataclasses.dataclass(frozen=True, eq=False)
class GradientTuner:
    """``init(u0) -> TunerState`` and ``update(state) -> (state, StepInfo)``, both pure."""

    objective: Objective
    optimizer: optax.GradientTransformation
    mode: str
    clip_norm: float | None = 1.0
    #: randomised smoothing of the gradient (:class:`tuning.Smoothing`), or None (plain AD)
    smoothing: Smoothing | None = None
    seed: int = 0
    #: the optimizer takes ``value``, ``grad`` and ``value_fn`` (a line search: optax.lbfgs)
    line_search: bool = False
    #: reject a point whose loss exceeds this multiple of the best so far (> 1), or None
    backtrack: float | None = None

    def __post_init__(self):
        if self.clip_norm is not None and not (self.clip_norm > 0):
            raise ValueError(f"clip_norm must be > 0 or None; got {self.clip_norm!r}")
        check_backtrack(self.backtrack)

    @property
    def _tx(self):
        if self.clip_norm is None:
            return self.optimizer
        return optax.chain(optax.clip_by_global_norm(self.clip_norm), self.optimizer)

    def init(self, u0) -> TunerState:
        u0 = jnp.asarray(u0, jnp.float64)
        return TunerState(
            u0,
            self._tx.init(u0),
            jnp.zeros((), jnp.int32),
            jnp.zeros((), jnp.int32),
            u0,
            jnp.asarray(jnp.inf),
            jnp.ones(()),
        )

    def update(self, state: TunerState) -> tuple[TunerState, StepInfo]:
        extra = ()
        if self.smoothing is None:
            (loss, ev), g = value_and_grad(self.objective, self.mode)(state.u)
        else:  # the loss at u, and the gradient from the perturbed points only
            loss, ev = self.objective.evaluate(state.u)
            sm = self.smoothing
            key = jax.random.fold_in(jax.random.key(self.seed), state.step)
            est = smoothed_gradient(loss_and_grad(self.objective, self.mode), state.u, key,
                                    sigma=sm.sigma, samples=sm.samples, blend=sm.blend,
                                    guard=sm.guard)
            g = est.grad
            extra = (est.cosine, est.weight)
        gnorm = jnp.sqrt(jnp.sum(g * g))
        if self.line_search:  # optax.lbfgs: it evaluates the loss along its direction
            updates, opt_state = self._tx.update(g, state.opt_state, state.u, value=loss,
                                                 grad=g, value_fn=self.objective.value)
        else:
            updates, opt_state = self._tx.update(g, state.opt_state, state.u)
        u_new = state.u + state.scale * updates
        ok = jnp.isfinite(loss) & jnp.all(jnp.isfinite(g)) & jnp.all(jnp.isfinite(u_new))
        grown = state.scale
        if self.backtrack is not None:  # best_loss is inf before the first accepted point
            ok = ok & (loss <= self.backtrack * state.best_loss)
            grown = jnp.minimum(1.0, BACKTRACK_GROWTH * state.scale)
        better = ok & (loss < state.best_loss)
        best_u = jnp.where(better, state.u, state.best_u)
        best_loss = jnp.where(better, loss, state.best_loss)
        fresh = self._tx.init(best_u)
        pick = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(ok, x, y), a, b)
        new = TunerState(
            u=jnp.where(ok, u_new, best_u),
            opt_state=pick(opt_state, fresh),
            step=state.step + 1,
            n_rejected=state.n_rejected + jnp.where(ok, 0, 1),
            best_u=best_u,
            best_loss=best_loss,
            scale=jnp.where(ok, grown, 0.5 * state.scale),
        )
        info = StepInfo(
            loss, g, gnorm, ok, state.scale, self.objective.space.to_values(state.u), _worst(ev),
            *extra,
        )
        return new, info


def finite_difference_check(objective: Objective, u, *, h: float = 1e-5, mode: str = "auto",
                            value_fn=None, grad_fn=None) -> dict[str, Any]:
    """Central differences of the loss in ``u`` against the AD gradient.

    Returns ``{"grad": (k,), "fd": (k,), "rel_error": max |g − fd| / max(|fd|, |g|, 1e-12)}``
    (per component ``rel_errors``). ``value_fn``/``grad_fn`` reuse compiled functions.
    """
    u = np.asarray(u, dtype=np.float64)
    value_fn = value_fn or jax.jit(objective.value)
    if grad_fn is None:
        vg = jax.jit(value_and_grad(objective, mode))
        grad_fn = lambda x: vg(x)[1]
    g = np.asarray(grad_fn(jnp.asarray(u)))
    fd = np.empty_like(u)
    for j in range(u.size):
        e = np.zeros_like(u)
        e[j] = h
        fd[j] = (float(value_fn(u + e)) - float(value_fn(u - e))) / (2 * h)
    denom = np.maximum(np.maximum(np.abs(fd), np.abs(g)), 1e-12)
    rel = np.abs(g - fd) / denom
    return {"grad": g, "fd": fd, "rel_errors": rel, "rel_error": float(np.max(rel))}
