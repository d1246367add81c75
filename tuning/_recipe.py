"""``fpic tune``'s tuning recipe, built once: scenario sets, space, terms, options, objective.

:func:`default_objective` with no arguments is the objective of ``fpic tune`` with no flags
(:mod:`tuning._defaults`): WSPD + rotation on the rig, loads none, 1 and 2, a 20 s trajectory
(window 10–20 s) and the Table III set-points; Λ, λ, p, λ_a, f_c, ε, q̈_max (q̈_max kept below
its share of R, as the rig requires); μ_e + e_max + 100·chattering_rise on the trajectory and
100·overshoot_rise + 0.2·settle on the set-points, each a smooth max over the loads, normalised
at the starting (the paper's) gains. Every keyword changes one piece of it; ``fpic tune``, ``fpic
demo`` and the tuning benchmarks build their objectives here::

    import tuning
    objective = tuning.default_objective()                      # fpic tune's
    objective = tuning.default_objective(loads=("1",), T=10.0,  # one load, trajectory only
                                         experiments=("trajectory",), aggregation="mean")
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np

import fpic_jax as fj

from . import _defaults
from ._objective import Objective, Task, make_objective
from ._scenarios import ScenarioSet, motor_scenarios, puma_scenarios
from ._space import ParamSpace, expand_joints, param_space
from ._terms import TermOptions


def default_scenarios(plant: str = "dc-motor", controller: str = "wspd",
                      deformation: str = "rotation", *, loads: Sequence[str] = fj.LOAD_NAMES,
                      experiments: Sequence[str] | None = None, T: float | None = None,
                      window=None, mismatch_draws: int = 0, mismatch_spread: float = 0.1,
                      noise_sigma: float = 0.0, noise_seeds: Sequence[int] = (0,),
                      seed: int = 0, **overrides) -> dict[str, ScenarioSet]:
    """``{experiment: ScenarioSet}`` of the tuning recipe.

    ``plant`` "dc-motor": one set per experiment (default: trajectory and set-points) over
    ``loads``, the trajectory over ``T`` (default: the scenario set's, 45 s; the tuning recipe's
    is :data:`tuning.DEFAULT_T`, 20 s) and ``window`` (default 10–45 s cut at T), the set-points
    over their own horizon; "puma3": the trajectory (T default 10 s) with
    ``noise_sigma``/``noise_seeds``. ``mismatch_draws`` perturbed plants per
    load (or for the arm), refused first (``ValueError``) when they cannot fit in memory;
    ``overrides``: starting/frozen parameters and loop keys (``h_max``, ``dither_draws``, ...).
    """
    if experiments is None:
        experiments = _defaults.DEFAULT_EXPERIMENTS[plant]
    if plant == "puma3":
        if tuple(experiments) != ("trajectory",):
            raise ValueError("puma3 has the trajectory experiment only (use --experiments "
                             "trajectory)")
        return {"trajectory": _built(functools.partial(
            puma_scenarios, controller, deformation, T=T or 10.0, window=window,
            noise_sigma=noise_sigma, noise_seeds=tuple(noise_seeds),
            mismatch_spread=mismatch_spread, seed=seed, **overrides), mismatch_draws)}
    if noise_sigma:
        raise ValueError("--noise-sigma applies to --plant puma3 only")
    return {e: _built(functools.partial(
        motor_scenarios, controller, deformation, loads=tuple(loads), experiment=e,
        T=T if e == "trajectory" else None, window=window if e == "trajectory" else None,
        mismatch_spread=mismatch_spread, seed=seed, **overrides), mismatch_draws)
        for e in experiments}


def _built(build, draws: int) -> ScenarioSet:
    """``build(mismatch_draws=draws)``, refused first (``ValueError``) when the set cannot fit:
    the set without draws gives the loop and the runs each draw adds."""
    base = build(mismatch_draws=0)
    if not draws:
        return base
    runs = base.size * (1 + draws)
    fj.check_memory(base.loop, batch=runs,
                    what=f"{runs:.3g} scenario runs ({base.size} x {1 + draws:.3g} plants)")
    return build(mismatch_draws=draws)


def tuned_names(names: Sequence[str], scenarios: Mapping[str, ScenarioSet]) -> tuple[str, ...]:
    """``names`` with ``Lambda@*`` and ``taps@*`` expanded for the scenarios' plant and kernel."""
    first = next(iter(scenarios.values()))
    kernel = getattr(first.loop.block, "kernel", None)
    return expand_joints(names, first.loop.plant.n, getattr(kernel, "M", None))


def default_space(names: Sequence[str], scenarios: Mapping[str, ScenarioSet],
                  bounds: Mapping[str, tuple[float, float]] | None = None) -> ParamSpace:
    """The space of ``names`` with ``bounds``, q̈_max below its share of the scenarios' R (the
    rig's limit) when it is tuned and neither R nor its bounds are given."""
    R = float(np.asarray(next(iter(scenarios.values())).knobs.control.R))
    return param_space(names, _defaults.qdd_max_bounds(dict(bounds or {}), names, R))


def default_objective(
    plant: str = "dc-motor",
    controller: str = "wspd",
    deformation: str = "rotation",
    *,
    params: Sequence[str] | None = None,
    terms: Mapping[str, float] | None = None,
    setpoint_terms: Mapping[str, float] | None = None,
    experiments: Sequence[str] | None = None,
    loads: Sequence[str] | None = None,
    T: float | None = None,
    window=None,
    mismatch_draws: int | None = None,
    mismatch_spread: float | None = None,
    noise_sigma: float | None = None,
    noise_seeds: Sequence[int] | None = None,
    seed: int | None = None,
    aggregation: str = _defaults.DEFAULT_AGGREGATION,
    temperature: float = 0.05,
    alpha: float = 0.5,
    rise_limit: float = _defaults.DEFAULT_RISE_LIMIT,
    overshoot_limit: float = _defaults.DEFAULT_OVERSHOOT_LIMIT,
    term_options: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    regularization: Mapping[str, float] | None = None,
    normalize: bool = True,
    scenarios: Mapping[str, ScenarioSet] | None = None,
    **overrides,
) -> Objective:
    """``fpic tune``'s objective (see the module docstring); every keyword is one of its options.

    Args:
        plant, controller, deformation: as ``fpic tune --plant/--controller/--deformation``.
        params: tuned names (default :data:`tuning.DEFAULT_PARAMS` of the plant; ``Lambda@*``,
            ``taps@*`` expanded).
        terms, setpoint_terms: ``{term: weight}`` of the trajectory and set-point tasks (default
            :data:`tuning.DEFAULT_TERMS` of the plant, :data:`tuning.DEFAULT_SETPOINT_TERMS`).
        experiments, loads, T, window, mismatch_draws, mismatch_spread, noise_sigma,
            noise_seeds, seed, overrides: the scenario sets (:func:`default_scenarios`; None:
            its default; T default :data:`tuning.DEFAULT_T` of the plant).
        aggregation, temperature, alpha: of every task over its scenarios.
        rise_limit, overshoot_limit, term_options: the :class:`TermOptions` (``term_options``:
            its other fields, e.g. ``{"overshoot_temp": 5e-5}``).
        bounds: tuning intervals (:func:`default_space`); regularization, normalize: as
            :func:`make_objective`.
        scenarios: prebuilt ``{experiment: ScenarioSet}`` in place of the scenario keywords
            (``ValueError`` if both are given).
    """
    scenario_kw = dict(experiments=experiments, loads=loads, window=window,
                       mismatch_draws=mismatch_draws, mismatch_spread=mismatch_spread,
                       noise_sigma=noise_sigma, noise_seeds=noise_seeds, seed=seed, **overrides)
    scenario_kw = {k: v for k, v in scenario_kw.items() if v is not None}  # None: the default
    if scenarios is None:
        T = _defaults.DEFAULT_T[plant] if T is None else T
        scenarios = default_scenarios(plant, controller, deformation, T=T, **scenario_kw)
    elif scenario_kw or T is not None:
        given = ", ".join([*scenario_kw, *(["T"] if T is not None else [])])
        raise ValueError(f"give scenarios or the scenario options ({given}), "
                         "not both")
    if not (math.isfinite(rise_limit) and rise_limit > 0):
        raise ValueError(f"rise_limit must be a finite ratio > 0; got {rise_limit:g}")
    names = tuned_names(params or _defaults.DEFAULT_PARAMS[plant], scenarios)
    options = TermOptions(overshoot_limit=overshoot_limit, rise_limit=rise_limit,
                          **dict(term_options or {}))
    weights = {"trajectory": _defaults.DEFAULT_TERMS[plant] if terms is None else terms,
               "setpoints": (_defaults.DEFAULT_SETPOINT_TERMS if setpoint_terms is None
                             else setpoint_terms)}
    tasks = [Task(s, dict(weights[e]), aggregation, temperature, alpha, options)
             for e, s in scenarios.items()]
    return make_objective(default_space(names, scenarios, bounds), tasks, normalize=normalize,
                          regularization=regularization)


def default_solver(method: str | None = None, **options):
    """``fpic tune``'s solver: the one ``--method`` names (default :data:`DEFAULT_METHOD`,
    CMA-ES in box coordinates with IPOP restarts), with ``tune``'s default options
    (``tuning.solvers._table.DEFAULT_OPTIONS``: populations of 8, ...) and any ``options``
    given. Use it with :func:`tuning.minimise` and a :class:`tuning.Budget`
    (``seconds=DEFAULT_BUDGET`` is ``fpic tune``'s)."""
    from .solvers._table import solver_for

    return solver_for(_defaults.DEFAULT_METHOD if method is None else method, **options)
