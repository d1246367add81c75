"""The tuning objective: tasks (a scenario set + weighted terms + an aggregation), summed.

``objective.value(u)`` is pure and jit/grad/jacfwd/vmap-able in the unconstrained vector ``u``
``(k,)``: it maps ``u`` to parameter values, runs every task's scenario set with ``vmap``,
evaluates the terms per scenario, normalises them (``normalize=True``: by their value at the
initial parameters, per scenario, so 1.0 = the initial gains), weights and sums them per
scenario, aggregates over the batch (mean / smooth max / CVaR / max) and sums over tasks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import fpic_jax as fj

from ._aggregate import aggregate, check_aggregation
from ._scenarios import ScenarioSet
from ._space import SENSING_TUNABLE, ParamSpace
from ._terms import (
    PENALTIES,
    RESIDUALS,
    RISES,
    SETPOINT_TERMS,
    TERMS,
    TermContext,
    TermOptions,
    rise,
    run_view,
    term_context,
    true_metrics,
)


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """One scenario set with its weighted terms and robust aggregation.

    Attributes:
        scenarios: the :class:`ScenarioSet` (B scenarios, one loop).
        weights: ``{term: weight}``, terms from :data:`tuning.TERMS`.
        aggregation: "mean", "smooth_max", "cvar" or "max" over the B scenarios.
        temperature, alpha: of the smooth max and of CVaR_α.
        options: :class:`TermOptions` of the surrogates.
    """

    scenarios: ScenarioSet
    weights: Mapping[str, float]
    aggregation: str = "mean"
    temperature: float = 0.05
    alpha: float = 0.5
    options: TermOptions = TermOptions()


class Evaluation(NamedTuple):
    """Per task: raw terms ``{term: (B,)}``, true metrics ``{name: (B,)}``, status ``(B,)``."""

    terms: tuple[dict[str, Any], ...]
    metrics: tuple[dict[str, Any], ...]
    status: tuple[Any, ...]
    costs: tuple[Any, ...]  #: (B,) weighted per-scenario cost of each task


#: Parameter regularisers ``knobs -> residuals r``; the loss adds ``w·‖r‖²`` (and
#: :meth:`Objective.residuals` appends ``√(2w)·r``, so that ½‖·‖² is the same).
#: ``taps_roughness``: the free kernel's smoothness (``fj.taps_roughness``).
REGULARIZERS = {
    "taps_roughness": lambda knobs: fj.taps_second_differences(knobs.kernel.logits,
                                                               knobs.control.H),
}


def _weighted_term(name, value, scale, task):
    """A term's share of the per-scenario cost before its weight: normalised by its start value
    ``scale``, a penalty as it is, a relative constraint ``relu(x/x0 - limit)^2``."""
    if name in PENALTIES:
        return value
    if name in RISES:
        return rise(value, scale, task.options.rise_limit)
    return value / scale


@dataclasses.dataclass(frozen=True, eq=False)
class Objective:
    """A sum of :class:`Task` costs over a :class:`ParamSpace` (see module docstring)."""

    space: ParamSpace
    tasks: tuple[Task, ...]
    contexts: tuple[TermContext, ...]
    scales: tuple[dict[str, np.ndarray], ...] | None = None
    base_knobs: tuple[Any, ...] = ()  #: each task's unbatched :class:`Knobs`
    #: per task ``{term: (B,)}`` residual scales (:meth:`with_residual_scales`), or None
    residual_scales: tuple[dict[str, np.ndarray], ...] | None = None
    shared: dict = dataclasses.field(default_factory=dict)  #: compiled functions, reused
    #: ``{name: weight}`` of parameter regularisers (:data:`REGULARIZERS`), added to the loss
    regularization: Mapping[str, float] = dataclasses.field(default_factory=dict)

    @property
    def normalized(self) -> bool:
        return self.scales is not None

    def _scales(self):
        if self.scales is not None:
            return self.scales
        return tuple(
            {n: np.ones(t.scenarios.size) for n in t.weights} for t in self.tasks
        )

    def evaluate(self, u) -> tuple[jax.Array, Evaluation]:
        """``(loss, Evaluation)`` at unconstrained ``u`` ``(k,)``; pure and differentiable."""
        return self.evaluate_values(self.space.to_values(u))

    def evaluate_values(self, values) -> tuple[jax.Array, Evaluation]:
        """``(loss, Evaluation)`` at parameter values ``(k,)`` (in their units)."""
        return self._evaluate_with(values, self._scales())

    def _map_runs(self, values, per_run):
        """Per task: ``(vmap of per_run(task, ctx, trajectory) over its scenarios, status)`` at
        parameter ``values`` (``ctx``: the run's own view of the task's context)."""
        out = []
        for i, (task, ctx) in enumerate(zip(self.tasks, self.contexts, strict=True)):
            run = task.scenarios.rollout(self.space.apply(self.base_knobs[i], values))
            one = lambda tr, ideal, task=task, ctx=ctx: per_run(task, run_view(ctx, ideal), tr)
            out.append((jax.vmap(one)(run.trajectory, ctx.ideal), run.status))
        return out

    def _runs(self, values, scales):
        """Per task: (terms, metrics, status, weighted normalised terms ``{name: (B,)}``)."""

        def per_run(task, c, tr):
            return {name: TERMS[name](tr, c) for name in task.weights}, true_metrics(tr, c)

        out = []
        for i, (task, ((terms, metrics), status)) in enumerate(
            zip(self.tasks, self._map_runs(values, per_run), strict=True)
        ):
            weighted = {name: w * _weighted_term(name, terms[name], scales[i][name], task)
                        for name, w in task.weights.items()}
            out.append((terms, metrics, status, weighted))
        return out

    def _evaluate_with(self, values, scales):
        total = 0.0
        ev = ([], [], [], [])
        for task, (terms, metrics, status, weighted) in zip(
            self.tasks, self._runs(values, scales), strict=True
        ):
            cost = sum(weighted.values())
            cost = jnp.where((status & fj.ERROR_MASK) != 0, jnp.nan, cost)
            total = total + aggregate(cost, task.aggregation, temperature=task.temperature,
                                      alpha=task.alpha)
            for lst, x in zip(ev, (terms, metrics, status, cost), strict=True):
                lst.append(x)
        if self.regularization:
            knobs = self.space.apply(self.base_knobs[0], values)
            for name, w in self.regularization.items():
                total = total + w * jnp.sum(REGULARIZERS[name](knobs) ** 2)
        return total, Evaluation(*(tuple(x) for x in ev))

    def _raw_residuals(self, values):
        """Per task, per term: the residual forms ``(B, m)`` of every scenario, and status."""
        return self._map_runs(
            values, lambda task, c, tr: {name: RESIDUALS[name](tr, c) for name in task.weights}
        )

    def with_residual_scales(self, u) -> Objective:
        """This objective with its residuals normalised at ``u``: each scenario's and term's
        ``½‖r‖²`` is then ``w / B`` there (the loss's share of a normalised term; a penalty keeps
        its own scale, ``w·v``). ``ValueError`` when a residual is not finite at ``u``."""
        raw = jax.jit(self._raw_residuals)(self.space.to_values(jnp.asarray(u, jnp.float64)))
        scales = []
        for task, (res, status) in zip(self.tasks, raw, strict=True):
            if np.any(fj.is_error(status)):
                raise ValueError("least squares: a scenario fails at the start "
                                 f"({task.scenarios.labels[int(np.argmax(fj.is_error(status)))]}"
                                 "): start from a working point")
            sc = {}
            for name, w in task.weights.items():
                half = 0.5 * np.sum(np.asarray(res[name]) ** 2, axis=1)  # (B,)
                if not np.all(np.isfinite(half)):
                    raise ValueError(f"least squares: term {name} is not finite at the start")
                share = w / task.scenarios.size
                if name in RISES:  # the start's value x0 (the residual is relu(x/x0 - limit))
                    sc[name] = np.asarray(res[name])[:, 0]
                elif name in PENALTIES:
                    sc[name] = np.full(task.scenarios.size, np.sqrt(w))
                else:
                    sc[name] = np.sqrt(share / np.maximum(half, 1e-300))
            scales.append(sc)
        return dataclasses.replace(self, residual_scales=tuple(scales), shared=self.shared)

    def residuals(self, u) -> jax.Array:
        """The least-squares model of the loss at ``u`` ``(k,)``: the residual forms of every
        term (:data:`tuning.TERMS`' ``RESIDUALS``: every sample of the window for tracking and
        effort terms), per scenario, scaled by :meth:`with_residual_scales` (required first).
        Its ``½‖r‖²`` equals the normalised loss at the start; elsewhere it models it (the true
        loss still decides which step is taken). NaN for a failed run."""
        if self.residual_scales is None:
            raise ValueError("call Objective.with_residual_scales(u0) before residuals()")
        parts = []
        for task, sc, (res, status) in zip(
            self.tasks, self.residual_scales, self._raw_residuals(self.space.to_values(u)),
            strict=True,
        ):
            failed = ((status & fj.ERROR_MASK) != 0)[:, None]
            for name, w in task.weights.items():
                if name in RISES:
                    x0 = jnp.asarray(sc[name])[:, None]
                    r = np.sqrt(2.0 * w / task.scenarios.size) * jax.nn.relu(
                        res[name] / x0 - task.options.rise_limit)
                else:
                    r = res[name] * jnp.asarray(sc[name])[:, None]
                parts.append(jnp.ravel(jnp.where(failed, jnp.nan, r)))
        if self.regularization:
            knobs = self.space.apply(self.base_knobs[0], self.space.to_values(u))
            for name, w in self.regularization.items():
                parts.append(np.sqrt(2.0 * w) * jnp.ravel(REGULARIZERS[name](knobs)))
        return jnp.concatenate(parts)

    def take(self, keep) -> Objective:
        """This objective on a subset of its scenarios: ``keep[i]``, the indices of task i's
        scenarios to keep (:meth:`ScenarioSet.take`). Each kept scenario keeps its own
        normalisation (its start values), so a kept scenario's cost is the same here; only the
        aggregation runs over fewer. A cheaper stand-in for a search's first phase
        (:class:`tuning.ScenarioSubset`)."""
        keep = tuple(keep)
        if len(keep) != len(self.tasks):
            raise ValueError(f"keep needs one index list per task ({len(self.tasks)}); "
                             f"got {len(keep)}")
        tasks = tuple(dataclasses.replace(t, scenarios=t.scenarios.take(idx))
                      for t, idx in zip(self.tasks, keep, strict=True))  # checks each list
        rows = [np.asarray(idx, np.int64) for idx in keep]
        contexts = tuple(c if c.ideal is None else dataclasses.replace(c, ideal=c.ideal[r])
                         for c, r in zip(self.contexts, rows, strict=True))

        def pick(per_task):  # per task {term: (B,)} -> the kept rows
            return None if per_task is None else tuple(
                {name: np.asarray(v)[r] for name, v in sc.items()}
                for sc, r in zip(per_task, rows, strict=True))

        return dataclasses.replace(self, tasks=tasks, contexts=contexts,
                                   scales=pick(self.scales),
                                   residual_scales=pick(self.residual_scales), shared={})

    def jit_evaluate_values(self, values):
        """Jitted :meth:`evaluate_values`; one compilation shared by the objectives that
        :func:`make_objective` derives from one another (scales are an argument)."""
        if "evaluate" not in self.shared:
            self.shared["evaluate"] = jax.jit(self._evaluate_with)
        return self.shared["evaluate"](jnp.asarray(values, jnp.float64), self._scales())

    def value(self, u) -> jax.Array:
        return self.evaluate(u)[0]

    def describe(self) -> dict[str, Any]:
        """The objective as plain data (for the gains file)."""
        terms, weights = [], {}
        for i, t in enumerate(self.tasks):
            for name, w in t.weights.items():
                key = f"{t.scenarios.experiment}.{name}"
                terms.append(key)
                weights[key] = float(w)
            del i
        aggs = sorted({t.aggregation for t in self.tasks})
        return {
            "name": "+".join(f"{t.aggregation}({t.scenarios.experiment})" for t in self.tasks),
            "terms": terms,
            "weights": weights,
            "aggregation": aggs[0] if len(aggs) == 1 else "mean",
            "per_task_aggregation": [t.aggregation for t in self.tasks],
            "normalized_by_initial": self.normalized,
            "options": [t.options._asdict() for t in self.tasks],
            "regularization": dict(self.regularization),
        }


def _check_sensing_bounds(space: ParamSpace, scenarios: ScenarioSet, knobs) -> None:
    """Tuned sensing fields must be valid over their whole interval at the loop's δt (f_c below
    Nyquist, Λ_f a stable Eq. 35 filter): a ``ValueError`` before anything runs."""
    for name, lo, hi, _ in space._rows():
        if name not in SENSING_TUNABLE:
            continue
        ends = np.array([lo, hi * (1 - 1e-9)])  # the interval is open at hi
        try:
            fj.validate_sensing(knobs.sensing._replace(**{name: ends}), scenarios.loop.sensing,
                             scenarios.loop.dt)
        except ValueError as exc:
            raise ValueError(
                f"tuning interval of {name} ({lo:g}, {hi:g}) on the {scenarios.experiment} "
                f"scenarios: {exc} (narrow it with bounds={{{name!r}: (lo, hi)}} or "
                f"--bounds {name}=LO:HI)"
            ) from None


def make_objective(space: ParamSpace, tasks, *, normalize: bool = True, values0=None,
                   regularization: Mapping[str, float] | None = None) -> Objective:
    """Check the tasks, build their contexts and (``normalize``) the per-scenario scales.

    Scales are the terms' values at ``values0`` ``(k,)`` (default: the tasks' current values of
    the tuned parameters, e.g. the paper's gains), per scenario. ``regularization``
    ``{name: weight}`` adds parameter regularisers (:data:`REGULARIZERS`, e.g.
    ``{"taps_roughness": 1e-3}`` for a free kernel), not normalised. Raises
    ``ValueError`` on an unknown term, a bad aggregation, an empty task list, or initial
    parameters that fail (a bad status or a non-finite term) on some scenario.
    """
    tasks = tuple(tasks)
    if not tasks:
        raise ValueError("an objective needs at least one task")
    for t in tasks:
        if not t.weights:
            valid = ", ".join(TERMS)
            raise ValueError(f"task on {t.scenarios.experiment}: no terms; valid: {valid}")
        for name, w in t.weights.items():
            if name not in TERMS:
                raise ValueError(f"unknown term {name!r}; valid: {', '.join(TERMS)}")
            if not np.isfinite(w):
                raise ValueError(f"weight of {name} must be finite; got {w!r}")
        check_aggregation(t.aggregation, t.temperature, t.alpha)
    joints = {t.scenarios.loop.plant.n for t in tasks}
    if len(joints) > 1:
        raise ValueError(f"the tasks' plants have different joint counts {sorted(joints)}")
    space = space.for_joints(joints.pop())
    contexts = tuple(term_context(t.scenarios, t.options) for t in tasks)
    for t, c in zip(tasks, contexts, strict=True):
        for name in t.weights:
            if name in SETPOINT_TERMS and not c.segments:
                raise ValueError(f"term {name!r} needs a set-point scenario set")
    knobs = tuple(t.scenarios.knobs for t in tasks)
    for t, k in zip(tasks, knobs, strict=True):
        _check_sensing_bounds(space, t.scenarios, k)
    regularization = dict(regularization or {})
    for name, w in regularization.items():
        if name not in REGULARIZERS:
            raise ValueError(f"unknown regulariser {name!r}; valid: {', '.join(REGULARIZERS)}")
        if not (np.isfinite(w) and w >= 0):
            raise ValueError(f"weight of {name} must be a finite number ≥ 0; got {w!r}")
        if name == "taps_roughness" and not space.taps:
            raise ValueError("taps_roughness regularises a free kernel: tune its logits (taps@j)")
    obj = Objective(space, tasks, contexts, None, knobs, regularization=regularization)
    if values0 is None:
        values0 = space.initial(knobs[0])
    if not normalize:
        return obj
    _, ev = obj.jit_evaluate_values(jnp.asarray(values0, dtype=jnp.float64))
    scales = []
    for t, terms, status in zip(tasks, ev.terms, ev.status, strict=True):
        bad = np.flatnonzero(fj.is_error(status))
        if bad.size:

            lab = t.scenarios.labels[bad[0]]
            raise ValueError(
                f"the initial parameters fail on scenario {lab!r} "
                f"({fj.describe(int(np.asarray(status)[bad[0]]))}): start from a working point"
            )
        sc = {}
        for name in t.weights:
            v = np.asarray(terms[name], dtype=np.float64)
            if name not in PENALTIES and not np.all(np.isfinite(v) & (v > 0)):
                raise ValueError(
                    f"term {name} is {v} at the initial parameters: cannot normalise by it "
                    "(use normalize=False)"
                )
            sc[name] = v
        scales.append(sc)
    return dataclasses.replace(obj, scales=tuple(scales))
