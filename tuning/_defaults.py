"""``fpic tune``'s defaults, per plant: what met issue 11's bar on the rig.

``bench/bench_tune_default.py`` runs ``fpic tune --plant dc-motor --controller wspd --deformation
rotation --loads none,1,2`` with nothing else and checks, against the paper's gains over the
paper's 10–45 s window at T = 45 s, every load: μ_e and e_max ≥ 30 % better, the PWM's total
variation no higher, at most 5 % of its power above 5 Hz; docs/tuning.md has the figures. ``fpic
demo`` tunes with the same method and objective (one load's 10-s runs, 40 s).
"""

from __future__ import annotations

#: The fastest to the best cost on the parametric problems measured: CMA-ES on one scenario per
#: task first, then on the whole objective (docs/tuning.md, round D: at 10 s 0.97× optuna's
#: CMA-ES and 0.91× our plain CMA-ES over 10 seeds, level at 40 s; for a free kernel,
#: tune_staged: CMA-ES on the parametric family, then adam). On an objective with one scenario
#: per task (the demo's) it is the plain CMA-ES.
DEFAULT_METHOD = "mf-cmaes"
#: ``fpic tune``'s method when ``--params`` names a free kernel's taps (``taps@j``): the fastest
#: there, and the lowest cost and held-out ratio (docs/tuning.md, fourth round).
DEFAULT_METHOD_FREE_KERNEL = "staged"
#: The names of ``tune(method=…)`` (:data:`tuning.METHODS` builds their solvers; a test ties
#: the two), here so that the CLI lists them without importing JAX.
METHOD_NAMES = ("adam", "sgd", "adabelief", "lbfgs", "lm", "hybrid", "cmaes", "mf-cmaes",
                "sep-cmaes", "random")
#: Wall seconds after compilation: on 2 cores mf-cmaes (and CMA-ES before it) meets the bar here
#: on 3 of 3 seeds, better than the former 90-s default on each
#: (docs/tuning_results/tune_default_mf_seed*.json, tune_default_30s_seed*.json).
DEFAULT_BUDGET = 30.0
#: ``method="mf-cmaes"``: its first phase (CMA-ES on one scenario per task,
#: :class:`tuning.ScenarioSubset`) ends after this many evaluations per tuned parameter or at
#: this share of the budget, whichever comes first; its second (CMA-ES on the whole objective
#: from the first phase's best) starts with this step (box fractions). Measured on the default
#: objective at 10 s (docs/tuning.md, "Round D").
MF_FIRST_EVALS_PER_PARAM = 50
MF_SHARE = 0.5
MF_FINE_SIGMA0 = 0.05
#: Share of the budget the global phase (CMA-ES) of ``method="hybrid"`` and of
#: :func:`tuning.tune_staged` takes.
HYBRID_GLOBAL_SHARE = 0.3
DEFAULT_PARAMS = {"dc-motor": ("Lambda", "lam", "p", "lambda_a", "f_c", "eps", "qdd_max"),
                  "puma3": ("Lambda", "lam", "p", "lambda_a")}
#: Trajectory terms: tracking; the PWM may not switch more than with the starting gains, and
#: (absolutely: the paper's gains limit-cycle on the rig model) at most
#: ``TermOptions.oscillation_limit`` of its power may lie above 5 Hz.
DEFAULT_TERMS = {"dc-motor": {"mu_e": 1.0, "e_max": 1.0, "chattering_rise": 100.0,
                              "oscillation_excess": 100.0},
                 "puma3": {"mu_e": 1.0, "e_max": 1.0}}
#: Set-point terms: the overshoot may not grow, and settle fast.
DEFAULT_SETPOINT_TERMS = {"overshoot_rise": 100.0, "settle": 0.2}
#: The ``*_rise`` constraints' ratio: a margin for the paper's 45 s beyond the 20 s tuning runs.
DEFAULT_RISE_LIMIT = 0.95
#: The rig takes q̈_max < R only; above this share of R the tanh limit does nothing anyway.
QDD_MAX_SHARE_OF_R = 0.9

# the rest of tuning.default_objective's recipe (tuning/_recipe.py)
#: Tuning horizon of the trajectory [s] (dc-motor: one period after the 10 s transient).
DEFAULT_T = {"dc-motor": 20.0, "puma3": 10.0}
#: Experiments, each a task of the objective.
DEFAULT_EXPERIMENTS = {"dc-motor": ("trajectory", "setpoints"), "puma3": ("trajectory",)}
#: Over the scenarios of each experiment.
DEFAULT_AGGREGATION = "smooth_max"
#: The constraint "overshoot ≤ limit" [%] of the overshoot_excess term.
DEFAULT_OVERSHOOT_LIMIT = 0.5


def weights_text(weights: dict[str, float]) -> str:
    """``{"mu_e": 1.0}`` -> ``"mu_e=1"`` (the CLI's syntax)."""
    return ",".join(f"{k}={w:g}" for k, w in weights.items())


def qdd_max_bounds(bounds: dict, names, R: float) -> dict:
    """``bounds`` with q̈_max's upper end below ``QDD_MAX_SHARE_OF_R·R`` when q̈_max is tuned,
    R is not and the caller gave no bounds for it (so that the rig accepts the result)."""
    from ._space import DEFAULT_BOUNDS

    if "qdd_max" in names and "qdd_max" not in bounds and "R" not in names:
        lo, hi = DEFAULT_BOUNDS["qdd_max"]
        return {**bounds, "qdd_max": (lo, min(hi, QDD_MAX_SHARE_OF_R * R))}
    return bounds
