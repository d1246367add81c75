"""Gradient-based tuning, robust objectives, vmapped/sharded sweeps and black-box baselines.

Tune a subset of the controller's real parameters through the closed loop::

    import tuning
    space = tuning.param_space(["Lambda", "lam", "p", "lambda_a"])
    loads = tuning.motor_scenarios("wspd", "rotation", loads=("none", "1", "2"), T=20.0)
    obj = tuning.make_objective(space, [tuning.Task(loads, {"mu_e": 1, "e_max": 1}, "smooth_max")])
    result = tuning.tune(obj, method="adam", steps=50)

Modules: ``_space`` (parameter selection, bijections), ``_scenarios`` (batched scenario sets),
``_terms`` (cost terms, exact metrics), ``_aggregate`` (mean / smooth max / CVaR),
``_objective`` (tasks summed), ``_gradient`` (optax-style tuner, FD check), ``_blackbox``
(random search, CMA-ES), ``_tune`` (one harness), ``_staged`` (a global phase in a small
family, then a gradient method in a large one), ``_sweep`` (grids, chunked and sharded),
``_distributed`` (several processes: jax.distributed, the launcher), ``_checkpoint``
(checkpoints, resume, Ctrl-C), ``cli`` (``fpic tune`` / ``fpic sweep``).
"""

from fpic_jax import (  # the gains file format is the core's (re-exported for convenience)
    GAINS_SCHEMA_VERSION,
    control_params_from_gains,
    load_gains,
    make_gains_record,
    save_gains,
    validate_gains,
)

from ._aggregate import AGGREGATIONS, aggregate
from ._blackbox import cmaes, random_search, sample_uniform
from ._checkpoint import Checkpointer, StopFlag, interruptible
from ._defaults import (
    DEFAULT_AGGREGATION,
    DEFAULT_BUDGET,
    DEFAULT_EXPERIMENTS,
    DEFAULT_METHOD,
    DEFAULT_METHOD_FREE_KERNEL,
    DEFAULT_OVERSHOOT_LIMIT,
    DEFAULT_PARAMS,
    DEFAULT_RISE_LIMIT,
    DEFAULT_SETPOINT_TERMS,
    DEFAULT_T,
    DEFAULT_TERMS,
    HYBRID_GLOBAL_SHARE,
    QDD_MAX_SHARE_OF_R,
    qdd_max_bounds,
)
from ._gradient import (
    MODES,
    GradientTuner,
    StepInfo,
    TunerState,
    finite_difference_check,
    loss_and_grad,
    resolve_mode,
    value_and_grad,
    with_checkpoint,
)
from ._identify import (
    Combination,
    Identification,
    PlantSpec,
    Prediction,
    fit_metrics,
    identify,
    motor_spec,
    predict,
    puma_spec,
    simulate_log,
)
from ._logs import ExperimentLog, LogError, load_log, make_log, write_log
from ._lsq import LevenbergMarquardt, LMInfo, LMState, least_squares
from ._objective import Evaluation, Objective, Task, make_objective
from ._plots import plot_loss_curves, plot_responses, plot_sweep
from ._recipe import default_objective, default_scenarios, default_space, tuned_names
from ._scenarios import ScenarioSet, motor_scenarios, puma_scenarios
from ._smoothing import BLENDS, SmoothedGradient, Smoothing, smoothed_gradient
from ._space import (
    DEFAULT_BOUNDS,
    PER_JOINT,
    Knobs,
    ParamSpace,
    expand_joints,
    kernel_record,
    param_space,
    parse_bounds,
    replace_knobs,
)
from ._staged import GLOBAL_METHODS, LOCAL_METHODS, lift_values, parametric_names, tune_staged
from ._sweep import (
    SWEEPABLE,
    SweepResult,
    grid_points,
    parse_grid,
    random_points,
    save_csv,
    save_npz,
    sweep,
)
from ._terms import PENALTIES, RISES, TERMS, TermOptions, term_context, true_metrics
from ._tune import METHODS, TuneResult, tune

__all__ = [
    "DEFAULT_BUDGET",
    "DEFAULT_METHOD",
    "DEFAULT_METHOD_FREE_KERNEL",
    "DEFAULT_PARAMS",
    "DEFAULT_RISE_LIMIT",
    "DEFAULT_SETPOINT_TERMS",
    "DEFAULT_TERMS",
    "QDD_MAX_SHARE_OF_R",
    "qdd_max_bounds",
    "DEFAULT_AGGREGATION",
    "DEFAULT_EXPERIMENTS",
    "DEFAULT_OVERSHOOT_LIMIT",
    "DEFAULT_T",
    "default_objective",
    "default_scenarios",
    "default_space",
    "tuned_names",
    "Checkpointer",
    "StopFlag",
    "interruptible",
    "AGGREGATIONS",
    "BLENDS",
    "SmoothedGradient",
    "Smoothing",
    "smoothed_gradient",
    "DEFAULT_BOUNDS",
    "PER_JOINT",
    "expand_joints",
    "kernel_record",
    "Knobs",
    "LMInfo",
    "LMState",
    "LevenbergMarquardt",
    "least_squares",
    "Combination",
    "ExperimentLog",
    "Identification",
    "LogError",
    "PlantSpec",
    "Prediction",
    "fit_metrics",
    "identify",
    "load_log",
    "make_log",
    "motor_spec",
    "predict",
    "puma_spec",
    "simulate_log",
    "write_log",
    "Evaluation",
    "GAINS_SCHEMA_VERSION",
    "GradientTuner",
    "METHODS",
    "MODES",
    "Objective",
    "PENALTIES",
    "RISES",
    "ParamSpace",
    "ScenarioSet",
    "SWEEPABLE",
    "StepInfo",
    "SweepResult",
    "TERMS",
    "Task",
    "TermOptions",
    "TuneResult",
    "TunerState",
    "aggregate",
    "cmaes",
    "control_params_from_gains",
    "finite_difference_check",
    "grid_points",
    "load_gains",
    "make_gains_record",
    "make_objective",
    "motor_scenarios",
    "param_space",
    "parse_bounds",
    "parse_grid",
    "plot_loss_curves",
    "plot_responses",
    "plot_sweep",
    "puma_scenarios",
    "random_points",
    "random_search",
    "replace_knobs",
    "resolve_mode",
    "sample_uniform",
    "save_csv",
    "save_gains",
    "save_npz",
    "term_context",
    "true_metrics",
    "tune",
    "tune_staged",
    "HYBRID_GLOBAL_SHARE",
    "lift_values",
    "parametric_names",
    "GLOBAL_METHODS",
    "LOCAL_METHODS",
    "sweep",
    "validate_gains",
    "value_and_grad",
    "loss_and_grad",
    "with_checkpoint",
]
