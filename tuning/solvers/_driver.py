"""``minimise(objective, solver, ...)``: the one driver loop of every solver.

The driver owns what is the same for every solver: the start, the budget (agreed by every
process), the clock (compilation excluded), the progress meter, the history, the best point so
far, a stop request (Ctrl-C under :func:`tuning.interruptible`) and checkpoint/resume. A solver
only says how to take a step (:mod:`tuning.solvers._solver`). optimistix's ``minimise(fn,
solver, y0)`` is the model; the loop stays on the host because CMA-ES, wall-time budgets,
progress lines, checkpoints and several processes need it.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from .. import _checkpoint as ckpt
from .. import _distributed as dist
from .._objective import Objective
from ._budget import Budget, Clock
from ._problem import Problem
from ._progress import as_meter
from ._solver import AbstractSolver, Step, as_steps, fmt

#: The checkpoint part of a :func:`minimise` run.
PART = "minimise"


class TuneResult(NamedTuple):
    """The result of :func:`minimise` (and of :func:`tuning.tune`).

    Attributes:
        values: the best parameter values ``{name: value}`` [their units].
        u: the best unconstrained vector ``(k,)``.
        loss: the objective at ``values`` (the lowest finite loss evaluated).
        initial_loss: the objective at the start (the first evaluation of the run).
        history: one entry per step: ``time`` [s after compilation], ``loss`` (the best loss
            that step evaluated), ``best_loss`` (so far), ``evals`` (cumulative), and the
            solver's diagnostics (``grad_norm``, ``accepted``, ``mu``, ``stage``...; None
            where a step has none).
        method: the solver's name.
        stats: solver-specific figures (``rejected`` steps, ``restarts``, ``gradients``:
            "forward"/"reverse", ``jacobian``, ``fd_check``, ``stages``...) and, for every
            solver, ``failed``: evaluations that were not finite, ``steps``, ``evals``.
        compile_time: seconds spent compiling (outside the clock).
        moved: starting values moved inside their bounds (see ``ParamSpace.initial_u``).
        partial: a stop request ended the run early; the values are the best so far.
    """

    values: dict[str, float]
    u: np.ndarray
    loss: float
    initial_loss: float
    history: dict[str, list]
    method: str
    stats: dict[str, Any]
    compile_time: float
    moved: tuple[str, ...]
    partial: bool = False


class _Record:
    """The history and the best so far (mutable, pickled into checkpoints)."""

    def __init__(self):
        self.hist: dict[str, list] = {k: [] for k in ("time", "loss", "best_loss", "evals")}
        self.best_u: np.ndarray | None = None
        self.best_loss = np.inf
        self.initial_loss: float | None = None
        self.evals = 0
        self.failed = 0
        self.steps = 0

    def see(self, s: Step, *, ties: bool = False) -> None:
        """Take ``s`` into the best so far (``ties``: an equal loss replaces the best)."""
        self.evals += s.evals
        self.failed += s.failed
        if not s.comparable:
            return
        loss = float(s.loss)
        if self.initial_loss is None:
            self.initial_loss = loss
        if s.u is not None and np.isfinite(loss) and (
                loss < self.best_loss or (ties and loss <= self.best_loss)):
            self.best_u, self.best_loss = np.array(s.u, dtype=np.float64), loss

    def append(self, s: Step, now: float) -> None:
        self.see(s)
        n = len(self.hist["time"])
        row = {"time": now, "loss": float(s.loss), "best_loss": self.best_loss,
               "evals": self.evals, **s.info}
        for k, v in row.items():
            if k not in self.hist:
                self.hist[k] = [None] * n
            self.hist[k].append(v)
        for lst in self.hist.values():
            if len(lst) == n:
                lst.append(None)


def start_point(objective: Objective, values0) -> tuple[np.ndarray, tuple[str, ...]]:
    """``(u0, moved)`` of ``objective`` from ``values0`` (see :meth:`Problem.start`)."""
    return Problem(objective).start(values0)


def minimise(
    objective: Objective | Problem,
    solver: AbstractSolver,
    *,
    budget: Budget,
    values0=None,
    seed: int = 0,
    progress: Any = True,
    checkpointer: ckpt.Checkpointer | None = None,
) -> TuneResult:
    """Minimise ``objective`` over its parameter space with ``solver``.

    Args:
        objective: from :func:`tuning.make_objective` (or a :class:`Problem`, e.g. a
            :class:`HostProblem` of a numpy function, for the black-box solvers).
        solver: a solver object (``tuning.CMAES()``, ``tuning.Adam(0.05)``, ``tuning.Staged(
            …)``, ...).
        budget: a :class:`tuning.Budget` of steps and/or wall seconds after compilation.
        values0: starting values ``(k,)`` in their units (default: the objective's base
            controller values).
        seed: of every random choice of the solver.
        progress: True (a bar on a terminal, a line every 10 s otherwise), False, or a progress
            meter (:mod:`tuning.solvers._progress`).
        checkpointer: a :class:`tuning.Checkpointer` the run saves its whole state to (the
            solver's state, numpy's global RNG, the history and the best so far) and, made with
            ``resume=True``, continues from: with a step budget the result equals an
            uninterrupted run's. Under :func:`tuning.interruptible` a Ctrl-C ends the run at the
            next step with the best so far, ``partial=True``.

    Returns:
        A :class:`TuneResult`.
    """
    if not isinstance(solver, AbstractSolver):
        raise ValueError(f"solver must be a tuning solver object (e.g. tuning.CMAES()); got "
                         f"{solver!r}")
    if not isinstance(budget, Budget):
        raise ValueError(f"budget must be a tuning.Budget; got {budget!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be an integer ≥ 0; got {seed!r}")
    meter = as_meter(progress) if dist.is_primary() else as_meter(False)
    with ckpt.using(checkpointer):
        result = _run(objective, solver, budget, values0, int(seed), meter)
    return result._replace(partial=True) if ckpt.stopped() else result


def _saved(check, budget: Budget):
    """The checkpoint's state of this part (None: none), checked: well formed, and no more steps
    done than ``budget.steps`` allows (``ValueError``)."""
    saved = check.restore(PART)
    if saved is None:
        return None
    saved = ckpt.check_state(check.path, PART, saved, {
        "record": _Record, "time": (float, int), "np_random": tuple, "state": object})
    if not (np.isfinite(saved["time"]) and saved["time"] >= 0):
        raise ckpt.malformed(check.path, f"time {saved['time']!r}", PART)
    done = saved["record"].steps
    if not (isinstance(done, int) and done >= 0):
        raise ckpt.malformed(check.path, f"steps {done!r}", PART)
    if budget.steps is not None and done > budget.steps:
        raise ValueError(f"--resume: {check.path} holds {done} steps done, more than the "
                         f"{budget.steps} asked (--steps, budget.steps): give --steps ≥ {done} "
                         "to continue it, or start afresh without --resume")
    try:
        np.random.RandomState().set_state(saved["np_random"])
    except Exception as exc:  # noqa: BLE001 - numpy's own TypeError, ValueError, IndexError...
        raise ckpt.malformed(check.path, f"np_random: {type(exc).__name__} {exc}", PART) \
            from None
    return saved


def _run(objective, solver, budget, values0, seed, meter):
    check = ckpt.current()
    saved = _saved(check, budget)  # before anything is compiled
    problem = objective if isinstance(objective, Problem) else Problem(objective)
    u0, moved = problem.start(values0)
    state, first = solver.init(problem, u0, seed, budget)
    rec = _Record()
    for s in as_steps(first):
        rec.see(s)
    elapsed = 0.0
    if saved is not None:
        if type(saved["state"]) is not type(state):
            raise ckpt.malformed(check.path, f"a {type(saved['state']).__name__} where "
                                 f"{solver.name} keeps a {type(state).__name__}", PART)
        state, rec, elapsed = saved["state"], saved["record"], saved["time"]
        np.random.set_state(saved["np_random"])
    # the clock: wall time since the loop started, minus what compiling took meanwhile
    t0, c0 = time.perf_counter() - elapsed, problem.compile_seconds
    now = lambda: time.perf_counter() - t0 - (problem.compile_seconds - c0)
    agreed = ckpt.agreed_budget(budget.allows)  # every process stops at the same step
    snap = lambda: {"state": state, "record": rec, "time": now(),
                    "np_random": np.random.get_state()}
    meter.start(budget.steps, problem.label or f"tune {solver.name}")
    if saved is not None:
        for _ in range(rec.steps):
            meter.update("resumed")
    resumed = saved is not None  # the first step from a checkpoint's state: a fault is the file's

    def guarded(fn, *a):
        try:
            return fn(*a)
        except (AttributeError, TypeError, KeyError, IndexError) as exc:
            if not resumed:
                raise
            raise ckpt.malformed(check.path, f"its first step failed: {type(exc).__name__}: "
                                 f"{exc}", PART) from exc

    try:
        while not guarded(solver.terminate, state) and agreed(rec.steps, now()):
            state, out = guarded(solver.step, problem, state, Clock(rec.steps, now()))
            resumed = False
            rec.steps += 1
            steps = as_steps(out)
            for s in steps:
                rec.append(s, now())
            s = steps[-1] if steps else Step(None, float("nan"), 0)
            meter.update(f"loss={fmt(s.loss)} best={fmt(rec.best_loss)} "
                         + (f"{s.text} " if s.text else "") + f"evals={rec.evals}")
            check.save(PART, rec.steps, snap)
        check.save(PART, rec.steps, snap, force=True)
    finally:
        meter.close()
    for last in as_steps(solver.final(problem, state)):
        rec.see(last, ties=True)
    initial = float(rec.initial_loss) if rec.initial_loss is not None else float("nan")
    best_u = rec.best_u if rec.best_u is not None else u0
    loss = rec.best_loss if rec.best_u is not None else initial  # nothing finite: the start
    stats = {**solver.stats(state), "failed": rec.failed, "steps": rec.steps,
             "evals": rec.evals}
    values = problem.values(best_u)
    return TuneResult(values, np.asarray(best_u), float(loss), initial, rec.hist, solver.name,
                      stats, problem.compile_seconds, moved)
